// The Hough vote of freespace.grid.plane.fit_fence_plane (its NumPy code is the oracle): for every slope pair
// (b[ib], c[ic]), a histogram of the residual depth r = (z - b x) - c y in bins of bin_m from lo; for every bin
// j, the slope pair with the most cells in bins j and j + 1 (the first in (ib, ic) order on ties, as
// numpy.argmax takes it) and that count. Same operations in the same order as the NumPy code, so the same bins.
#include <algorithm>
#include <array>
#include <limits>
#include <cmath>
#include <cstdint>
#include <vector>

#include "cgm.hpp"

namespace freespace {

// AVX2 where the CPU has it, as cgm.cpp's pass 1 (same IEEE results: no FMA contraction, CMakeLists.txt).
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define FREESPACE_VOTE_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define FREESPACE_VOTE_CLONES
#endif

FREESPACE_VOTE_CLONES bool plane_vote(const double* x, const double* y, const double* z, std::int64_t n,
                                      const double* b, std::int64_t n_b, const double* c, std::int64_t n_c,
                                      double lo, double bin_m, std::int64_t n_bins, std::int64_t* votes_out,
                                      std::int64_t* slope_out) {
    // Four interleaved histograms: the fence's cells fall in one bin, and one counter incremented back to back
    // would serialise on its memory; the four are summed before the scan.
    const auto nbins = static_cast<std::size_t>(n_bins);
    std::vector<std::int32_t> hist(4 * nbins);
    std::vector<double> zb(static_cast<std::size_t>(n));
    std::vector<std::int32_t> k(static_cast<std::size_t>(n));
    const double top = static_cast<double>(n_bins);
    for (std::int64_t j = 0; j + 1 < n_bins; ++j) {
        votes_out[j] = -1;
        slope_out[j] = 0;
    }
    for (std::int64_t ib = 0; ib < n_b; ++ib) {
        const double bb = b[ib];
        for (std::int64_t i = 0; i < n; ++i) zb[i] = z[i] - bb * x[i];  // the first step of every c's residual
        for (std::int64_t ic = 0; ic < n_c; ++ic) {
            const double cc = c[ic];
            // One loop that vectorises: the residual's bin, whether it lies in the bins (NaN fails both
            // compares), and the cast (toward zero, as astype), of 0 where it does not, so that every cast is
            // defined. (A running min, max and sum here was a serial chain of additions: half the fit's time.)
            int inside = 1;
            for (std::int64_t i = 0; i < n; ++i) {
                const double qi = (zb[i] - cc * y[i] - lo) / bin_m;
                const int ok = (qi > -1.0) & (qi < top);
                inside &= ok;
                k[i] = static_cast<std::int32_t>(ok ? qi : 0.0);
            }
            if (!inside) return false;  // a residual outside the bins, or NaN, is refused
            std::fill(hist.begin(), hist.end(), 0);
            std::int64_t i = 0;
            for (; i + 4 <= n; i += 4) {
                hist[k[i]] += 1;
                hist[nbins + k[i + 1]] += 1;
                hist[2 * nbins + k[i + 2]] += 1;
                hist[3 * nbins + k[i + 3]] += 1;
            }
            for (; i < n; ++i) hist[k[i]] += 1;
            for (std::size_t j = 0; j < nbins; ++j) hist[j] += hist[nbins + j] + hist[2 * nbins + j] + hist[3 * nbins + j];
            const std::int64_t s = ib * n_c + ic;
            for (std::int64_t j = 0; j + 1 < n_bins; ++j) {
                const std::int64_t votes = std::int64_t{hist[j]} + hist[j + 1];
                if (votes > votes_out[j]) {
                    votes_out[j] = votes;
                    slope_out[j] = s;
                }
            }
        }
    }
    return true;
}

}  // namespace freespace

// ---------------------------------------------------------------------------------------------------------------
// The whole fit of freespace.grid.plane.fit_fence_plane (its NumPy code, backend="reference", is the oracle):
// surface cells by local slope, the vote above, candidate planes refined by least squares and scored by the
// rows and columns they span. Same steps, same order, same float64 operations; sums run in another order than
// NumPy's pairwise ones, so a refined plane agrees with the oracle to rounding (about 1e-13 m), not to the bit.

