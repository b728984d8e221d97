// Collision Grid Map kernels. Each call bins into thread-local scratch accumulators (the grid plus kTrash
// spare cells), then either adds them to the caller's count / sum_z or writes the finished (2, H, W) map.
//
// Binning runs in two passes over a chunk of input. Pass 1 is branch-free so that it vectorises: range test
// and cell by the exact division of the contract; an input that does not count is sent to one of the spare
// cells (rotating, so that they do not form one long chain of dependent additions). Pass 2 adds every input
// to its cell in input order, so that the sums match the NumPy reference bit for bit. A fused loop with a
// skip branch ran about 4x slower: noisy frames made the branch mispredict, and it could not vectorise.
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

struct Scratch {
    std::vector<std::uint32_t> count;
    std::vector<double> sum_z;
    void reset(std::int64_t cells) {
        count.assign(static_cast<std::size_t>(cells + kTrash), 0);
        sum_z.assign(static_cast<std::size_t>(cells + kTrash), 0.0);
    }
};

Scratch& scratch(std::int64_t cells) {
    thread_local Scratch s;
    s.reset(cells);
    return s;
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
FREESPACE_CLONES void cells_of_points(const T* __restrict xyz, std::int64_t n, Binner b,
                                      std::int32_t* __restrict cr, double* __restrict zr) {
    for (std::int64_t i = 0; i < n; ++i) {
        const double z = static_cast<double>(xyz[3 * i + 2]);
        cr[i] = b(static_cast<double>(xyz[3 * i + 0]), static_cast<double>(xyz[3 * i + 1]), z, true, i);
        zr[i] = z;
    }
}

// x = z * ax[k], y = z * ay, z = d * scale: the reference's operation order.
FREESPACE_CLONES void cells_of_depth_row(const std::uint16_t* __restrict d, const double* __restrict ax,
                                         std::int64_t n, double ay, double scale, Binner b,
                                         std::int32_t* __restrict cr, double* __restrict zr) {
    for (std::int64_t k = 0; k < n; ++k) {
        const double z = static_cast<double>(static_cast<std::int32_t>(d[k])) * scale;
        cr[k] = b(z * ax[k], z * ay, z, d[k] != 0, k);
        zr[k] = z;
    }
}

inline void add_in_order(const std::int32_t* cr, const double* zr, std::int64_t n, Scratch& s) {
    std::uint32_t* __restrict c = s.count.data();
    double* __restrict sz = s.sum_z.data();
    for (std::int64_t i = 0; i < n; ++i) {
        c[cr[i]] += 1;
        sz[cr[i]] += zr[i];
    }
}

// Scratch -> caller: add to count / sum_z when given, write the finished map to out when given.
std::int64_t emit(const Scratch& s, std::int64_t cells, std::uint32_t* count, double* sum_z, float* out) {
    std::int64_t kept = 0;
    for (std::int64_t c = 0; c < cells; ++c) kept += s.count[c];
    if (count != nullptr) {
        for (std::int64_t c = 0; c < cells; ++c) {
            count[c] += s.count[c];
            sum_z[c] += s.sum_z[c];
        }
    }
    if (out != nullptr) finalize(s.count.data(), s.sum_z.data(), cells, out);
    return kept;
}

}  // namespace

template <typename T>
std::int64_t accumulate_points(const T* xyz, std::int64_t n, const GridParams& g, std::uint32_t* count,
                               double* sum_z, float* out) {
    const std::int64_t cells = g.width * g.height;
    Scratch& s = scratch(cells);
    const Binner b(g);
    std::int32_t cr[kChunk];
    double zr[kChunk];
    for (std::int64_t start = 0; start < n; start += kChunk) {
        const std::int64_t m = n - start < kChunk ? n - start : kChunk;
        cells_of_points(xyz + 3 * start, m, b, cr, zr);
        add_in_order(cr, zr, m, s);
    }
    return emit(s, cells, count, sum_z, out);
}

template std::int64_t accumulate_points<float>(const float*, std::int64_t, const GridParams&, std::uint32_t*,
                                               double*, float*);
template std::int64_t accumulate_points<double>(const double*, std::int64_t, const GridParams&,
                                                std::uint32_t*, double*, float*);

std::int64_t accumulate_depth(const std::uint16_t* depth, std::int64_t rows, std::int64_t cols, double scale,
                              double fx, double fy, double cx, double cy, std::int64_t stride,
                              const GridParams& g, std::uint32_t* count, double* sum_z, float* out) {
    const std::int64_t cells = g.width * g.height;
    Scratch& s = scratch(cells);
    const Binner b(g);
    const std::int64_t n_u = (cols + stride - 1) / stride;
    std::vector<double> ax(static_cast<std::size_t>(n_u));
    for (std::int64_t k = 0; k < n_u; ++k) ax[k] = (static_cast<double>(k * stride) - cx) / fx;
    std::vector<std::uint16_t> d_row(static_cast<std::size_t>(n_u));
    std::vector<std::int32_t> cr(static_cast<std::size_t>(n_u));
    std::vector<double> zr(static_cast<std::size_t>(n_u));
    for (std::int64_t v = 0; v < rows; v += stride) {
        const double ay = (static_cast<double>(v) - cy) / fy;
        const std::uint16_t* row = depth + v * cols;
        if (stride != 1) {
            for (std::int64_t k = 0; k < n_u; ++k) d_row[k] = row[k * stride];
            row = d_row.data();
        }
        cells_of_depth_row(row, ax.data(), n_u, ay, scale, b, cr.data(), zr.data());
        add_in_order(cr.data(), zr.data(), n_u, s);
    }
    return emit(s, cells, count, sum_z, out);
}

void finalize(const std::uint32_t* count, const double* sum_z, std::int64_t cells, float* out) {
    float* out_count = out;
    float* out_mean = out + cells;
    for (std::int64_t c = 0; c < cells; ++c) {
        const std::uint32_t k = count[c];
        out_count[c] = static_cast<float>(k);
        out_mean[c] = k ? static_cast<float>(sum_z[c] / static_cast<double>(k)) : 0.0f;
    }
}

}  // namespace freespace
