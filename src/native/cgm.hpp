// Collision Grid Map kernels: filter, bin and accumulate in one sweep over the input (no intermediate cloud).
// Contract (same as freespace/grid/reference.py, the test oracle):
//   a point counts when x_min <= x < x_max, y_min <= y < y_max, z_min < z <= z_max (float64 compares);
//   ix = floor((x - x_min) / res), iy = floor((y - y_min) / res), clamped to W-1 / H-1 (rounding at the top edge);
//   channel 0 = count, channel 1 = sum(z) / count in float64, stored as float32 (0 where empty); with
//   `nearest`, channel 1 = min(z) of the cell's points instead (the point nearest the sensor along z).
#pragma once

#include <cstddef>
#include <cstdint>

namespace freespace {

struct GridParams {
    double x_min, x_max, y_min, y_max, z_min, z_max, res;
    std::int64_t width, height;
    bool nearest = false;  // channel 1 of a finished map: min z instead of mean z
};

// Bin N points (row-major xyz, metres). Adds to count[H*W] and sum_z[H*W] when they are not null, and lowers
// min_z[H*W] to each cell's smallest z when it is not null (the caller starts it at +inf); writes the finished
// map into out[2*H*W] when it is not null. Returns the number of points that counted.
template <typename T>
std::int64_t accumulate_points(const T* xyz, std::int64_t n, const GridParams& g, std::uint32_t* count,
                               double* sum_z, double* min_z, float* out);

// Bin an organized z16 depth image (rows x cols, row-major) with pinhole intrinsics; outputs as above.
// z = d * scale; x = z * ((u - cx) / fx); y = z * ((v - cy) / fy); every `stride`-th pixel in u and v.
std::int64_t accumulate_depth(const std::uint16_t* depth, std::int64_t rows, std::int64_t cols, double scale,
                              double fx, double fy, double cx, double cy, std::int64_t stride,
                              const GridParams& g, std::uint32_t* count, double* sum_z, double* min_z,
                              float* out);

// out[0] = count, out[1] = mean z, or min_z where min_z is not null (float32, 0 where empty); out is (2, H, W)
// row-major.
void finalize(const std::uint32_t* count, const double* sum_z, const double* min_z, std::int64_t cells, float* out);

// The vote of freespace.grid.plane.fit_fence_plane over n cells (x, y, z in metres) and the slope grid
// b[n_b] x c[n_c]; bins of bin_m from lo, n_bins of them (>= 2). For every pair of adjacent bins j, j + 1
// (n_bins - 1 of them) it writes the most cells any slope pair puts there (votes_out[j]) and that slope pair's
// index ib * n_c + ic (slope_out[j]). Returns false when a residual falls outside the bins (or is NaN).
bool plane_vote(const double* x, const double* y, const double* z, std::int64_t n, const double* b,
                std::int64_t n_b, const double* c, std::int64_t n_c, double lo, double bin_m, std::int64_t n_bins,
                std::int64_t* votes_out, std::int64_t* slope_out);

// Least squares z = a + b x + c y over the cells with use[i] != 0 (centred normal equations). False, leaving
// a, b, c alone, with fewer than 3 cells, with cells on one line (b and c not fixed), or a non-finite result.
constexpr double kLsqDegenerate = 1e-10;
bool lsq_plane(const double* x, const double* y, const double* z, const std::uint8_t* use, std::int64_t n,
               double* a, double* b, double* c);

struct PlaneFitParams {
    double bin_m;
    std::int64_t max_votes;  // >= 1
    double max_slope_x, max_slope_y, floor_slope_y, front_m, front_weight;
    std::int64_t candidates;
    double resolution;
};

struct PlaneFit {
    double a = 0, b = 0, c = 0;
    std::int64_t support = 0, cells = 0;
};

// freespace.grid.plane.fit_fence_plane on an (h, w) map: depth[h*w] (metres, float64), occupied[h*w] (0 / 1),
// cell centres xs[w], ys[h], the slope grid sb[n_b] x sc[n_c], the map's corners (x, y) * 4. Returns 1 with
// the plane in out, 0 for a map with no occupied cell, -1 when the vote cannot bin the residuals.
int fit_plane(const double* depth, const std::uint8_t* occupied, std::int64_t h, std::int64_t w, const double* xs,
              const double* ys, const double* sb, std::int64_t n_b, const double* sc, std::int64_t n_c,
              const double* corners, const PlaneFitParams& p, PlaneFit* out);

// The floor-like cells of an (h, w) map: occupied cells whose dz/dy (local_slopes: central difference, else
// one-sided, along rows) is below -floor_slope get out = float32(depth - behind_m), the rest of out is left
// alone (freespace.grid.plane.floor_cells, as fence_plane_depth refers them).
void refer_floor(const double* depth, const std::uint8_t* occupied, std::int64_t h, std::int64_t w, double res,
                 double floor_slope, double behind_m, float* out);

// float32 of the plane's depth a + b x + c y, computed in float64 in that order (as FencePlane.depth, then
// astype(float32)); defined in plane.cpp, which is compiled without FMA contraction.
float plane_depth_at(double a, double b, double c, double x, double y);

// LZF decompression (liblzf format, as used by PCD binary_compressed). Returns bytes written, or -1 on a
// malformed stream (back-reference before the start, output overrun, truncated input).
std::int64_t lzf_decompress(const std::uint8_t* in, std::size_t in_len, std::uint8_t* out, std::size_t out_len);

}  // namespace freespace