namespace freespace {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// One axis's slope at a cell from its value c and its neighbours before (b4) and after (af), NaN where empty
// or off the grid: the central difference, else the one-sided one, the previous neighbour first (as
// local_slopes). All three are computed and one selected, with no branch, so that the loops vectorise.
inline double slope_at(double b4, double c, double af, double res) {
    const double central = (af - b4) / (2 * res), before = (c - b4) / res, after = (af - c) / res;
    return std::isnan(central) ? (std::isnan(before) ? after : before) : central;
}

// The fit's two masks from the slopes of z (NaN where empty): surface (occupied, |dz/dx| <= max_x and
// |dz/dy| <= max_y, a NaN slope passing) and neighbours (occupied, |dz/dy| <= floor_y). ``pad`` is z with a
// border of NaN, (h + 2) x (w + 2). Returns the surface count.
std::int64_t slope_masks(const double* pad, const std::uint8_t* occupied, std::int64_t h, std::int64_t w,
                         double res, double max_x, double max_y, double floor_y, std::uint8_t* surface,
                         std::uint8_t* neighbours) {
    const std::int64_t pw = w + 2;
    std::vector<double> gx(static_cast<std::size_t>(w)), gy(gx.size());  // one row's slopes
    std::int64_t n = 0;
    for (std::int64_t i = 0; i < h; ++i) {
        const double* row = pad + (i + 1) * pw + 1;
        const std::uint8_t* occ = occupied + i * w;
        std::uint8_t* su = surface + i * w;
        std::uint8_t* ne = neighbours + i * w;
        // (three loops of one width each, so that each vectorises)
        for (std::int64_t j = 0; j < w; ++j) gx[j] = slope_at(row[j - 1], row[j], row[j + 1], res);
        for (std::int64_t j = 0; j < w; ++j) gy[j] = slope_at(row[j - pw], row[j], row[j + pw], res);
        for (std::int64_t j = 0; j < w; ++j) {
            const std::uint8_t o = occ[j] != 0;
            su[j] = o & !(std::fabs(gx[j]) > max_x) & !(std::fabs(gy[j]) > max_y);
            ne[j] = o & !(std::fabs(gy[j]) > floor_y);
        }
        for (std::int64_t j = 0; j < w; ++j) n += su[j];
    }
    return n;
}

// Buffers of one fit, kept per thread between calls (no allocation, no zeroing in the steady state).
struct FitScratch {
    std::vector<double> pad, x, y, z, r, picked, rel;
    std::vector<std::uint8_t> surface, neighbours, near, on_plane, inner, grown, col_hit;
};

// One step of 4-neighbour dilation of an (h, w) mask.
// Written as an OR of the shifted rows, with no branch, so that it vectorises (masks hold 0 or 1).
void dilate(const std::vector<std::uint8_t>& in, std::int64_t h, std::int64_t w, std::vector<std::uint8_t>& out) {
    out.resize(in.size());
    for (std::int64_t i = 0; i < h; ++i) {
        const std::uint8_t* row = in.data() + i * w;
        const std::uint8_t* up = i > 0 ? row - w : row;
        const std::uint8_t* down = i + 1 < h ? row + w : row;
        std::uint8_t* o = out.data() + i * w;
        for (std::int64_t j = 0; j < w; ++j) o[j] = row[j] | up[j] | down[j];
        for (std::int64_t j = 1; j < w; ++j) o[j] |= row[j - 1];
        for (std::int64_t j = 0; j + 1 < w; ++j) o[j] |= row[j + 1];
    }
}

}  // namespace

void refer_floor(const double* depth, const std::uint8_t* occupied, std::int64_t h, std::int64_t w, double res,
                 double floor_slope, double behind_m, float* out) {
    for (std::int64_t i = 0; i < h; ++i) {
        const double* row = depth + i * w;
        const std::uint8_t* occ = occupied + i * w;
        for (std::int64_t j = 0; j < w; ++j) {
            if (!occ[j]) continue;
            const double up = i > 0 && occ[j - w] ? row[j - w] : kNaN;
            const double down = i + 1 < h && occ[j + w] ? row[j + w] : kNaN;
            if (slope_at(up, row[j], down, res) < -floor_slope) out[i * w + j] = static_cast<float>(row[j] - behind_m);
        }
    }
}

float plane_depth_at(double a, double b, double c, double x, double y) {
    return static_cast<float>(a + b * x + c * y);
}

