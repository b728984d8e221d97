// The Hough vote of freespace.grid.plane.fit_fence_plane (its NumPy code is the oracle): for every slope pair
// (b[ib], c[ic]), a histogram of the residual depth r = (z - b x) - c y in bins of bin_m from lo; for every bin
// j, the slope pair with the most cells in bins j and j + 1 (the first in (ib, ic) order on ties, as
// numpy.argmax takes it) and that count. Same operations in the same order as the NumPy code, so the same bins.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "cgm.hpp"

namespace freespace {

bool plane_vote(const double* x, const double* y, const double* z, std::int64_t n, const double* b,
                std::int64_t n_b, const double* c, std::int64_t n_c, double lo, double bin_m, std::int64_t n_bins,
                std::int64_t* votes_out, std::int64_t* slope_out) {
    // Four interleaved histograms: the fence's cells fall in one bin, and one counter incremented back to back
    // would serialise on its memory; the four are summed before the scan.
    const auto nbins = static_cast<std::size_t>(n_bins);
    std::vector<std::int32_t> hist(4 * nbins);
    std::vector<double> q(static_cast<std::size_t>(n));
    std::vector<std::int32_t> k(static_cast<std::size_t>(n));
    const double top = static_cast<double>(n_bins);
    for (std::int64_t j = 0; j + 1 < n_bins; ++j) {
        votes_out[j] = -1;
        slope_out[j] = 0;
    }
    for (std::int64_t ib = 0; ib < n_b; ++ib) {
        for (std::int64_t ic = 0; ic < n_c; ++ic) {
            const double bb = b[ib], cc = c[ic];
            // Three simple loops, each of which the compiler vectorises: residual bins, their range, the cast.
            for (std::int64_t i = 0; i < n; ++i) q[i] = ((z[i] - bb * x[i]) - cc * y[i] - lo) / bin_m;
            double q_min = q[0], q_max = q[0], q_sum = 0.0;
            for (std::int64_t i = 0; i < n; ++i) {
                q_min = q[i] < q_min ? q[i] : q_min;
                q_max = q[i] > q_max ? q[i] : q_max;
                q_sum += q[i];
            }
            // a residual outside the bins (or NaN, which the sum carries) is refused
            if (!(q_min > -1.0) || !(q_max < top) || !std::isfinite(q_sum)) return false;
            for (std::int64_t i = 0; i < n; ++i) k[i] = static_cast<std::int32_t>(q[i]);  // toward zero, as astype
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
