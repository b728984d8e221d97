// Collision Grid Map kernels. Each call bins into thread-local scratch accumulators (the grid plus kTrash
// spare cells), then either adds them to the caller's count / sum_z or writes the finished (2, H, W) map.
//
// Binning sweeps the input once, a cloud chunk of 1024 points or a depth row at a time (they stay in cache),
// skipping the blocks a cheap prefilter rules out (see Prefilter); each kept span goes through two passes. Pass 1 is branch-free so that it vectorises: range test
// and cell by the exact division of the contract; an input that does not count is sent to one of the spare
// cells (rotating, so that they do not form one long chain of dependent additions). Pass 2 adds every input
// to its cell in input order, so that the sums match the NumPy reference bit for bit. A fused loop with a
// skip branch ran about 4x slower: noisy frames made the branch mispredict, and it could not vectorise.
#include <cmath>
#include <limits>
#include <vector>

#include "cgm.hpp"

// On x86-64 the loader picks an AVX2 build of the pass-1 loops where the CPU has one (same IEEE results: no FMA
// contraction, see CMakeLists.txt), else the baseline SSE2 build.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define FREESPACE_CLONES __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define FREESPACE_CLONES
#endif

namespace freespace {
namespace {

constexpr std::int32_t kTrash = 8;
constexpr std::int64_t kChunk = 1024;

// A cell of a finished map of nearest depths: its count and its minimum z rounded to float32, in one 8-byte
// word (one load and one store an input instead of two). Rounding is monotone, so the minimum of the rounded
// depths is the rounded minimum: the map's float32 depth is the same.
struct CountMin {
    std::uint32_t count;
    float min_z;
};

struct Scratch {
    std::vector<std::uint32_t> count;
    std::vector<double> sum_z;  // only when track_sum
    std::vector<double> min_z;  // only when track_min
    std::vector<CountMin> packed;  // only when use_packed: counts and minima, nothing else
    bool track_sum = true, track_min = false, use_packed = false;
    void reset(std::int64_t cells, bool with_sum, bool with_min, bool with_packed = false) {
        use_packed = with_packed;
        track_sum = with_sum && !with_packed;
        track_min = with_min && !with_packed;
        if (with_packed) {
            packed.assign(static_cast<std::size_t>(cells + kTrash), CountMin{0, std::numeric_limits<float>::infinity()});
            return;
        }
        count.assign(static_cast<std::size_t>(cells + kTrash), 0);
        if (with_sum) sum_z.assign(static_cast<std::size_t>(cells + kTrash), 0.0);
        if (with_min) min_z.assign(static_cast<std::size_t>(cells + kTrash), std::numeric_limits<double>::infinity());
    }
};

// with_sum: the sums of z are needed (accumulators asked for, or a map of mean depths); a finished map of
// nearest depths needs only counts and minima, and skips the sums' chain of dependent additions.
Scratch& scratch(std::int64_t cells, bool with_sum, bool with_min, bool with_packed = false) {
    thread_local Scratch s;
    s.reset(cells, with_sum, with_min, with_packed);
    return s;
}

// The scratch a call needs: sums for accumulators or a mean map, minima for accumulators or a nearest map, and
// the packed cells for a finished nearest map with no accumulators.
Scratch& scratch_for(std::int64_t cells, const GridParams& g, const std::uint32_t* count, const double* sum_z,
                     const double* min_z, const float* out) {
    const bool map_only = out != nullptr && count == nullptr && sum_z == nullptr && min_z == nullptr;
    return scratch(cells, count != nullptr || (out != nullptr && !g.nearest),
                   min_z != nullptr || (out != nullptr && g.nearest), map_only && g.nearest);
}

// Cell of (x, y, z) metres, or a spare cell; every conversion stays in range whatever the input (NaN and
// inf fail the comparisons, and the clamps are written so that NaN lands on 0).
struct Binner {
    double x_min, x_max, y_min, y_max, z_min, z_max, res, w_cap, h_cap;
    std::int32_t width, trash;
    explicit Binner(const GridParams& g)
        : x_min(g.x_min), x_max(g.x_max), y_min(g.y_min), y_max(g.y_max), z_min(g.z_min), z_max(g.z_max),
          res(g.res), w_cap(static_cast<double>(g.width - 1)), h_cap(static_cast<double>(g.height - 1)),
          width(static_cast<std::int32_t>(g.width)), trash(static_cast<std::int32_t>(g.width * g.height)) {}
    inline std::int32_t operator()(double x, double y, double z, bool valid, std::int64_t i) const {
        const bool ok = valid & (z > z_min) & (z <= z_max) & (x >= x_min) & (x < x_max) & (y >= y_min) &
                        (y < y_max);
        double qx = (x - x_min) / res, qy = (y - y_min) / res;
        qx = qx > 0.0 ? qx : 0.0;  // floor = truncation for counted inputs (x >= x_min)
        qx = qx < w_cap ? qx : w_cap;
        qy = qy > 0.0 ? qy : 0.0;
        qy = qy < h_cap ? qy : h_cap;
        const std::int32_t cell = static_cast<std::int32_t>(qy) * width + static_cast<std::int32_t>(qx);
        return ok ? cell : trash + static_cast<std::int32_t>(i & (kTrash - 1));
    }
};

template <typename T>
inline void cells_of_points(const T* __restrict xyz, std::int64_t n, Binner b,
                                      std::int32_t* __restrict cr, double* __restrict zr) {
    for (std::int64_t i = 0; i < n; ++i) {
        const double z = static_cast<double>(xyz[3 * i + 2]);
        cr[i] = b(static_cast<double>(xyz[3 * i + 0]), static_cast<double>(xyz[3 * i + 1]), z, true, i);
        zr[i] = z;
    }
}

// x = z * ax[k], y = z * ay, z = d * scale: the reference's operation order.
inline void cells_of_depth_row(const std::uint16_t* __restrict d, const double* __restrict ax,
                                         std::int64_t n, double ay, double scale, Binner b,
                                         std::int32_t* __restrict cr, double* __restrict zr) {
    for (std::int64_t k = 0; k < n; ++k) {
        const double z = static_cast<double>(static_cast<std::int32_t>(d[k])) * scale;
        cr[k] = b(z * ax[k], z * ay, z, d[k] != 0, k);
        zr[k] = z;
    }
}

template <bool kSum, bool kMin>
inline void add_in_order_t(const std::int32_t* cr, const double* zr, std::int64_t n, Scratch& s) {
    std::uint32_t* __restrict c = s.count.data();
    double* __restrict sz = s.sum_z.data();
    double* __restrict mz = s.min_z.data();
    for (std::int64_t i = 0; i < n; ++i) {
        c[cr[i]] += 1;
        if constexpr (kSum) sz[cr[i]] += zr[i];
        if constexpr (kMin) mz[cr[i]] = zr[i] < mz[cr[i]] ? zr[i] : mz[cr[i]];
    }
}

inline void add_packed(const std::int32_t* cr, const double* zr, std::int64_t n, Scratch& s) {
    CountMin* __restrict p = s.packed.data();
    for (std::int64_t i = 0; i < n; ++i) {
        CountMin v = p[cr[i]];
        const float z = static_cast<float>(zr[i]);
        v.count += 1;
        v.min_z = z < v.min_z ? z : v.min_z;
        p[cr[i]] = v;
    }
}

inline void add_in_order(const std::int32_t* cr, const double* zr, std::int64_t n, Scratch& s) {
    if (s.use_packed)
        add_packed(cr, zr, n, s);
    else if (s.track_sum && s.track_min)
        add_in_order_t<true, true>(cr, zr, n, s);
    else if (s.track_min)
        add_in_order_t<false, true>(cr, zr, n, s);
    else
        add_in_order_t<true, false>(cr, zr, n, s);
}

// A cheap test first drops blocks of kBlock inputs in which none can count, before any division (uint16
// compares for depth, compares in the input's own type for clouds): frames from depth cameras hold long runs
// of pixels beyond the grid, or with no depth (far walls, sky, misses). The rest goes through the two passes
// in spans of consecutive kept blocks, long enough to vectorise well. The test is conservative: it never
// drops an input that counts (the exact test is Binner's).
constexpr std::int64_t kBlock = 64;

// Bounds in the input's type T with x >= x_lo <=> double(x) >= x_min, x < x_hi <=> double(x) < x_max (same for
// y), z > z_lo <=> double(z) > z_min, z <= z_hi <=> double(z) <= z_max.
template <typename T>
struct Prefilter {
    T x_lo, x_hi, y_lo, y_hi, z_lo, z_hi;
    static T up(double v) {  // smallest T >= v
        const T t = static_cast<T>(v);
        return static_cast<double>(t) < v ? std::nextafter(t, std::numeric_limits<T>::infinity()) : t;
    }
    static T down(double v) {  // largest T <= v
        const T t = static_cast<T>(v);
        return static_cast<double>(t) > v ? std::nextafter(t, -std::numeric_limits<T>::infinity()) : t;
    }
    explicit Prefilter(const GridParams& g)
        : x_lo(up(g.x_min)), x_hi(up(g.x_max)), y_lo(up(g.y_min)), y_hi(up(g.y_max)), z_lo(down(g.z_min)),
          z_hi(down(g.z_max)) {}
};

template <typename T>
inline bool any_point_in(const T* __restrict p, std::int64_t n, Prefilter<T> f) {
    int any = 0;
    for (std::int64_t j = 0; j < n; ++j) {
        const T x = p[3 * j], y = p[3 * j + 1], z = p[3 * j + 2];
        any |= (z > f.z_lo) & (z <= f.z_hi) & (x >= f.x_lo) & (x < f.x_hi) & (y >= f.y_lo) & (y < f.y_hi) ? 1 : 0;
    }
    return any != 0;
}

inline bool any_depth_in(const std::uint16_t* __restrict d, std::int64_t n, std::int32_t d_lo,
                         std::int32_t d_hi) {
    int any = 0;
    for (std::int64_t j = 0; j < n; ++j) {
        const std::int32_t v = d[j];
        any |= (v > d_lo) & (v <= d_hi) ? 1 : 0;
    }
    return any != 0;
}

// Calls run(start, count) for each maximal span of consecutive blocks of [0, n) in which keep(start, count)
// is true.
template <typename Keep, typename Run>
inline void for_kept_spans(std::int64_t n, Keep keep, Run run) {
    std::int64_t span = -1;
    for (std::int64_t b = 0; b < n; b += kBlock) {
        const std::int64_t m = n - b < kBlock ? n - b : kBlock;
        if (keep(b, m)) {
            if (span < 0) span = b;
        } else if (span >= 0) {
            run(span, b - span);
            span = -1;
        }
    }
    if (span >= 0) run(span, n - span);
}

// The raw depth interval (d_lo, d_hi] whose z = d * scale lies in (z_min, z_max]; z grows with d, so bisection
// finds the exact ends. d_lo >= 0: d = 0 ("no depth") never counts.
void depth_interval(double scale, double z_min, double z_max, std::int32_t& d_lo, std::int32_t& d_hi) {
    auto last_true = [](auto pred) {  // largest d in [-1, 65535] with pred(d), for pred true then false
        std::int32_t lo = -1, hi = 65536;
        while (hi - lo > 1) {
            const std::int32_t mid = (lo + hi) / 2;
            (pred(mid) ? lo : hi) = mid;
        }
        return lo;
    };
    d_lo = last_true([&](std::int32_t d) { return static_cast<double>(d) * scale <= z_min; });
    d_lo = d_lo < 0 ? 0 : d_lo;
    d_hi = last_true([&](std::int32_t d) { return static_cast<double>(d) * scale <= z_max; });
}

// One chunk of a cloud and one row of a depth image: prefilter, pass 1 and pass 2 in one function, so that
// each is one dispatch of the target clones and everything inside inlines into the same target.
template <typename T>
FREESPACE_CLONES void bin_points_chunk(const T* __restrict chunk, std::int64_t n, const Binner& b,
                                       const Prefilter<T>& pre, std::int32_t* cr, double* zr, Scratch& s) {
    for_kept_spans(
        n, [&](std::int64_t b0, std::int64_t m) { return any_point_in(chunk + 3 * b0, m, pre); },
        [&](std::int64_t b0, std::int64_t m) {
            cells_of_points(chunk + 3 * b0, m, b, cr, zr);
            add_in_order(cr, zr, m, s);
        });
}

FREESPACE_CLONES void bin_depth_row(const std::uint16_t* __restrict row, const double* __restrict ax,
                                    std::int64_t n, double ay, double scale, std::int32_t d_lo, std::int32_t d_hi,
                                    const Binner& b, std::int32_t* cr, double* zr, Scratch& s) {
    for_kept_spans(
        n, [&](std::int64_t k0, std::int64_t m) { return any_depth_in(row + k0, m, d_lo, d_hi); },
        [&](std::int64_t k0, std::int64_t m) {
            cells_of_depth_row(row + k0, ax + k0, m, ay, scale, b, cr, zr);
            add_in_order(cr, zr, m, s);
        });
}

// Scratch -> caller: add to count / sum_z and lower min_z when given, write the finished map to out when given.
std::int64_t emit(const Scratch& s, std::int64_t cells, const GridParams& g, std::uint32_t* count, double* sum_z,
                  double* min_z, float* out) {
    if (s.use_packed) {  // a finished map of nearest depths, no accumulators
        std::int64_t kept = 0;
        for (std::int64_t c = 0; c < cells; ++c) {
            const CountMin v = s.packed[c];
            kept += v.count;
            out[c] = static_cast<float>(v.count);
            out[cells + c] = v.count ? v.min_z : 0.0f;
        }
        return kept;
    }
    std::int64_t kept = 0;
    for (std::int64_t c = 0; c < cells; ++c) kept += s.count[c];
    if (count != nullptr) {
        for (std::int64_t c = 0; c < cells; ++c) {
            count[c] += s.count[c];
            sum_z[c] += s.sum_z[c];
        }
    }
    if (min_z != nullptr)
        for (std::int64_t c = 0; c < cells; ++c) min_z[c] = s.min_z[c] < min_z[c] ? s.min_z[c] : min_z[c];
    if (out != nullptr) finalize(s.count.data(), s.sum_z.data(), g.nearest ? s.min_z.data() : nullptr, cells, out);
    return kept;
}

}  // namespace

template <typename T>
std::int64_t accumulate_points(const T* xyz, std::int64_t n, const GridParams& g, std::uint32_t* count,
                               double* sum_z, double* min_z, float* out) {
    const std::int64_t cells = g.width * g.height;
    Scratch& s = scratch_for(cells, g, count, sum_z, min_z, out);
    const Binner b(g);
    std::int32_t cr[kChunk];
    double zr[kChunk];
    const Prefilter<T> pre(g);
    for (std::int64_t start = 0; start < n; start += kChunk)
        bin_points_chunk(xyz + 3 * start, n - start < kChunk ? n - start : kChunk, b, pre, cr, zr, s);
    return emit(s, cells, g, count, sum_z, min_z, out);
}

template std::int64_t accumulate_points<float>(const float*, std::int64_t, const GridParams&, std::uint32_t*,
                                               double*, double*, float*);
template std::int64_t accumulate_points<double>(const double*, std::int64_t, const GridParams&,
                                                std::uint32_t*, double*, double*, float*);

std::int64_t accumulate_depth(const std::uint16_t* depth, std::int64_t rows, std::int64_t cols, double scale,
                              double fx, double fy, double cx, double cy, std::int64_t stride,
                              const GridParams& g, std::uint32_t* count, double* sum_z, double* min_z,
                              float* out) {
    const std::int64_t cells = g.width * g.height;
    Scratch& s = scratch_for(cells, g, count, sum_z, min_z, out);
    const Binner b(g);
    const std::int64_t n_u = cols > 0 ? (cols - 1) / stride + 1 : 0;  // ceil(cols / stride); cols + stride overflows
    std::vector<double> ax(static_cast<std::size_t>(n_u));
    for (std::int64_t k = 0; k < n_u; ++k) ax[k] = (static_cast<double>(k * stride) - cx) / fx;
    std::vector<std::uint16_t> d_row(static_cast<std::size_t>(n_u));
    std::vector<std::int32_t> cr(static_cast<std::size_t>(n_u));
    std::vector<double> zr(static_cast<std::size_t>(n_u));
    std::int32_t d_lo, d_hi;
    depth_interval(scale, g.z_min, g.z_max, d_lo, d_hi);
    for (std::int64_t v = 0; v < rows; v += stride) {
        const double ay = (static_cast<double>(v) - cy) / fy;
        const std::uint16_t* row = depth + v * cols;
        if (stride != 1) {
            for (std::int64_t k = 0; k < n_u; ++k) d_row[k] = row[k * stride];
            row = d_row.data();
        }
        bin_depth_row(row, ax.data(), n_u, ay, scale, d_lo, d_hi, b, cr.data(), zr.data(), s);
    }
    return emit(s, cells, g, count, sum_z, min_z, out);
}

void finalize(const std::uint32_t* count, const double* sum_z, const double* min_z, std::int64_t cells, float* out) {
    float* out_count = out;
    float* out_depth = out + cells;
    for (std::int64_t c = 0; c < cells; ++c) {
        const std::uint32_t k = count[c];
        out_count[c] = static_cast<float>(k);
        if (min_z != nullptr)
            out_depth[c] = k ? static_cast<float>(min_z[c]) : 0.0f;
        else
            out_depth[c] = k ? static_cast<float>(sum_z[c] / static_cast<double>(k)) : 0.0f;
    }
}

}  // namespace freespace