bool lsq_plane(const double* x, const double* y, const double* z, const std::uint8_t* use, std::int64_t n,
               double* a, double* b, double* c) {
    // (A branch on use[i] here, not a 0/1 mask: the sums are serial chains, and most candidates hold few cells.)
    double sx = 0, sy = 0, sz = 0;
    std::int64_t k = 0;
    for (std::int64_t i = 0; i < n; ++i)
        if (use[i]) {
            sx += x[i];
            sy += y[i];
            sz += z[i];
            ++k;
        }
    if (k < 3) return false;
    const double xm = sx / k, ym = sy / k, zm = sz / k;
    double sxx = 0, sxy = 0, syy = 0, sxz = 0, syz = 0;
    for (std::int64_t i = 0; i < n; ++i)
        if (use[i]) {
            const double dx = x[i] - xm, dy = y[i] - ym, dz = z[i] - zm;
            sxx += dx * dx;
            sxy += dx * dy;
            syy += dy * dy;
            sxz += dx * dz;
            syz += dy * dz;
        }
    const double det = sxx * syy - sxy * sxy;
    if (!(det > kLsqDegenerate * (sxx + syy) * (sxx + syy))) return false;  // the cells lie on one line: b and c are not fixed
    *b = (syy * sxz - sxy * syz) / det;
    *c = (sxx * syz - sxy * sxz) / det;
    *a = zm - *b * xm - *c * ym;
    return std::isfinite(*a) && std::isfinite(*b) && std::isfinite(*c);
}

