// Python bindings of freespace._native. Every entry point checks shape, dtype, contiguity and writability
// of what it is given and raises ValueError / TypeError rather than reading or writing out of bounds.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>
#include <nanobind/stl/optional.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <tuple>

#include "cgm.hpp"
#include "cgmnet.hpp"

namespace nb = nanobind;
using namespace freespace;

namespace {

using AnyIn = nb::ndarray<nb::ro, nb::device::cpu>;
using AnyOut = nb::ndarray<nb::device::cpu>;
// (x_min, x_max, y_min, y_max, z_min, z_max, res, W, H, nearest): nearest 1 = channel 1 is min z, 0 = mean z.
using GridTuple =
    std::tuple<double, double, double, double, double, double, double, std::int64_t, std::int64_t, std::int64_t>;

constexpr std::int64_t kMaxCells = 20000;

GridParams parse_grid(const GridTuple& t) {
    GridParams g{std::get<0>(t), std::get<1>(t), std::get<2>(t), std::get<3>(t), std::get<4>(t),
                 std::get<5>(t), std::get<6>(t), std::get<7>(t), std::get<8>(t), std::get<9>(t) != 0};
    if (std::get<9>(t) != 0 && std::get<9>(t) != 1) throw std::invalid_argument("grid: nearest must be 0 or 1");
    const double vals[] = {g.x_min, g.x_max, g.y_min, g.y_max, g.z_min, g.z_max, g.res};
    for (double v : vals)
        if (!std::isfinite(v)) throw std::invalid_argument("grid: every bound and the resolution must be finite");
    if (!(g.res > 0)) throw std::invalid_argument("grid: resolution must be > 0");
    if (!(g.x_min < g.x_max && g.y_min < g.y_max && g.z_min < g.z_max))
        throw std::invalid_argument("grid: need x_min < x_max, y_min < y_max, z_min < z_max");
    if (g.width < 1 || g.height < 1 || g.width > kMaxCells || g.height > kMaxCells)
        throw std::invalid_argument("grid: width and height must be in [1, 20000] cells");
    return g;
}

std::string shape_str(const nb::ndarray<nb::ro, nb::device::cpu>& a) {
    std::string s = "(";
    for (size_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
    return s + (a.ndim() == 1 ? ",)" : ")");
}

bool c_contiguous(std::size_t ndim, const std::int64_t* strides, const std::size_t* shape) {
    for (std::size_t i = 0; i < ndim; ++i)
        if (shape[i] == 0) return true;  // nothing to read, whatever the strides (NumPy calls it contiguous too)
    std::int64_t expect = 1;
    for (std::size_t i = ndim; i-- > 0;) {
        if (shape[i] != 1 && strides[i] != expect) return false;
        expect *= static_cast<std::int64_t>(shape[i]);
    }
    return true;
}

// Whether a's data pointer is a multiple of its element size: NumPy arrays over a byte buffer at an odd offset
// are not, and reading a double or float through a misaligned pointer is undefined behaviour (the vectorised
// loops assume natural alignment).
template <typename A>
bool is_aligned(const A& a) {
    const std::size_t item = (a.dtype().bits + 7) / 8;
    return item <= 1 || a.size() == 0 || reinterpret_cast<std::uintptr_t>(a.data()) % item == 0;
}

// C-contiguous and aligned (is_aligned): what every kernel reads and writes.
template <typename A>
bool is_c_contig(const A& a) {
    if (!is_aligned(a)) return false;
    std::int64_t strides[8];
    std::size_t shape[8];
    if (a.ndim() > 8) return false;
    for (std::size_t i = 0; i < a.ndim(); ++i) {
        strides[i] = a.stride(i);
        shape[i] = a.shape(i);
    }
    return c_contiguous(a.ndim(), strides, shape);
}

// The accumulators of one grid: count uint32 (H, W), sum_z and min_z float64 (H, W), all C-contiguous.
void check_accumulators(const AnyOut& count, const AnyOut& sum_z, const AnyOut& min_z, const GridParams& g) {
    auto check = [&](const AnyOut& a, const char* name, nb::dlpack::dtype dt, const char* dts) {
        if (a.ndim() != 2 || static_cast<std::int64_t>(a.shape(0)) != g.height ||
            static_cast<std::int64_t>(a.shape(1)) != g.width)
            throw std::invalid_argument(std::string(name) + " must have shape (H, W) = (" +
                                        std::to_string(g.height) + ", " + std::to_string(g.width) + ")");
        if (a.dtype() != dt) throw nb::type_error((std::string(name) + " must be " + dts).c_str());
        if (!is_c_contig(a)) throw std::invalid_argument(std::string(name) + " must be C-contiguous and aligned");
    };
    check(count, "count", nb::dtype<std::uint32_t>(), "uint32");
    check(sum_z, "sum_z", nb::dtype<double>(), "float64");
    check(min_z, "min_z", nb::dtype<double>(), "float64");
}

void check_out(const AnyOut& out, const GridParams& g) {
    if (out.ndim() != 3 || out.shape(0) != 2 || static_cast<std::int64_t>(out.shape(1)) != g.height ||
        static_cast<std::int64_t>(out.shape(2)) != g.width)
        throw std::invalid_argument("out must have shape (2, H, W) = (2, " + std::to_string(g.height) + ", " +
                                    std::to_string(g.width) + ")");
    if (out.dtype() != nb::dtype<float>()) throw nb::type_error("out must be float32");
    if (!is_c_contig(out)) throw std::invalid_argument("out must be C-contiguous and aligned");
}

// Checked view of an (N, 3) float32 / float64 C-contiguous cloud.
struct Points {
    const void* data;
    std::int64_t n;
    bool f32;
};

Points check_points(const AnyIn& points) {
    if (points.ndim() != 2 || points.shape(1) != 3)
        throw std::invalid_argument("points must have shape (N, 3), got " + shape_str(points));
    const bool f32 = points.dtype() == nb::dtype<float>();
    if (!f32 && points.dtype() != nb::dtype<double>()) throw nb::type_error("points must be float32 or float64");
    const auto n = static_cast<std::int64_t>(points.shape(0));
    if (n > 0 && !is_c_contig(points)) throw std::invalid_argument("points must be C-contiguous and aligned");
    return {points.data(), n, f32};
}

std::int64_t run_points(const Points& p, const GridParams& g, std::uint32_t* count, double* sum_z, double* min_z,
                        float* out) {
    nb::gil_scoped_release release;
    if (p.f32) return accumulate_points(static_cast<const float*>(p.data), p.n, g, count, sum_z, min_z, out);
    return accumulate_points(static_cast<const double*>(p.data), p.n, g, count, sum_z, min_z, out);
}

std::int64_t py_accumulate_points(AnyIn points, const GridTuple& grid, AnyOut count, AnyOut sum_z, AnyOut min_z) {
    const GridParams g = parse_grid(grid);
    check_accumulators(count, sum_z, min_z, g);
    const Points p = check_points(points);
    return run_points(p, g, static_cast<std::uint32_t*>(count.data()), static_cast<double*>(sum_z.data()),
                      static_cast<double*>(min_z.data()), nullptr);
}

std::int64_t py_cgm_points(AnyIn points, const GridTuple& grid, AnyOut out) {
    const GridParams g = parse_grid(grid);
    check_out(out, g);
    const Points p = check_points(points);
    return run_points(p, g, nullptr, nullptr, nullptr, static_cast<float*>(out.data()));
}

struct DepthArgs {
    double scale, fx, fy, cx, cy;
    std::int64_t stride;
};

void check_depth(const AnyIn& depth, const DepthArgs& a) {
    if (depth.ndim() != 2) throw std::invalid_argument("depth must have shape (H, W), got " + shape_str(depth));
    if (depth.dtype() != nb::dtype<std::uint16_t>()) throw nb::type_error("depth must be uint16 (z16)");
    if (!is_c_contig(depth)) throw std::invalid_argument("depth must be C-contiguous and aligned");
    const double vals[] = {a.scale, a.fx, a.fy, a.cx, a.cy};
    for (double v : vals)
        if (!std::isfinite(v)) throw std::invalid_argument("depth scale and intrinsics must be finite");
    if (!(a.scale > 0) || !(a.fx > 0) || !(a.fy > 0)) throw std::invalid_argument("depth scale, fx, fy must be > 0");
    if (a.stride < 1) throw std::invalid_argument("stride must be >= 1");
    // Every ray slope and every depth must be finite so that x = z * slope is finite (never NaN or inf).
    const double rows = static_cast<double>(depth.shape(0)), cols = static_cast<double>(depth.shape(1));
    const double slopes[] = {(0.0 - a.cx) / a.fx, (cols - a.cx) / a.fx, (0.0 - a.cy) / a.fy,
                             (rows - a.cy) / a.fy, 65535.0 * a.scale};
    for (double v : slopes)
        if (!std::isfinite(v) || std::fabs(v) > 1e12)
            throw std::invalid_argument("depth scale or intrinsics give non-finite ray slopes or depths");
}

std::int64_t run_depth(const AnyIn& depth, const DepthArgs& a, const GridParams& g, std::uint32_t* count,
                       double* sum_z, double* min_z, float* out) {
    const auto rows = static_cast<std::int64_t>(depth.shape(0));
    const auto cols = static_cast<std::int64_t>(depth.shape(1));
    const auto* data = static_cast<const std::uint16_t*>(depth.data());
    nb::gil_scoped_release release;
    return accumulate_depth(data, rows, cols, a.scale, a.fx, a.fy, a.cx, a.cy, a.stride, g, count, sum_z, min_z,
                            out);
}

std::int64_t py_accumulate_depth(AnyIn depth, double scale, double fx, double fy, double cx, double cy,
                                 std::int64_t stride, const GridTuple& grid, AnyOut count, AnyOut sum_z,
                                 AnyOut min_z) {
    const GridParams g = parse_grid(grid);
    check_accumulators(count, sum_z, min_z, g);
    const DepthArgs a{scale, fx, fy, cx, cy, stride};
    check_depth(depth, a);
    return run_depth(depth, a, g, static_cast<std::uint32_t*>(count.data()), static_cast<double*>(sum_z.data()),
                     static_cast<double*>(min_z.data()), nullptr);
}

std::int64_t py_cgm_depth(AnyIn depth, double scale, double fx, double fy, double cx, double cy,
                          std::int64_t stride, const GridTuple& grid, AnyOut out) {
    const GridParams g = parse_grid(grid);
    check_out(out, g);
    const DepthArgs a{scale, fx, fy, cx, cy, stride};
    check_depth(depth, a);
    return run_depth(depth, a, g, nullptr, nullptr, nullptr, static_cast<float*>(out.data()));
}

void py_finalize(AnyOut count, AnyOut sum_z, AnyOut min_z, AnyOut out, bool nearest) {
    if (count.ndim() != 2) throw std::invalid_argument("count must have shape (H, W)");
    const GridParams g{0, 1, 0, 1, 0, 1, 1, static_cast<std::int64_t>(count.shape(1)),
                       static_cast<std::int64_t>(count.shape(0)), nearest};
    check_accumulators(count, sum_z, min_z, g);
    check_out(out, g);
    const auto* c = static_cast<const std::uint32_t*>(count.data());
    const auto* s = static_cast<const double*>(sum_z.data());
    const auto* mz = static_cast<const double*>(min_z.data());
    auto* o = static_cast<float*>(out.data());
    nb::gil_scoped_release release;
    finalize(c, s, nearest ? mz : nullptr, g.width * g.height, o);
}

nb::bytes py_lzf_decompress(nb::bytes data, std::int64_t expected_size) {
    // Callers check expected_size against the file before asking; the cap is a second guard.
    if (expected_size < 0 || expected_size > (std::int64_t{1} << 34))
        throw std::invalid_argument("lzf: expected size out of range");
    const auto* in = reinterpret_cast<const std::uint8_t*>(data.c_str());
    const std::size_t in_len = data.size();
    // A 3-byte back-reference yields at most 264 bytes (freespace.io.lzf.MAX_RATIO): refuse a size no stream of
    // this length can reach before allocating it (and zeroing up to 16 GiB).
    if (static_cast<std::uint64_t>(expected_size) > 88 * static_cast<std::uint64_t>(in_len))
        throw std::invalid_argument("lzf: a stream of " + std::to_string(in_len) + " bytes cannot expand to " +
                                    std::to_string(expected_size));
    std::string out(static_cast<std::size_t>(expected_size), '\0');
    std::int64_t written;
    {
        nb::gil_scoped_release release;
        written = lzf_decompress(in, in_len, reinterpret_cast<std::uint8_t*>(out.data()), out.size());
    }
    if (written < 0) throw std::invalid_argument("lzf: malformed compressed stream");
    if (written != expected_size)
        throw std::invalid_argument("lzf: stream holds " + std::to_string(written) + " bytes, expected " +
                                    std::to_string(expected_size));
    return nb::bytes(out.data(), out.size());
}

// A 1-D float64 C-contiguous array's data, checked.
const double* vector_f64(const AnyIn& a, const char* name, std::int64_t* n) {
    if (a.ndim() != 1) throw std::invalid_argument(std::string(name) + " must be 1-D, got " + shape_str(a));
    if (a.dtype() != nb::dtype<double>()) throw nb::type_error((std::string(name) + " must be float64").c_str());
    if ((a.shape(0) > 1 && a.stride(0) != 1) || !is_aligned(a))
        throw std::invalid_argument(std::string(name) + " must be contiguous and aligned");
    *n = static_cast<std::int64_t>(a.shape(0));
    return static_cast<const double*>(a.data());
}

std::pair<nb::ndarray<nb::numpy, std::int64_t, nb::ndim<1>>, nb::ndarray<nb::numpy, std::int64_t, nb::ndim<1>>>
py_plane_vote(AnyIn x, AnyIn y, AnyIn z, AnyIn slopes_x, AnyIn slopes_y, double lo, double bin_m,
              std::int64_t n_bins) {
    std::int64_t n, ny, nz, n_b, n_c;
    const double* px = vector_f64(x, "x", &n);
    const double* py = vector_f64(y, "y", &ny);
    const double* pz = vector_f64(z, "z", &nz);
    const double* pb = vector_f64(slopes_x, "slopes_x", &n_b);
    const double* pc = vector_f64(slopes_y, "slopes_y", &n_c);
    if (ny != n || nz != n) throw std::invalid_argument("x, y and z must have the same length");
    if (n < 1 || n_b < 1 || n_c < 1) throw std::invalid_argument("plane_vote needs at least one cell and slope");
    if (!std::isfinite(lo) || !std::isfinite(bin_m) || !(bin_m > 0))
        throw std::invalid_argument("plane_vote: lo must be finite and bin_m finite and > 0");
    if (n_bins < 2 || n_bins > (std::int64_t{1} << 24))
        throw std::invalid_argument("plane_vote: n_bins must be in [2, 2^24]");
    const auto m = static_cast<std::size_t>(n_bins - 1);
    auto* votes = new std::int64_t[m];
    auto* slope = new std::int64_t[m];
    nb::capsule own_votes(votes, [](void* p) noexcept { delete[] static_cast<std::int64_t*>(p); });
    nb::capsule own_slope(slope, [](void* p) noexcept { delete[] static_cast<std::int64_t*>(p); });
    bool ok;
    {
        nb::gil_scoped_release release;
        ok = plane_vote(px, py, pz, n, pb, n_b, pc, n_c, lo, bin_m, n_bins, votes, slope);
    }
    if (!ok) throw std::invalid_argument("plane_vote: a residual depth falls outside the bins (or is not finite)");
    return {nb::ndarray<nb::numpy, std::int64_t, nb::ndim<1>>(votes, {m}, own_votes),
            nb::ndarray<nb::numpy, std::int64_t, nb::ndim<1>>(slope, {m}, own_slope)};
}

// A C-contiguous array's data with the given dtype, checked.
template <typename T>
const T* array_of(const AnyIn& a, const char* name, std::size_t ndim, const char* dtype_name) {
    if (a.ndim() != ndim)
        throw std::invalid_argument(std::string(name) + " must be " + std::to_string(ndim) + "-D, got " + shape_str(a));
    if (a.dtype() != nb::dtype<T>()) throw nb::type_error((std::string(name) + " must be " + dtype_name).c_str());
    if (!is_c_contig(a)) throw std::invalid_argument(std::string(name) + " must be C-contiguous and aligned");
    return static_cast<const T*>(a.data());
}

// (a, b, c, support, cells) of the fence plane, or None for a map with no occupied cell.
// The fit's vectors and scalars, checked: cell centres xs (w) and ys (h), slopes, corners.
struct PlaneInputs {
    const double *xs, *ys, *sb, *sc, *corners;
    std::int64_t n_b, n_c;
    PlaneFitParams params;
};

PlaneInputs plane_inputs(std::int64_t h, std::int64_t w, AnyIn& xs, AnyIn& ys, AnyIn& slopes_x, AnyIn& slopes_y,
                         AnyIn& corners, double bin_m, std::int64_t max_votes, double max_slope_x,
                         double max_slope_y, double floor_slope_y, double front_m, double front_weight,
                         std::int64_t candidates, double resolution) {
    if (h < 1 || w < 1 || h > kMaxCells || w > kMaxCells)
        throw std::invalid_argument("fit_plane: the map must be 1 to 20000 cells along each axis");
    PlaneInputs in{};
    std::int64_t nx, ny, n_corners;
    in.xs = vector_f64(xs, "xs", &nx);
    in.ys = vector_f64(ys, "ys", &ny);
    in.sb = vector_f64(slopes_x, "slopes_x", &in.n_b);
    in.sc = vector_f64(slopes_y, "slopes_y", &in.n_c);
    in.corners = vector_f64(corners, "corners", &n_corners);
    if (nx != w || ny != h) throw std::invalid_argument("xs and ys must have one entry per column and row");
    if (in.n_b < 1 || in.n_c < 1) throw std::invalid_argument("fit_plane needs at least one slope along each axis");
    if (n_corners != 8) throw std::invalid_argument("corners must hold 4 (x, y) pairs");
    const std::pair<const double*, std::int64_t> vectors[] = {
        {in.xs, nx}, {in.ys, ny}, {in.sb, in.n_b}, {in.sc, in.n_c}, {in.corners, 8}};
    for (const auto& [v, len] : vectors)
        for (std::int64_t i = 0; i < len; ++i)
            if (!std::isfinite(v[i]))
                throw std::invalid_argument("fit_plane: cell centres, slopes and corners must be finite");
    if (!std::isfinite(bin_m) || !(bin_m > 0) || !std::isfinite(resolution) || !(resolution > 0))
        throw std::invalid_argument("fit_plane: bin_m and resolution must be finite and > 0");
    if (max_votes < 1) throw std::invalid_argument("fit_plane: max_votes must be >= 1");
    if (std::isnan(max_slope_x) || std::isnan(max_slope_y) || std::isnan(floor_slope_y) || !std::isfinite(front_m) ||
        !std::isfinite(front_weight))
        throw std::invalid_argument("fit_plane: slope limits must not be NaN; front_m, front_weight finite");
    in.params = PlaneFitParams{bin_m,   max_votes,    max_slope_x, max_slope_y, floor_slope_y,
                               front_m, front_weight, candidates,  resolution};
    return in;
}

// Runs the fit (GIL released) on checked inputs; None for no occupied cell, else (a, b, c, support, cells).
nb::object run_fit(const double* pd, const std::uint8_t* po, std::int64_t h, std::int64_t w, const PlaneInputs& in,
                   PlaneFit* fit) {
    for (std::int64_t i = 0; i < h * w; ++i)
        if (po[i] && !std::isfinite(pd[i]))
            throw std::invalid_argument("fit_plane: an occupied cell's depth is not finite");
    int status;
    {
        nb::gil_scoped_release release;
        status = fit_plane(pd, po, h, w, in.xs, in.ys, in.sb, in.n_b, in.sc, in.n_c, in.corners, in.params, fit);
    }
    if (status < 0) throw std::invalid_argument("fit_plane: a residual depth falls outside the vote's bins");
    if (status == 0) return nb::none();
    return nb::make_tuple(fit->a, fit->b, fit->c, fit->support, fit->cells);
}

nb::object py_fit_plane(AnyIn depth, AnyIn occupied, AnyIn xs, AnyIn ys, AnyIn slopes_x, AnyIn slopes_y,
                        AnyIn corners, double bin_m, std::int64_t max_votes, double max_slope_x, double max_slope_y,
                        double floor_slope_y, double front_m, double front_weight, std::int64_t candidates,
                        double resolution) {
    const double* pd = array_of<double>(depth, "depth", 2, "float64");
    const std::uint8_t* po = array_of<std::uint8_t>(occupied, "occupied", 2, "uint8");
    const auto h = static_cast<std::int64_t>(depth.shape(0)), w = static_cast<std::int64_t>(depth.shape(1));
    if (occupied.shape(0) != depth.shape(0) || occupied.shape(1) != depth.shape(1))
        throw std::invalid_argument("occupied must have the shape of depth");
    const PlaneInputs in = plane_inputs(h, w, xs, ys, slopes_x, slopes_y, corners, bin_m, max_votes, max_slope_x,
                                        max_slope_y, floor_slope_y, front_m, front_weight, candidates, resolution);
    PlaneFit fit;
    return run_fit(pd, po, h, w, in, &fit);
}

// The fit on a float32 CGM (2, H, W) (occupied: channel 0 > 0; depth: channel 1, widened to float64), and the
// plane's depth at the cell centres written to out (H, W) float32, as float32(a + b x + c y) in float64 (zeros
// for a map with no occupied cell), and where floor_cells_slope is not NaN the floor-like cells at their own
// depth - floor_behind_m (refer_floor): freespace.models.NativeCGMNet.side_input in one call.
nb::object py_fence_depth(AnyIn cgm, AnyIn xs, AnyIn ys, AnyIn slopes_x, AnyIn slopes_y, AnyIn corners,
                          double bin_m, std::int64_t max_votes, double max_slope_x, double max_slope_y,
                          double floor_slope_y, double front_m, double front_weight, std::int64_t candidates,
                          double resolution, double floor_cells_slope, double floor_behind_m, AnyOut out) {
    if (cgm.ndim() != 3 || cgm.shape(0) != 2) throw std::invalid_argument("cgm must have shape (2, H, W), got " + shape_str(cgm));
    if (cgm.dtype() != nb::dtype<float>()) throw nb::type_error("cgm must be float32");
    if (!is_c_contig(cgm)) throw std::invalid_argument("cgm must be C-contiguous and aligned");
    const auto h = static_cast<std::int64_t>(cgm.shape(1)), w = static_cast<std::int64_t>(cgm.shape(2));
    if (!std::isfinite(floor_behind_m))
        throw std::invalid_argument("fence_depth: floor_behind_m must be finite (floor_cells_slope NaN: no floor)");
    if (out.ndim() != 2 || static_cast<std::int64_t>(out.shape(0)) != h || static_cast<std::int64_t>(out.shape(1)) != w ||
        out.dtype() != nb::dtype<float>() || !is_c_contig(out))
        throw std::invalid_argument("out must be an aligned C-contiguous float32 array of the map's (H, W)");
    const PlaneInputs in = plane_inputs(h, w, xs, ys, slopes_x, slopes_y, corners, bin_m, max_votes, max_slope_x,
                                        max_slope_y, floor_slope_y, front_m, front_weight, candidates, resolution);
    const auto* c = static_cast<const float*>(cgm.data());
    const std::int64_t cells = h * w;
    thread_local std::vector<double> depth;
    thread_local std::vector<std::uint8_t> occupied;
    depth.resize(static_cast<std::size_t>(cells));
    occupied.resize(depth.size());
    for (std::int64_t i = 0; i < cells; ++i) {
        occupied[i] = c[i] > 0.0f;
        depth[i] = static_cast<double>(c[cells + i]);
    }
    PlaneFit fit;
    nb::object result = run_fit(depth.data(), occupied.data(), h, w, in, &fit);
    auto* o = static_cast<float*>(out.data());
    if (result.is_none()) {
        std::fill(o, o + cells, 0.0f);
    } else {
        for (std::int64_t i = 0; i < h; ++i)
            for (std::int64_t j = 0; j < w; ++j) o[i * w + j] = plane_depth_at(fit.a, fit.b, fit.c, in.xs[j], in.ys[i]);
        if (!std::isnan(floor_cells_slope))
            refer_floor(depth.data(), occupied.data(), h, w, resolution, floor_cells_slope, floor_behind_m, o);
    }
    return result;
}


// A float32 C-contiguous array of exactly `shape`, checked; its data.
const float* f32_array(const AnyIn& a, const char* name, std::initializer_list<std::int64_t> shape) {
    std::string want = "(";
    std::size_t i = 0;
    bool ok = a.ndim() == shape.size();
    for (std::int64_t s : shape) {
        want += (i ? ", " : "") + std::to_string(s);
        if (ok && static_cast<std::int64_t>(a.shape(i)) != s) ok = false;
        ++i;
    }
    want += shape.size() == 1 ? ",)" : ")";
    if (!ok) throw std::invalid_argument(std::string(name) + " must have shape " + want + ", got " + shape_str(a));
    if (a.dtype() != nb::dtype<float>()) throw nb::type_error((std::string(name) + " must be float32").c_str());
    if (!is_c_contig(a)) throw std::invalid_argument(std::string(name) + " must be C-contiguous and aligned");
    return static_cast<const float*>(a.data());
}

// (count transform 0 none / 1 log1p / 2 occupancy, depth_reference 0/1/2, clip, clip_lo, clip_hi, mean0, mean1,
// std0, std1)
using NormTuple = std::tuple<std::int64_t, std::int64_t, bool, double, double, double, double, double, double>;

// The pool head's (conv3_w, conv3_b, conv4_w, conv4_b, conv5_w, conv5_b) in torch's layout.
using PoolTuple = std::tuple<AnyIn, AnyIn, AnyIn, AnyIn, AnyIn, AnyIn>;

CGMNetEngine* make_engine(std::int64_t height, std::int64_t width, const NormTuple& nt, AnyIn w1, AnyIn b1,
                          AnyIn w2, AnyIn b2, AnyIn fc1_w, AnyIn fc1_b, AnyIn fc2_w, AnyIn fc2_b, bool int8,
                          std::optional<PoolTuple> pool) {
    CGMNetNorm n;
    if (std::get<0>(nt) < 0 || std::get<0>(nt) > 2) throw std::invalid_argument("count transform must be 0, 1 or 2");
    n.count_transform = static_cast<int>(std::get<0>(nt));
    n.depth_reference = static_cast<int>(std::get<1>(nt));
    n.clip = std::get<2>(nt);
    n.clip_lo = static_cast<float>(std::get<3>(nt));
    n.clip_hi = static_cast<float>(std::get<4>(nt));
    n.mean[0] = static_cast<float>(std::get<5>(nt));
    n.mean[1] = static_cast<float>(std::get<6>(nt));
    n.std_[0] = static_cast<float>(std::get<7>(nt));
    n.std_[1] = static_cast<float>(std::get<8>(nt));
    if (std::get<1>(nt) < 0 || std::get<1>(nt) > 2) throw std::invalid_argument("depth_reference must be 0, 1 or 2");
    if (!(n.std_[0] > 0) || !(n.std_[1] > 0) || !std::isfinite(n.mean[0]) || !std::isfinite(n.mean[1]) ||
        !std::isfinite(n.std_[0]) || !std::isfinite(n.std_[1]))
        throw std::invalid_argument("normalisation: finite means and positive finite stds");
    if (n.clip && !(n.clip_lo < n.clip_hi)) throw std::invalid_argument("depth clip must be lo < hi");
    if (height < 10 || width < 10 || height > kMaxCells || width > kMaxCells)
        throw std::invalid_argument("the grid must be 10 to 20000 cells a side");
    if (w1.ndim() != 4 || w2.ndim() != 4 || fc1_w.ndim() != 2 || fc2_w.ndim() != 2)
        throw std::invalid_argument("conv weights must be 4-D, fc weights 2-D");
    const auto c1 = static_cast<std::int64_t>(w1.shape(0));
    const auto c2 = static_cast<std::int64_t>(w2.shape(0));
    const auto hidden = static_cast<std::int64_t>(fc1_w.shape(0));
    const auto classes = static_cast<std::int64_t>(fc2_w.shape(0));
    const std::int64_t h2 = ((height - 2) / 2 - 2) / 2, w2s = ((width - 2) / 2 - 2) / 2;
    const float* pw1 = f32_array(w1, "conv1 weight", {c1, 2, 3, 3});
    const float* pb1 = f32_array(b1, "conv1 bias", {c1});
    const float* pw2 = f32_array(w2, "conv2 weight", {c2, c1, 3, 3});
    const float* pb2 = f32_array(b2, "conv2 bias", {c2});
    CGMNetPoolHead head;
    if (pool.has_value()) {
        const AnyIn& w3 = std::get<0>(*pool);
        if (w3.ndim() != 4) throw std::invalid_argument("conv3 weight must be 4-D");
        const auto c3 = static_cast<std::int64_t>(w3.shape(0));
        head.channels = c3;
        head.w3 = f32_array(w3, "conv3 weight", {c3, c2, 3, 3});
        head.b3 = f32_array(std::get<1>(*pool), "conv3 bias", {c3});
        head.w4 = f32_array(std::get<2>(*pool), "conv4 weight", {c3, c3, 3, 3});
        head.b4 = f32_array(std::get<3>(*pool), "conv4 bias", {c3});
        head.w5 = f32_array(std::get<4>(*pool), "conv5 weight", {c3, c3, 3, 3});
        head.b5 = f32_array(std::get<5>(*pool), "conv5 bias", {c3});
    }
    const std::int64_t fc1_in = pool.has_value() ? 2 * head.channels : c2 * h2 * w2s;
    const float* pf1 = f32_array(fc1_w, "fc1 weight", {hidden, fc1_in});
    const float* pfb1 = f32_array(fc1_b, "fc1 bias", {hidden});
    const float* pf2 = f32_array(fc2_w, "fc2 weight", {classes, hidden});
    const float* pfb2 = f32_array(fc2_b, "fc2 bias", {classes});
    nb::gil_scoped_release release;
    return new CGMNetEngine(height, width, n, c1, pw1, pb1, c2, pw2, pb2, hidden, pf1, pfb1, classes, pf2, pfb2,
                            int8, pool.has_value() ? &head : nullptr);
}

const float* engine_inputs(const CGMNetEngine& e, const AnyIn& cgm, const std::optional<AnyIn>& reference,
                           const float** ref) {
    const float* x = f32_array(cgm, "cgm", {2, e.height(), e.width()});
    *ref = nullptr;
    if (reference.has_value()) *ref = f32_array(*reference, "reference", {e.height(), e.width()});
    return x;
}

std::pair<std::vector<float>, std::int64_t> engine_forward(const CGMNetEngine& e, AnyIn cgm,
                                                           std::optional<AnyIn> reference) {
    const float* ref;
    const float* x = engine_inputs(e, cgm, reference, &ref);
    if (e.needs_reference() && ref == nullptr) throw std::invalid_argument("this network needs the fence-plane reference map");
    std::vector<float> logits(static_cast<std::size_t>(e.classes()));
    std::int64_t rows;
    {
        nb::gil_scoped_release release;
        rows = e.forward(x, ref, logits.data());
    }
    return {logits, rows};
}

void engine_features(const CGMNetEngine& e, AnyIn cgm, std::optional<AnyIn> reference, AnyOut out) {
    const float* ref;
    const float* x = engine_inputs(e, cgm, reference, &ref);
    if (e.needs_reference() && ref == nullptr) throw std::invalid_argument("this network needs the fence-plane reference map");
    if (out.ndim() != 1 || static_cast<std::int64_t>(out.shape(0)) != e.feature_count() ||
        out.dtype() != nb::dtype<float>() || !is_c_contig(out))
        throw std::invalid_argument("out must be a contiguous float32 array of " + std::to_string(e.feature_count()));
    auto* o = static_cast<float*>(out.data());
    nb::gil_scoped_release release;
    e.features(x, ref, o);
}

void engine_set_reference(CGMNetEngine& e, AnyIn r) {
    const float* p = f32_array(r, "reference vector", {e.feature_count()});
    nb::gil_scoped_release release;
    e.set_reference(p);
}

}  // namespace

NB_MODULE(_native, m) {
    m.doc() = "freespace native kernels: Collision Grid Map accumulation, the fence-plane vote, LZF decompression.";
    nb::class_<CGMNetEngine>(m, "CGMNetEngine")
        .def(nb::new_(&make_engine), nb::arg("height"), nb::arg("width"), nb::arg("norm"), nb::arg("conv1_w"),
             nb::arg("conv1_b"), nb::arg("conv2_w"), nb::arg("conv2_b"), nb::arg("fc1_w"), nb::arg("fc1_b"),
             nb::arg("fc2_w"), nb::arg("fc2_b"), nb::arg("int8"), nb::arg("pool_head").none() = nb::none(),
             "CGMNet batch-1 inference from its float32 weights in torch's layout (fc1 kept float32 or int8); "
             "pool_head: the pool head's (conv3_w, conv3_b, conv4_w, conv4_b, conv5_w, conv5_b), fc1 then "
             "(hidden, 2 c3)")
        .def("forward", &engine_forward, nb::arg("cgm"), nb::arg("reference").none() = nb::none(),
             "(logits, FC 1 weight rows read) of one raw (2, H, W) float32 CGM")
        .def("features", &engine_features, nb::arg("cgm"), nb::arg("reference").none(), nb::arg("out"),
             "the features entering FC 1, torch's flatten order, into out")
        .def("set_reference", &engine_set_reference, nb::arg("vector"),
             "FC 1's reference vector (features, torch order): rows where a feature equals it are skipped")
        .def_prop_ro("feature_count", &CGMNetEngine::feature_count)
        .def_prop_ro("int8", &CGMNetEngine::int8)
        .def_prop_ro("pool_head", &CGMNetEngine::pool_head);
    m.def("accumulate_points", &py_accumulate_points, nb::arg("points"), nb::arg("grid"), nb::arg("count"),
          nb::arg("sum_z"), nb::arg("min_z"),
          "Bin (N, 3) float32/float64 points into count (H, W) uint32, sum_z (H, W) float64 and min_z (H, W) "
          "float64 (lowered to each cell's smallest z; start it at +inf); returns the number of points kept. "
          "grid = (x_min, x_max, y_min, y_max, z_min, z_max, res, W, H, nearest).");
    m.def("accumulate_depth", &py_accumulate_depth, nb::arg("depth"), nb::arg("scale"), nb::arg("fx"),
          nb::arg("fy"), nb::arg("cx"), nb::arg("cy"), nb::arg("stride"), nb::arg("grid"), nb::arg("count"),
          nb::arg("sum_z"), nb::arg("min_z"),
          "Bin a z16 depth image (H, W) uint16 straight into the accumulators, without building the cloud.");
    m.def("cgm_points", &py_cgm_points, nb::arg("points"), nb::arg("grid"), nb::arg("out"),
          "Write the CGM of (N, 3) points into out (2, H, W) float32 (channel 1: mean z, or min z where the "
          "grid's nearest is 1); returns the number of points kept.");
    m.def("cgm_depth", &py_cgm_depth, nb::arg("depth"), nb::arg("scale"), nb::arg("fx"), nb::arg("fy"),
          nb::arg("cx"), nb::arg("cy"), nb::arg("stride"), nb::arg("grid"), nb::arg("out"),
          "Write the CGM of a z16 depth image (H, W) uint16 into out (2, H, W) float32.");
    m.def("finalize", &py_finalize, nb::arg("count"), nb::arg("sum_z"), nb::arg("min_z"), nb::arg("out"),
          nb::arg("nearest"),
          "Write out (2, H, W) float32: count and mean z, or min z with nearest (0 where empty).");
    m.def("plane_vote", &py_plane_vote, nb::arg("x"), nb::arg("y"), nb::arg("z"), nb::arg("slopes_x"),
          nb::arg("slopes_y"), nb::arg("lo"), nb::arg("bin_m"), nb::arg("n_bins"),
          "Fence-plane Hough vote over cells x, y, z (float64, metres): (votes, slope), each int64 (n_bins - 1,): "
          "for every pair of adjacent bins the most cells any slope puts there and that slope's index "
          "i_x * len(slopes_y) + i_y.");
    m.def("fit_plane", &py_fit_plane, nb::arg("depth"), nb::arg("occupied"), nb::arg("xs"), nb::arg("ys"),
          nb::arg("slopes_x"), nb::arg("slopes_y"), nb::arg("corners"), nb::arg("bin_m"), nb::arg("max_votes"),
          nb::arg("max_slope_x"), nb::arg("max_slope_y"), nb::arg("floor_slope_y"), nb::arg("front_m"),
          nb::arg("front_weight"), nb::arg("candidates"), nb::arg("resolution"),
          "The whole fence-plane fit of freespace.grid.plane.fit_fence_plane on depth (H, W) float64 and "
          "occupied (H, W) uint8: (a, b, c, support, cells), or None when no cell is occupied.");
    m.def("fence_depth", &py_fence_depth, nb::arg("cgm"), nb::arg("xs"), nb::arg("ys"), nb::arg("slopes_x"),
          nb::arg("slopes_y"), nb::arg("corners"), nb::arg("bin_m"), nb::arg("max_votes"), nb::arg("max_slope_x"),
          nb::arg("max_slope_y"), nb::arg("floor_slope_y"), nb::arg("front_m"), nb::arg("front_weight"),
          nb::arg("candidates"), nb::arg("resolution"), nb::arg("floor_cells_slope"), nb::arg("floor_behind_m"),
          nb::arg("out"),
          "fit_plane on a float32 CGM (2, H, W), and the plane's depth at the cell centres into out (H, W) "
          "float32 (zeros when no cell is occupied), the floor-like cells (dz/dy < -floor_cells_slope; NaN: none) "
          "at their own depth - floor_behind_m: (a, b, c, support, cells) or None.");
    m.def("lzf_decompress", &py_lzf_decompress, nb::arg("data"), nb::arg("expected_size"),
          "Decompress an LZF stream that must expand to exactly expected_size bytes.");
}
