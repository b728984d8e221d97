// CGMNet batch-1 inference (see cgmnet.hpp). Built with FMA contraction allowed (CMakeLists.txt): this file
// matches its torch oracle to float rounding, not to the bit.
#include "cgmnet.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define FREESPACE_NN_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define FREESPACE_NN_CLONES
#endif

namespace freespace {
namespace {

constexpr std::int64_t kLanes = 16;  // output channels per block: one AVX-512 register, two AVX2 ones

std::int64_t pad8(std::int64_t n) { return (n + 7) / 8 * 8; }

// Buffers of one forward pass, kept per thread between calls: a fresh allocation of the 0.5 MB conv 1 map on
// every call went to mmap and page faults.
struct Scratch {
    std::vector<float> x, mid, out2, f, val, acc, pad, out3, out4, out5;
    std::vector<std::int32_t> idx;
    std::vector<std::uint8_t> busy, live1, live2, live3, live4, busy_pad, row_any;
};

Scratch& scratch() {
    thread_local Scratch s;
    return s;
}

template <typename T>
T* sized(std::vector<T>& v, std::int64_t n) {
    if (v.size() < static_cast<std::size_t>(n)) v.resize(static_cast<std::size_t>(n));
    return v.data();
}

// 16 floats as one value (GCC / Clang vector extension: AVX-512, two AVX2 or four SSE registers, by the clone);
// written out because the auto-vectoriser turned the lane loops of conv_pool into scalar code.
typedef float VF __attribute__((vector_size(kLanes * sizeof(float))));
typedef float VF8 __attribute__((vector_size(8 * sizeof(float))));  // the last block of 8 channels
typedef std::int8_t VI8 __attribute__((vector_size(kLanes)));

template <typename V>
__attribute__((always_inline)) inline V load_v(const float* p) {
    V v;
    std::memcpy(&v, p, sizeof(V));
    return v;
}

inline VF load_vf(const float* p) { return load_v<VF>(p); }

inline VF load_vf(const std::int8_t* p) {
    VI8 v;
    std::memcpy(&v, p, sizeof(VI8));
    return __builtin_convertvector(v, VF);
}

template <typename V>
__attribute__((always_inline)) inline V vmax(V a, V b) {
    return a > b ? a : b;
}

// The pooled outputs of `count` (1 or 2) pool windows side by side, for the output channels [cb, cb + lanes of
// V): the four conv outputs of a window share each weight load, and two windows make eight independent sums
// (four chains of dependent FMAs would wait on the FMA latency). max(relu(a + b)) = relu(max(a) + b), so the
// bias and ReLU come after the max. Always inlined, so that it is compiled for each clone's target (out of
// line it ran 4x slower, in the baseline target).
template <typename V, int kCount>
__attribute__((always_inline)) inline void conv_windows(const float* p00, std::int64_t px_step, std::int64_t row_step, const std::int64_t* off,
                         std::int64_t taps, const float* w, std::int64_t out_p, std::int64_t cb, const float* bias,
                         float* o) {
    const float* p01 = p00 + px_step;
    const float* p10 = p00 + row_step;
    const float* p11 = p10 + px_step;
    const std::int64_t next = 2 * px_step;  // the window to the right
    V a00 = {}, a01 = {}, a10 = {}, a11 = {}, b00 = {}, b01 = {}, b10 = {}, b11 = {};
    for (std::int64_t t = 0; t < taps; ++t) {
        const V wt = load_v<V>(w + t * out_p + cb);
        const std::int64_t k = off[t];
        a00 += p00[k] * wt;
        a01 += p01[k] * wt;
        a10 += p10[k] * wt;
        a11 += p11[k] * wt;
        if constexpr (kCount == 2) {
            const std::int64_t j = k + next;
            b00 += p00[j] * wt;
            b01 += p01[j] * wt;
            b10 += p10[j] * wt;
            b11 += p11[j] * wt;
        }
    }
    const V bv = load_v<V>(bias + cb);
    V m = vmax(vmax(a00, a01), vmax(a10, a11)) + bv;
    m = m > 0.0f ? m : V{};
    std::memcpy(o + cb, &m, sizeof(V));
    if constexpr (kCount == 2) {
        V mb = vmax(vmax(b00, b01), vmax(b10, b11)) + bv;
        mb = mb > 0.0f ? mb : V{};
        std::memcpy(o + out_p + cb, &mb, sizeof(V));
    }
}

// The offset of each tap of a 3x3 kernel from its window's top-left input, in floats: tap t = (ci, ky, kx) for
// channel-first input (in_ch, rows, cols), (ky, kx, ci) for channel-last (rows, cols, in_stride).
std::vector<std::int64_t> tap_offsets(std::int64_t taps, std::int64_t rows, std::int64_t cols, std::int64_t in_ch,
                                      std::int64_t in_stride, bool chw) {
    std::vector<std::int64_t> off(static_cast<std::size_t>(taps));
    for (std::int64_t t = 0; t < taps; ++t) {
        if (chw) {
            const std::int64_t ci = t / 9, ky = (t / 3) % 3, kx = t % 3;
            off[t] = ci * rows * cols + ky * cols + kx;
        } else {
            const std::int64_t ky = t / (3 * in_ch), kx = (t / in_ch) % 3, ci = t % in_ch;
            off[t] = (ky * cols + kx) * in_stride + ci;
        }
    }
    return off;
}

// One fused conv 3x3 (valid) + max-pool 2x2 + bias + ReLU stage. in: (rows, cols, in_stride) channel-last with
// in_ch real channels, or channel-first (in_ch, rows, cols) when chw; w: [tap][out_p] with tap = (ky, kx, ci)
// for channel-last input and (ci, ky, kx) for channel-first; out: (rows_out, cols_out, out_p) channel-last,
// rows_out = (rows - 2) / 2, cols_out = (cols - 2) / 2; out_p a multiple of 8 (blocks of 16 channels, then one
// of 8 where out_p leaves it; on a CPU without AVX-512 blocks of 8 only). live (rows_out, cols_out), or null for
// all: where it is 0 the output's 4 x 4 input window holds only an empty map's values, and the output is
// that window's result on the empty map: empty_out (out_p) for every window (empty_stride 0), or empty_out's
// own cell (rows_out, cols_out, out_p; empty_stride out_p) where padding makes the windows differ.
FREESPACE_NN_CLONES void conv_pool(const float* __restrict in, std::int64_t rows, std::int64_t cols,
                                   std::int64_t in_ch, std::int64_t in_stride, bool chw, const float* __restrict w,
                                   const float* __restrict bias, std::int64_t out_p, float* __restrict out,
                                   const std::uint8_t* live, const float* empty_out, std::int64_t empty_stride = 0) {
    const std::int64_t rows_out = (rows - 2) / 2, cols_out = (cols - 2) / 2;
    const std::int64_t taps = 9 * in_ch;
    const std::vector<std::int64_t> off = tap_offsets(taps, rows, cols, in_ch, in_stride, chw);
    const std::int64_t px_step = chw ? 1 : in_stride;  // one column to the right
    const std::int64_t row_step = chw ? cols : cols * in_stride;
    // Blocks of 16 channels (one AVX-512 register each) where the CPU has AVX-512, else of 8: as two AVX2
    // registers, a 16-channel block's eight accumulators take all 16 YMM registers and spill on every tap (on
    // an AMD EPYC without AVX-512 the conv stages ran 5.5 ms a map against 0.7 on an AVX-512 Xeon). The lanes
    // are independent, so both give the same bits.
    const bool wide = __builtin_cpu_supports("avx512f");
    const std::int64_t full = wide ? out_p / kLanes * kLanes : 0;
    const auto one = [&](std::int64_t py, std::int64_t px) {
        float* o = out + (py * cols_out + px) * out_p;
        if (live != nullptr && !live[py * cols_out + px]) {
            std::memcpy(o, empty_out + (py * cols_out + px) * empty_stride, static_cast<std::size_t>(out_p) * sizeof(float));
            return;
        }
        const float* p00 = in + 2 * py * row_step + 2 * px * px_step;
        for (std::int64_t cb = 0; cb < full; cb += kLanes)
            conv_windows<VF, 1>(p00, px_step, row_step, off.data(), taps, w, out_p, cb, bias, o);
        for (std::int64_t cb = full; cb < out_p; cb += 8)
            conv_windows<VF8, 1>(p00, px_step, row_step, off.data(), taps, w, out_p, cb, bias, o);
    };
    for (std::int64_t py = 0; py < rows_out; ++py) {
        std::int64_t px = 0;
        for (; px + 2 <= cols_out; px += 2) {
            if (live != nullptr && !(live[py * cols_out + px] & live[py * cols_out + px + 1])) {
                one(py, px);  // one of the two or neither to compute
                one(py, px + 1);
                continue;
            }
            const float* p00 = in + 2 * py * row_step + 2 * px * px_step;
            float* o = out + (py * cols_out + px) * out_p;
            for (std::int64_t cb = 0; cb < full; cb += kLanes)
                conv_windows<VF, 2>(p00, px_step, row_step, off.data(), taps, w, out_p, cb, bias, o);
            for (std::int64_t cb = full; cb < out_p; cb += 8)
                conv_windows<VF8, 2>(p00, px_step, row_step, off.data(), taps, w, out_p, cb, bias, o);
        }
        for (; px < cols_out; ++px) one(py, px);
    }
}

// out (rows_out, cols_out) = (rows - 2) / 2 x (cols - 2) / 2: whether the 4 x 4 window [2 py, 2 py + 4) x
// [2 px, 2 px + 4) of busy (rows, cols; 0 or 1) holds a 1 (a pooled conv output that must be computed).
void live_windows(const std::uint8_t* busy, std::int64_t rows, std::int64_t cols, std::uint8_t* out,
                  std::vector<std::uint8_t>& row_any) {
    const std::int64_t rows_out = (rows - 2) / 2, cols_out = (cols - 2) / 2;
    row_any.resize(static_cast<std::size_t>(rows * cols_out));
    for (std::int64_t r = 0; r < rows; ++r)
        for (std::int64_t px = 0; px < cols_out; ++px) {
            const std::uint8_t* b = busy + r * cols + 2 * px;
            row_any[r * cols_out + px] = b[0] | b[1] | b[2] | b[3];
        }
    for (std::int64_t py = 0; py < rows_out; ++py)
        for (std::int64_t px = 0; px < cols_out; ++px) {
            const std::uint8_t* a = row_any.data() + 2 * py * cols_out + px;
            out[py * cols_out + px] = a[0] | a[cols_out] | a[2 * cols_out] | a[3 * cols_out];
        }
}

// relu(conv + bias) of `count` (1 to 4) output cells side by side for the output channels [cb, cb + lanes of
// V): four independent sums share each weight load.
template <typename V, int kCount>
__attribute__((always_inline)) inline void conv_cells(const float* p0, std::int64_t px_step, const std::int64_t* off,
                                                      std::int64_t taps, const float* w, std::int64_t out_p,
                                                      std::int64_t cb, const float* bias, float* o) {
    V a0 = {}, a1 = {}, a2 = {}, a3 = {};
    for (std::int64_t t = 0; t < taps; ++t) {
        const V wt = load_v<V>(w + t * out_p + cb);
        const std::int64_t k = off[t];
        a0 += p0[k] * wt;
        if constexpr (kCount > 1) a1 += p0[k + px_step] * wt;
        if constexpr (kCount > 2) a2 += p0[k + 2 * px_step] * wt;
        if constexpr (kCount > 3) a3 += p0[k + 3 * px_step] * wt;
    }
    const V bv = load_v<V>(bias + cb);
    const V acc[4] = {a0, a1, a2, a3};
    for (int j = 0; j < kCount; ++j) {
        V m = acc[j] + bv;
        m = m > 0.0f ? m : V{};
        std::memcpy(o + j * out_p + cb, &m, sizeof(V));
    }
}

// One conv 3x3 (valid) + bias + ReLU, no pool: in (rows, cols, in_stride) channel-last with in_ch real channels
// (a map padded by one cell gives a "same" convolution), w [tap = (ky, kx, ci)][out_p]; out (rows - 2, cols - 2,
// out_p).
FREESPACE_NN_CLONES void conv_same(const float* __restrict in, std::int64_t rows, std::int64_t cols,
                                   std::int64_t in_ch, std::int64_t in_stride, const float* __restrict w,
                                   const float* __restrict bias, std::int64_t out_p, float* __restrict out) {
    const std::int64_t rows_out = rows - 2, cols_out = cols - 2, taps = 9 * in_ch;
    const std::vector<std::int64_t> off = tap_offsets(taps, rows, cols, in_ch, in_stride, false);
    const bool wide = __builtin_cpu_supports("avx512f");
    const std::int64_t full = wide ? out_p / kLanes * kLanes : 0;
    for (std::int64_t y = 0; y < rows_out; ++y) {
        std::int64_t x = 0;
        for (; x + 4 <= cols_out; x += 4) {
            const float* p0 = in + (y * cols + x) * in_stride;
            float* o = out + (y * cols_out + x) * out_p;
            for (std::int64_t cb = 0; cb < full; cb += kLanes)
                conv_cells<VF, 4>(p0, in_stride, off.data(), taps, w, out_p, cb, bias, o);
            for (std::int64_t cb = full; cb < out_p; cb += 8)
                conv_cells<VF8, 4>(p0, in_stride, off.data(), taps, w, out_p, cb, bias, o);
        }
        for (; x < cols_out; ++x) {
            const float* p0 = in + (y * cols + x) * in_stride;
            float* o = out + (y * cols_out + x) * out_p;
            for (std::int64_t cb = 0; cb < full; cb += kLanes)
                conv_cells<VF, 1>(p0, in_stride, off.data(), taps, w, out_p, cb, bias, o);
            for (std::int64_t cb = full; cb < out_p; cb += 8)
                conv_cells<VF8, 1>(p0, in_stride, off.data(), taps, w, out_p, cb, bias, o);
        }
    }
}

// out (rows + 2, cols + 2, stride): in (rows, cols, stride) with a border of one cell of zeros (conv padding 1).
template <typename T>
void pad_map(const T* in, std::int64_t rows, std::int64_t cols, std::int64_t stride, T* out) {
    const std::int64_t pc = cols + 2;
    std::fill(out, out + (rows + 2) * pc * stride, T{});
    for (std::int64_t r = 0; r < rows; ++r)
        std::memcpy(out + ((r + 1) * pc + 1) * stride, in + r * cols * stride,
                    static_cast<std::size_t>(cols * stride) * sizeof(T));
}

// torch's conv weight (co, ci, 3, 3) as [ky][kx][ci][out_p] (channel-last input), bias as (out_p); out_p >= co,
// its padding channels 0.
void repack_conv(const float* w, const float* b, std::int64_t co_n, std::int64_t ci_n, std::int64_t out_p,
                 std::vector<float>& k, std::vector<float>& kb) {
    k.assign(static_cast<std::size_t>(9 * ci_n * out_p), 0.0f);
    kb.assign(static_cast<std::size_t>(out_p), 0.0f);
    for (std::int64_t co = 0; co < co_n; ++co) {
        kb[co] = b[co];
        for (std::int64_t ci = 0; ci < ci_n; ++ci)
            for (std::int64_t t = 0; t < 9; ++t) k[(t * ci_n + ci) * out_p + co] = w[(co * ci_n + ci) * 9 + t];
    }
}

// acc[o] += sum over the n rows of val[r] * W[idx[r]][o], o < hidden; W row-major (features, hidden) of T.
// Rows come four at a time to quad(acc, o, w0..w3, v0..v3), which adds them to acc[o, o + its width) and
// returns that width (the caller's blocks); what is left of a row, and the last rows, are added one by one.
// Rows are scattered, so the hardware prefetcher cannot guess the next one: about 8 KB of rows ahead are
// prefetched into L1 (more would evict them before their turn: 8 float32 rows of 1024 are 32 KB). Its callers
// are flattened, so that it and quad are compiled inline for their target.
template <typename T, typename Quad>
inline void fc_rows_with(const T* __restrict wmat, std::int64_t hidden,
                                                        const std::int32_t* __restrict idx,
                                                        const float* __restrict val, std::int64_t n,
                                                        float* __restrict acc, Quad quad) {
    const std::int64_t row_bytes = hidden * static_cast<std::int64_t>(sizeof(T));
    const std::int64_t ahead = std::max<std::int64_t>(1, 8192 / std::max<std::int64_t>(1, row_bytes));
    auto row = [&](std::int64_t r) { return wmat + static_cast<std::int64_t>(idx[r]) * hidden; };
    auto prefetch = [&](std::int64_t r) {
        if (r < n) {
            const char* p = reinterpret_cast<const char*>(row(r));
            for (std::int64_t b = 0; b < row_bytes; b += 64) __builtin_prefetch(p + b, 0, 3);
        }
    };
    for (std::int64_t r = 0; r < ahead; ++r) prefetch(r);
    std::int64_t r = 0;
    for (; r + 4 <= n; r += 4) {
        for (std::int64_t k = 0; k < 4; ++k) prefetch(r + ahead + k);
        const T *w0 = row(r), *w1 = row(r + 1), *w2 = row(r + 2), *w3 = row(r + 3);
        const float v0 = val[r], v1 = val[r + 1], v2 = val[r + 2], v3 = val[r + 3];
        std::int64_t o = 0;
        while (o < hidden) {
            const std::int64_t width = quad(acc, o, hidden, w0, w1, w2, w3, v0, v1, v2, v3);
            if (width == 0) break;
            o += width;
        }
        for (; o < hidden; ++o)
            acc[o] += v0 * static_cast<float>(w0[o]) + v1 * static_cast<float>(w1[o]) +
                      v2 * static_cast<float>(w2[o]) + v3 * static_cast<float>(w3[o]);
    }
    for (; r < n; ++r) {
        const T* w0 = row(r);
        const float v0 = val[r];
        for (std::int64_t o = 0; o < hidden; ++o) acc[o] += v0 * static_cast<float>(w0[o]);
    }
}

// The portable quad: blocks of kLanes in the vector extension (0: none left, the scalar loop finishes).
struct PortableQuad {
    template <typename T>
    __attribute__((always_inline)) std::int64_t operator()(float* acc, std::int64_t o, std::int64_t hidden,
                                                           const T* w0, const T* w1, const T* w2, const T* w3,
                                                           float v0, float v1, float v2, float v3) const {
        if (o + kLanes > hidden) return 0;
        VF a = load_v<VF>(acc + o);
        a += v0 * load_vf(w0 + o) + v1 * load_vf(w1 + o) + v2 * load_vf(w2 + o) + v3 * load_vf(w3 + o);
        std::memcpy(acc + o, &a, sizeof(VF));
        return kLanes;
    }
};

template <typename T>
inline void fc_rows_t(const T* wmat, std::int64_t hidden, const std::int32_t* idx, const float* val,
                      std::int64_t n, float* acc) {
    fc_rows_with(wmat, hidden, idx, val, n, acc, PortableQuad{});
}

FREESPACE_NN_CLONES __attribute__((flatten)) void fc_rows_f32(const float* wmat, std::int64_t hidden, const std::int32_t* idx,
                                     const float* val, std::int64_t n, float* acc) {
    fc_rows_t(wmat, hidden, idx, val, n, acc);
}

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
// int8 -> float32 conversion written with intrinsics: GCC lowers __builtin_convertvector of 16 int8 to 16
// floats to one scalar conversion per element, which made the int8 path slower than float32.
#define FREESPACE_HAVE_X86_I8 1

// The x86 int8 quads, one per instruction set: blocks of LANES floats in one VEC register (PREFIX: its
// intrinsics, _mm512 or _mm256; TARGET: its features, with FMA), each row's LANES int8 weights read by LOAD_I8
// and widened to float32; 0 when no whole block is left (the scalar loop finishes).
#define FREESPACE_X86_I8_QUAD(NAME, TARGET, LANES, VEC, PREFIX, LOAD_I8)                                               \
    struct NAME {                                                                                                      \
        __attribute__((target(TARGET ",fma"))) std::int64_t operator()(                                                \
            float* acc, std::int64_t o, std::int64_t hidden, const std::int8_t* w0, const std::int8_t* w1,             \
            const std::int8_t* w2, const std::int8_t* w3, float v0, float v1, float v2, float v3) const {              \
            if (o + LANES > hidden) return 0;                                                                          \
            auto load = [](const std::int8_t* p) __attribute__((target(TARGET), always_inline)) {                      \
                return PREFIX##_cvtepi32_ps(PREFIX##_cvtepi8_epi32(LOAD_I8(reinterpret_cast<const __m128i*>(p))));     \
            };                                                                                                         \
            VEC a = PREFIX##_loadu_ps(acc + o);                                                                        \
            a = PREFIX##_fmadd_ps(PREFIX##_set1_ps(v0), load(w0 + o), a);                                              \
            a = PREFIX##_fmadd_ps(PREFIX##_set1_ps(v1), load(w1 + o), a);                                              \
            a = PREFIX##_fmadd_ps(PREFIX##_set1_ps(v2), load(w2 + o), a);                                              \
            a = PREFIX##_fmadd_ps(PREFIX##_set1_ps(v3), load(w3 + o), a);                                              \
            PREFIX##_storeu_ps(acc + o, a);                                                                            \
            return LANES;                                                                                              \
        }                                                                                                              \
    };

FREESPACE_X86_I8_QUAD(Avx512Quad, "avx512f,avx512bw", 16, __m512, _mm512, _mm_loadu_si128)
FREESPACE_X86_I8_QUAD(Avx2Quad, "avx2", 8, __m256, _mm256, _mm_loadl_epi64)
#undef FREESPACE_X86_I8_QUAD

__attribute__((target("avx512f,avx512bw,fma"), flatten)) void fc_rows_i8_avx512(const std::int8_t* wmat, std::int64_t hidden,
                                                                          const std::int32_t* idx, const float* val,
                                                                          std::int64_t n, float* acc) {
    fc_rows_with(wmat, hidden, idx, val, n, acc, Avx512Quad{});
}

__attribute__((target("avx2,fma"), flatten)) void fc_rows_i8_avx2(const std::int8_t* wmat, std::int64_t hidden,
                                                          const std::int32_t* idx, const float* val,
                                                          std::int64_t n, float* acc) {
    fc_rows_with(wmat, hidden, idx, val, n, acc, Avx2Quad{});
}
#endif

void fc_rows_i8(const std::int8_t* wmat, std::int64_t hidden, const std::int32_t* idx, const float* val,
                std::int64_t n, float* acc) {
#ifdef FREESPACE_HAVE_X86_I8
    static const int isa = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") ? 2
                           : __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")   ? 1
                                                                                                 : 0;
    if (isa == 2) return fc_rows_i8_avx512(wmat, hidden, idx, val, n, acc);
    if (isa == 1) return fc_rows_i8_avx2(wmat, hidden, idx, val, n, acc);
#endif
    fc_rows_t(wmat, hidden, idx, val, n, acc);
}

}  // namespace

CGMNetEngine::CGMNetEngine(std::int64_t height, std::int64_t width, const CGMNetNorm& norm, std::int64_t c1,
                           const float* w1, const float* b1, std::int64_t c2, const float* w2, const float* b2,
                           std::int64_t hidden, const float* fc1_w, const float* fc1_b, std::int64_t classes,
                           const float* fc2_w, const float* fc2_b, bool int8, const CGMNetPoolHead* head)
    : h_(height), w_(width), norm_(norm), c1_(c1), c2_(c2), hidden_(hidden), classes_(classes), int8_(int8) {
    if (height < 10 || width < 10) throw std::invalid_argument("CGMNetEngine: the grid needs at least 10 x 10 cells");
    if (c1 < 1 || c2 < 1 || hidden < 1 || classes < 1)
        throw std::invalid_argument("CGMNetEngine: channel, hidden and class counts must be >= 1");
    if (norm.depth_reference < 0 || norm.depth_reference > 2)
        throw std::invalid_argument("CGMNetEngine: depth_reference must be 0, 1 or 2");
    h1_ = (h_ - 2) / 2;
    w1_ = (w_ - 2) / 2;
    h2_ = (h1_ - 2) / 2;
    w2_ = (w1_ - 2) / 2;
    if (h2_ < 1 || w2_ < 1) throw std::invalid_argument("CGMNetEngine: the grid is too small for two conv stages");
    c1p_ = pad8(c1);
    c2p_ = pad8(c2);
    // conv1: torch (c1, 2, 3, 3) -> [ci, ky, kx][c1p] (channel-first input)
    k1_.assign(static_cast<std::size_t>(18 * c1p_), 0.0f);
    kb1_.assign(static_cast<std::size_t>(c1p_), 0.0f);
    for (std::int64_t co = 0; co < c1; ++co) {
        kb1_[co] = b1[co];
        for (std::int64_t t = 0; t < 18; ++t) k1_[t * c1p_ + co] = w1[co * 18 + t];
    }
    // conv2: torch (c2, c1, 3, 3) -> [ky, kx, ci][c2p] (channel-last input)
    repack_conv(w2, b2, c2, c1, c2p_, k2_, kb2_);
    fc2_w_.assign(fc2_w, fc2_w + classes * hidden);
    fc2_b_.assign(fc2_b, fc2_b + classes);
    if (head != nullptr) {
        if (int8) throw std::invalid_argument("CGMNetEngine: the pool head's FC 1 is small and stays float32 (int8 = false)");
        if (head->channels < 1) throw std::invalid_argument("CGMNetEngine: the pool head needs >= 1 channel");
        pool_ = true;
        c3_ = head->channels;
        c3p_ = pad8(c3_);
        h3_ = (h2_ + 2 - 2) / 2;  // conv 3x3 padding 1 keeps (h2, w2); the pool halves it (floor)
        w3_ = (w2_ + 2 - 2) / 2;
        h4_ = h3_ / 2;
        w4_ = w3_ / 2;
        if (h4_ < 1 || w4_ < 1) throw std::invalid_argument("CGMNetEngine: the grid is too small for the pool head");
        repack_conv(head->w3, head->b3, c3_, c2_, c3p_, k3_, kb3_);
        repack_conv(head->w4, head->b4, c3_, c3_, c3p_, k4_, kb4_);
        repack_conv(head->w5, head->b5, c3_, c3_, c3p_, k5_, kb5_);
        fcp_w_.assign(fc1_w, fc1_w + hidden * 2 * c3_);
        fcp_b_.assign(fc1_b, fc1_b + hidden);
        empty_outputs();
        return;
    }
    // fc1: torch (hidden, c2 * h2 * w2), feature index c * h2 * w2 + y * w2 + x -> (features in HWC, hidden)
    const std::int64_t nf = feature_count();
    to_torch_.resize(static_cast<std::size_t>(nf));
    for (std::int64_t y = 0; y < h2_; ++y)
        for (std::int64_t x = 0; x < w2_; ++x)
            for (std::int64_t c = 0; c < c2_; ++c) to_torch_[(y * w2_ + x) * c2_ + c] = c * h2_ * w2_ + y * w2_ + x;
    fc1_scale_.assign(static_cast<std::size_t>(hidden), 1.0f);
    if (int8) {
        for (std::int64_t o = 0; o < hidden; ++o) {
            float m = 0.0f;
            for (std::int64_t j = 0; j < nf; ++j) m = std::max(m, std::fabs(fc1_w[o * nf + j]));
            if (!std::isfinite(m)) throw std::invalid_argument("CGMNetEngine: fc1 weights must be finite");
            fc1_scale_[o] = m > 0.0f ? m / 127.0f : 1.0f;
        }
        fc1_q_.resize(static_cast<std::size_t>(nf * hidden));
    } else {
        fc1_f_.resize(static_cast<std::size_t>(nf * hidden));
    }
    // The transpose in blocks of 16 hidden units: 16 source rows read side by side, 16 contiguous outputs
    // written per feature (one unit at a time, every write went to another cache line).
    constexpr std::int64_t kBlock = 16;
    for (std::int64_t o0 = 0; o0 < hidden; o0 += kBlock) {
        const std::int64_t o1 = std::min(hidden, o0 + kBlock);
        float inv[kBlock];
        for (std::int64_t o = o0; o < o1; ++o) inv[o - o0] = 1.0f / fc1_scale_[o];
        for (std::int64_t j = 0; j < nf; ++j) {
            const std::int64_t src = to_torch_[j];
            if (int8) {
                for (std::int64_t o = o0; o < o1; ++o) {
                    const float q = std::nearbyint(fc1_w[o * nf + src] * inv[o - o0]);
                    fc1_q_[j * hidden + o] = static_cast<std::int8_t>(std::min(127.0f, std::max(-127.0f, q)));
                }
            } else {
                for (std::int64_t o = o0; o < o1; ++o) fc1_f_[j * hidden + o] = fc1_w[o * nf + src];
            }
        }
    }
    fc1_b_.assign(fc1_b, fc1_b + hidden);
    fc1_b_eff_ = fc1_b_;
    ref_hwc_.assign(static_cast<std::size_t>(nf), 0.0f);
    empty_outputs();
}

void CGMNetEngine::set_reference(const float* r) {
    if (pool_) throw std::invalid_argument("CGMNetEngine: the pool head reads every feature; it has no reference vector");
    const std::int64_t nf = feature_count();
    // All checked before any is stored: a refused vector leaves the engine as it was (r and W r together).
    for (std::int64_t j = 0; j < nf; ++j)
        if (!std::isfinite(r[j])) throw std::invalid_argument("CGMNetEngine: the reference vector must be finite");
    std::vector<double> b(fc1_b_.begin(), fc1_b_.end());
    for (std::int64_t j = 0; j < nf; ++j) {
        const float v = r[to_torch_[j]];
        ref_hwc_[j] = v;
        if (v == 0.0f) continue;
        for (std::int64_t o = 0; o < hidden_; ++o) {
            const double wv = int8_ ? static_cast<double>(fc1_q_[j * hidden_ + o]) * fc1_scale_[o]
                                    : static_cast<double>(fc1_f_[j * hidden_ + o]);
            b[o] += static_cast<double>(v) * wv;
        }
    }
    for (std::int64_t o = 0; o < hidden_; ++o) fc1_b_eff_[o] = static_cast<float>(b[o]);
}

void CGMNetEngine::normalize(const float* cgm, const float* reference, float* x) const {
    const std::int64_t cells = h_ * w_;
    const CGMNetNorm& n = norm_;
    const float* c0 = cgm;
    const float* c1 = cgm + cells;
    float frame_ref = 0.0f;
    if (n.depth_reference == 1) {
        float sum = 0.0f, seen = 0.0f;
        for (std::int64_t i = 0; i < cells; ++i)
            if (c1[i] > 0.0f) {
                sum += c1[i];
                seen += 1.0f;
            }
        frame_ref = sum / std::max(seen, 1.0f);
    }
    const bool plain = n.depth_reference == 0 && !n.clip;
    const float inv0 = 1.0f / n.std_[0], inv1 = 1.0f / n.std_[1];
    for (std::int64_t i = 0; i < cells; ++i) {
        float v0 = c0[i];
        if (n.count_transform == 2) {
            v0 = v0 > 0.0f ? 1.0f : 0.0f;
        } else if (n.count_transform == 1) {  // empty cells skip the call; small whole counts read log1p_lut_
            const bool small = v0 > 0.0f && v0 < static_cast<float>(kLog1pLut);
            const auto k = static_cast<std::int32_t>(small ? v0 : 0.0f);
            if (small && static_cast<float>(k) == v0)
                v0 = log1p_lut_[k];
            else
                v0 = v0 > 0.0f ? std::log1p(v0) : 0.0f;
        }
        float v1 = c1[i];
        if (!plain) {
            const float seen = v1 > 0.0f ? 1.0f : 0.0f;
            if (n.depth_reference == 1) v1 = (v1 - frame_ref) * seen;
            if (n.depth_reference == 2) v1 = (v1 - reference[i]) * seen;
            if (n.clip) v1 = std::min(std::max(v1, n.clip_lo), n.clip_hi) * seen;
        }
        x[i] = (v0 - n.mean[0]) * inv0;
        x[cells + i] = (v1 - n.mean[1]) * inv1;
    }
}

void CGMNetEngine::empty_outputs() {
    for (std::int32_t k = 0; k < kLog1pLut; ++k) log1p_lut_[k] = std::log1p(static_cast<float>(k));
    // An empty map (no hits, no depth) through both stages: every window of it gives the same outputs, which
    // the stages then write wherever a window holds only empty cells, instead of computing them again.
    const std::int64_t cells = h_ * w_;
    const std::vector<float> zeros(static_cast<std::size_t>(2 * cells), 0.0f);
    std::vector<float> x(zeros.size()), mid(static_cast<std::size_t>(h1_ * w1_ * c1p_)),
        out2(static_cast<std::size_t>(h2_ * w2_ * c2p_));
    normalize(zeros.data(), zeros.data(), x.data());
    x_empty_[0] = x[0];
    x_empty_[1] = x[cells];
    conv_pool(x.data(), h_, w_, 2, 1, true, k1_.data(), kb1_.data(), c1p_, mid.data(), nullptr, nullptr);
    conv_pool(mid.data(), h1_, w1_, c1_, c1p_, false, k2_.data(), kb2_.data(), c2p_, out2.data(), nullptr, nullptr);
    e1_.assign(mid.begin(), mid.begin() + c1p_);
    e2_.assign(out2.begin(), out2.begin() + c2p_);
    if (!pool_) return;
    // The head's convolutions pad with zeros, so an empty map's outputs differ near the border: kept per cell.
    std::vector<float> feats(static_cast<std::size_t>(2 * c3_));
    pool_features(out2.data(), nullptr, feats.data());  // fills the thread's out3, out4 with the empty map's
    const Scratch& sc = scratch();
    e3_map_.assign(sc.out3.begin(), sc.out3.begin() + h3_ * w3_ * c3p_);
    e4_map_.assign(sc.out4.begin(), sc.out4.begin() + h4_ * w4_ * c3p_);
}

std::uint8_t* CGMNetEngine::padded_stage(const float* in, std::int64_t rows, std::int64_t cols, std::int64_t in_ch,
                                         std::int64_t in_stride, const std::uint8_t* live_in, const float* k,
                                         const float* kb, const float* empty_map, std::vector<std::uint8_t>& live_out,
                                         float* out) const {
    Scratch& sc = scratch();
    float* pad = sized(sc.pad, (rows + 2) * (cols + 2) * in_stride);
    pad_map(in, rows, cols, in_stride, pad);
    std::uint8_t* live = nullptr;
    if (live_in != nullptr) {
        std::uint8_t* busy = sized(sc.busy_pad, (rows + 2) * (cols + 2));
        pad_map(live_in, rows, cols, 1, busy);  // the border is padding: the same zeros in the empty map
        live = sized(live_out, rows / 2 * (cols / 2));
        live_windows(busy, rows + 2, cols + 2, live, sc.row_any);
    }
    conv_pool(pad, rows + 2, cols + 2, in_ch, in_stride, false, k, kb, c3p_, out, live,
              live == nullptr ? nullptr : empty_map, c3p_);
    return live;
}

void CGMNetEngine::pool_features(const float* out2, const std::uint8_t* live2, float* feats) const {
    Scratch& sc = scratch();
    // conv3 and conv4, each + ReLU + pool over its input padded by one cell
    float* out3 = sized(sc.out3, h3_ * w3_ * c3p_);
    const std::uint8_t* live3 =
        padded_stage(out2, h2_, w2_, c2_, c2p_, live2, k3_.data(), kb3_.data(), e3_map_.data(), sc.live3, out3);
    float* out4 = sized(sc.out4, h4_ * w4_ * c3p_);
    padded_stage(out3, h3_, w3_, c3_, c3p_, live3, k4_.data(), kb4_.data(), e4_map_.data(), sc.live4, out4);
    // conv5 + ReLU (small: every cell computed), then each channel's max and mean
    float* pad = sized(sc.pad, (h4_ + 2) * (w4_ + 2) * c3p_);
    pad_map(out4, h4_, w4_, c3p_, pad);
    float* out5 = sized(sc.out5, h4_ * w4_ * c3p_);
    conv_same(pad, h4_ + 2, w4_ + 2, c3_, c3p_, k5_.data(), kb5_.data(), c3p_, out5);
    const std::int64_t cells = h4_ * w4_;
    for (std::int64_t c = 0; c < c3_; ++c) {
        float m = out5[c];
        double sum = 0.0;
        for (std::int64_t p = 0; p < cells; ++p) {
            const float v = out5[p * c3p_ + c];
            m = std::max(m, v);
            sum += v;
        }
        feats[c] = m;
        feats[c3_ + c] = static_cast<float>(sum / static_cast<double>(cells));
    }
}

const float* CGMNetEngine::stages12(const float* cgm, const float* reference, const std::uint8_t** live2_out) const {
    const std::int64_t cells = h_ * w_;
    Scratch& sc = scratch();
    float* x = sized(sc.x, 2 * cells);
    normalize(cgm, reference, x);
    // cells whose normalised values are not an empty cell's (NaN never is); then the pooled outputs of each
    // stage whose windows hold one
    std::uint8_t* busy = sized(sc.busy, cells);
    for (std::int64_t i = 0; i < cells; ++i)
        busy[i] = static_cast<std::uint8_t>(!(x[i] == x_empty_[0]) | !(x[cells + i] == x_empty_[1]));
    std::uint8_t* live1 = sized(sc.live1, h1_ * w1_);
    std::uint8_t* live2 = sized(sc.live2, h2_ * w2_);
    live_windows(busy, h_, w_, live1, sc.row_any);
    live_windows(live1, h1_, w1_, live2, sc.row_any);
    float* mid = sized(sc.mid, h1_ * w1_ * c1p_);
    conv_pool(x, h_, w_, 2, 1, true, k1_.data(), kb1_.data(), c1p_, mid, live1, e1_.data());
    float* out2 = sized(sc.out2, h2_ * w2_ * c2p_);
    conv_pool(mid, h1_, w1_, c1_, c1p_, false, k2_.data(), kb2_.data(), c2p_, out2, live2, e2_.data());
    *live2_out = live2;
    return out2;
}

void CGMNetEngine::features_hwc(const float* cgm, const float* reference, float* out_hwc) const {
    const std::uint8_t* live2;
    const float* out2 = stages12(cgm, reference, &live2);
    for (std::int64_t p = 0; p < h2_ * w2_; ++p)
        for (std::int64_t c = 0; c < c2_; ++c) out_hwc[p * c2_ + c] = out2[p * c2p_ + c];
}

void CGMNetEngine::features(const float* cgm, const float* reference, float* out) const {
    if (pool_) {
        const std::uint8_t* live2;
        const float* out2 = stages12(cgm, reference, &live2);
        pool_features(out2, live2, out);
        return;
    }
    const std::int64_t nf = feature_count();
    std::vector<float> f(static_cast<std::size_t>(nf));
    features_hwc(cgm, reference, f.data());
    for (std::int64_t j = 0; j < nf; ++j) out[to_torch_[j]] = f[j];
}

std::int64_t CGMNetEngine::forward(const float* cgm, const float* reference, float* logits) const {
    const std::int64_t nf = feature_count();
    Scratch& sc = scratch();
    if (pool_) {
        float* f = sized(sc.f, nf);
        features(cgm, reference, f);
        float* acc = sized(sc.acc, hidden_);
        for (std::int64_t o = 0; o < hidden_; ++o) {
            float v = fcp_b_[o];
            const float* row = fcp_w_.data() + o * nf;
            for (std::int64_t j = 0; j < nf; ++j) v += row[j] * f[j];
            acc[o] = v > 0.0f ? v : 0.0f;
        }
        for (std::int64_t c = 0; c < classes_; ++c) {
            double v = fc2_b_[c];
            for (std::int64_t o = 0; o < hidden_; ++o) v += static_cast<double>(fc2_w_[c * hidden_ + o]) * acc[o];
            logits[c] = static_cast<float>(v);
        }
        return nf;
    }
    float* f = sized(sc.f, nf);
    features_hwc(cgm, reference, f);
    std::int32_t* idx = sized(sc.idx, nf);
    float* val = sized(sc.val, nf);
    std::int64_t n = 0;
    for (std::int64_t j = 0; j < nf; ++j) {
        const float d = f[j] - ref_hwc_[j];  // 0 exactly when f[j] == r[j] (finite floats)
        idx[n] = static_cast<std::int32_t>(j);
        val[n] = d;
        n += d != 0.0f ? 1 : 0;
    }
    float* acc = sized(sc.acc, hidden_);
    std::fill(acc, acc + hidden_, 0.0f);
    if (int8_)
        fc_rows_i8(fc1_q_.data(), hidden_, idx, val, n, acc);
    else
        fc_rows_f32(fc1_f_.data(), hidden_, idx, val, n, acc);
    for (std::int64_t o = 0; o < hidden_; ++o) {
        const float v = acc[o] * fc1_scale_[o] + fc1_b_eff_[o];
        acc[o] = v > 0.0f ? v : 0.0f;
    }
    for (std::int64_t c = 0; c < classes_; ++c) {
        double s = fc2_b_[c];
        for (std::int64_t o = 0; o < hidden_; ++o) s += static_cast<double>(fc2_w_[c * hidden_ + o]) * acc[o];
        logits[c] = static_cast<float>(s);
    }
    return n;
}

}  // namespace freespace