FREESPACE_VOTE_CLONES int fit_plane(const double* depth, const std::uint8_t* occupied, std::int64_t h, std::int64_t w, const double* xs,
              const double* ys, const double* sb, std::int64_t n_b, const double* sc, std::int64_t n_c,
              const double* corners, const PlaneFitParams& p, PlaneFit* out) {
    const std::int64_t cells = h * w;
    std::int64_t n_occ = 0;
    for (std::int64_t i = 0; i < cells; ++i) n_occ += occupied[i] ? 1 : 0;
    out->cells = n_occ;
    if (n_occ == 0) return 0;
    // 1. surface cells
    thread_local FitScratch t;
    const std::int64_t pw = w + 2;
    t.pad.assign(static_cast<std::size_t>((h + 2) * pw), kNaN);
    for (std::int64_t i = 0; i < h; ++i) {
        double* row = t.pad.data() + (i + 1) * pw + 1;
        for (std::int64_t j = 0; j < w; ++j) row[j] = occupied[i * w + j] ? depth[i * w + j] : kNaN;
    }
    t.surface.resize(static_cast<std::size_t>(cells));
    t.neighbours.resize(t.surface.size());
    std::uint8_t* surface = t.surface.data();
    const std::uint8_t* neighbours = t.neighbours.data();
    std::int64_t n_surf = slope_masks(t.pad.data(), occupied, h, w, p.resolution, p.max_slope_x, p.max_slope_y,
                                      p.floor_slope_y, surface, t.neighbours.data());
    if (n_surf < 3 || (std::isinf(p.max_slope_x) && std::isinf(p.max_slope_y))) {
        for (std::int64_t i = 0; i < cells; ++i) surface[i] = occupied[i] != 0;
        n_surf = n_occ;
    }
    // the surface cells' coordinates in row-major order, written without a branch (every cell written at the
    // next free slot, which advances only past a surface cell)
    t.x.resize(static_cast<std::size_t>(n_surf) + 1);
    t.y.resize(t.x.size());
    t.z.resize(t.x.size());
    {
        std::int64_t at = 0;
        for (std::int64_t i = 0; i < h; ++i)
            for (std::int64_t j = 0; j < w; ++j) {
                t.x[at] = xs[j];
                t.y[at] = ys[i];
                t.z[at] = depth[i * w + j];
                at += surface[i * w + j];  // ends at n_surf: the last write lands in the spare slot
            }
    }
    const double* x = t.x.data();
    const double* y = t.y.data();
    const double* z = t.z.data();
    const std::int64_t n = n_surf;
    // 2. the vote, on every step-th cell
    // ceil(n / max_votes), n >= 1; n + max_votes - 1 overflows for a max_votes near 2^63
    const std::int64_t step = n <= p.max_votes ? 1 : (n - 1) / p.max_votes + 1;
    std::vector<double> xv, yv, zv;
    for (std::int64_t i = 0; i < n; i += step) {
        xv.push_back(x[i]);
        yv.push_back(y[i]);
        zv.push_back(z[i]);
    }
    double b_max = 0, c_max = 0, x_max = 0, y_max = 0;
    for (std::int64_t i = 0; i < n_b; ++i) b_max = std::max(b_max, std::fabs(sb[i]));
    for (std::int64_t i = 0; i < n_c; ++i) c_max = std::max(c_max, std::fabs(sc[i]));
    for (double v : xv) x_max = std::max(x_max, std::fabs(v));
    for (double v : yv) y_max = std::max(y_max, std::fabs(v));
    const double z_lo = *std::min_element(zv.begin(), zv.end()), z_hi = *std::max_element(zv.begin(), zv.end());
    const double lo = z_lo - b_max * x_max - c_max * y_max;
    const double hi = z_hi + b_max * x_max + c_max * y_max;
    const double span = (hi - lo) / p.bin_m;
    if (!std::isfinite(span) || span > double(std::int64_t{1} << 24)) return -1;
    const std::int64_t n_bins = static_cast<std::int64_t>(span) + 2;
    std::vector<std::int64_t> votes(static_cast<std::size_t>(n_bins - 1)), slope(votes.size());
    if (!plane_vote(xv.data(), yv.data(), zv.data(), static_cast<std::int64_t>(zv.size()), sb, n_b, sc, n_c, lo,
                    p.bin_m, n_bins, votes.data(), slope.data()))
        return -1;
    // candidates: local maxima over the offset, strongest first (ties: nearest first)
    const auto m = static_cast<std::int64_t>(votes.size());
    std::vector<std::int64_t> peaks;
    for (std::int64_t j = 0; j < m; ++j) {
        const std::int64_t left = j > 0 ? votes[j - 1] : -1, right = j + 1 < m ? votes[j + 1] : -1;
        if (votes[j] > 0 && votes[j] >= left && votes[j] >= right) peaks.push_back(j);
    }
    std::stable_sort(peaks.begin(), peaks.end(), [&](std::int64_t u, std::int64_t v) { return votes[u] > votes[v]; });
    if (static_cast<std::int64_t>(peaks.size()) > std::max<std::int64_t>(1, p.candidates))
        peaks.resize(static_cast<std::size_t>(std::max<std::int64_t>(1, p.candidates)));
    const double max_b = 2 * b_max + 1e-9, max_c = 2 * c_max + 1e-9;
    // 3. refine and score each candidate
    std::vector<std::array<double, 4>> seen;
    t.r.resize(static_cast<std::size_t>(n));
    t.near.resize(t.r.size());
    t.on_plane.resize(static_cast<std::size_t>(cells));
    t.rel.resize(t.on_plane.size());
    double* r = t.r.data();
    double* rel = t.rel.data();
    std::uint8_t* near = t.near.data();
    std::uint8_t* on_plane = t.on_plane.data();
    std::vector<double>& picked = t.picked;
    bool have = false;
    double best_score = 0, best_a = 0, best_b = 0, best_c = 0;
    for (const std::int64_t k : peaks) {
        const std::int64_t s = slope[k];
        const double bb = sb[s / n_c], cc = sc[s % n_c];
        // the residuals of the cells in bins k and k + 1: computed in one loop that vectorises, then gathered
        // without a branch (each written at the next free slot, which advances only past a chosen one)
        // (The bin as int32, toward zero as astype, of the quotient clamped to [-2, 2^30]: the same test for
        // bins k and k + 1 < 2^25, and a conversion that vectorises, as one to int64 does not without AVX-512.)
        const auto k32 = static_cast<std::int32_t>(k);
        for (std::int64_t i = 0; i < n; ++i) {
            r[i] = z[i] - bb * x[i] - cc * y[i];
            const double q = std::min(std::max((r[i] - lo) / p.bin_m, -2.0), double(1 << 30));
            const auto idx = static_cast<std::int32_t>(q);
            near[i] = (idx == k32) | (idx == k32 + 1);
        }
        picked.resize(static_cast<std::size_t>(n) + 1);
        std::size_t n_picked = 0;
        for (std::int64_t i = 0; i < n; ++i) {
            picked[n_picked] = r[i];
            n_picked += near[i];
        }
        picked.resize(n_picked);
        double a0;
        if (picked.empty()) {
            a0 = lo + double(k + 1) * p.bin_m;
        } else {  // the median, as numpy.median takes it (the mean of the middle two for an even count)
            const std::size_t half = picked.size() / 2;
            std::nth_element(picked.begin(), picked.begin() + half, picked.end());
            a0 = picked[half];
            if (picked.size() % 2 == 0) a0 = (*std::max_element(picked.begin(), picked.begin() + half) + a0) / 2;
        }
        double a = a0, b = bb, c = cc;
        for (std::int64_t i = 0; i < n; ++i) near[i] = std::fabs(z[i] - b * x[i] - c * y[i] - a) <= p.bin_m;
        for (int pass = 0; pass < 2; ++pass) {
            double na, nb_, nc;
            if (!lsq_plane(x, y, z, near, n, &na, &nb_, &nc)) break;
            if (!(std::fabs(nb_) <= max_b && std::fabs(nc) <= max_c)) break;
            a = na, b = nb_, c = nc;
            for (std::int64_t i = 0; i < n; ++i) near[i] = std::fabs(z[i] - (a + b * x[i] + c * y[i])) <= p.bin_m / 2;
        }
        std::array<double, 4> at;
        for (int q = 0; q < 4; ++q) at[q] = a + b * corners[2 * q] + c * corners[2 * q + 1];
        bool same = false;
        for (const auto& other : seen) {
            double d = 0;
            for (int q = 0; q < 4; ++q) d = std::max(d, std::fabs(at[q] - other[q]));
            same = same || d <= 2 * p.bin_m;
        }
        if (same) continue;  // the same plane as a stronger candidate, refined to slightly other slopes
        seen.push_back(at);
        std::int64_t rows = 0, cols = 0;
        // (bitwise, branch-free loops over the grid, so that they vectorise; masks hold 0 or 1)
        t.col_hit.assign(static_cast<std::size_t>(w), 0);
        std::uint8_t* col_hit = t.col_hit.data();
        for (std::int64_t i = 0; i < h; ++i) {
            const double* d_row = depth + i * w;
            const std::uint8_t* s_row = surface + i * w;
            double* r_row = rel + i * w;
            std::uint8_t* on = on_plane + i * w;
            for (std::int64_t j = 0; j < w; ++j) r_row[j] = d_row[j] - (a + b * xs[j] + c * ys[i]);
            for (std::int64_t j = 0; j < w; ++j) on[j] = s_row[j] & static_cast<std::uint8_t>(std::fabs(r_row[j]) <= p.bin_m);
            std::uint8_t row_hit = 0;
            for (std::int64_t j = 0; j < w; ++j) {
                row_hit |= on[j];
                col_hit[j] |= on[j];
            }
            rows += row_hit;
        }
        for (std::int64_t j = 0; j < w; ++j) cols += col_hit[j];
        dilate(t.on_plane, h, w, t.inner);
        dilate(t.inner, h, w, t.grown);
        const std::uint8_t* inner = t.inner.data();
        const std::uint8_t* grown = t.grown.data();
        std::int64_t front = 0, behind = 0;
        for (std::int64_t q = 0; q < cells; ++q) {
            const std::int64_t ring = grown[q] & (inner[q] ^ 1) & neighbours[q];
            front += ring & static_cast<std::int64_t>(rel[q] < -p.front_m);
            behind += ring & static_cast<std::int64_t>(rel[q] > p.front_m);
        }
        const double score = double(rows * cols) * (1.0 - p.front_weight * double(front) / (double(front + behind) + 10.0));
        if (!have || score > best_score) {
            have = true;
            best_score = score, best_a = a, best_b = b, best_c = c;
        }
    }
    if (!have) return -1;  // cannot happen: the first candidate is never a duplicate
    std::int64_t support = 0;
    for (std::int64_t i = 0; i < h; ++i)
        for (std::int64_t j = 0; j < w; ++j) {
            const std::int64_t q = i * w + j;
            support += (occupied[q] != 0) & (std::fabs(depth[q] - (best_a + best_b * xs[j] + best_c * ys[i])) <= p.bin_m);
        }
    out->a = best_a, out->b = best_b, out->c = best_c, out->support = support;
    return 1;
}

}  // namespace freespace
