// CGMNet inference for one map at a time (batch 1) on one CPU core: the forward pass of
// freespace.models.cgmnet.CGMNet (its torch module is the oracle), written for latency.
//
//   raw CGM (2, H, W) --normalise--> (2, H, W) --conv 3x3 C1 + ReLU + max-pool 2--> (H1, W1, C1)
//   --conv 3x3 C2 + ReLU + max-pool 2--> features (H2, W2, C2) --FC hidden + ReLU--> --FC classes--> logits
//
// The convolution + ReLU + pool stages are fused (the full-size conv maps are never stored) and vectorise over
// output channels, 16 at a time. FC 1 (hidden x features weights, 34 M for the paper's grid) reads only the
// weight rows of features that differ from a reference vector: y = W f = W r + W (f - r), with W r folded into
// the bias once. Features are ReLU outputs (many are 0) and every cell of an empty grid region gives the same
// feature value, so with r chosen as each feature's most common value most rows are skipped, and the result is
// the same linear map (up to float rounding in the summation order). Its weights are float32 or int8 with one
// scale per output unit (activations stay float32).
#pragma once

#include <cstdint>
#include <cstdlib>
#include <memory>
#include <new>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace freespace {

// An array of T on 2 MiB aligned memory, advised to the kernel as huge pages (Linux): FC 1 reads scattered
// weight rows of a 34-135 MB matrix, and with 4 KiB pages nearly every row is a TLB miss.
template <typename T>
class HugeArray {
   public:
    void resize(std::size_t n) {
        constexpr std::size_t kHuge = std::size_t{2} << 20;
        const std::size_t bytes = (n * sizeof(T) + kHuge - 1) / kHuge * kHuge;
        void* p = bytes ? std::aligned_alloc(kHuge, bytes) : nullptr;
        if (bytes && p == nullptr) throw std::bad_alloc();
#if defined(__linux__) && defined(MADV_HUGEPAGE)
        if (p != nullptr) madvise(p, bytes, MADV_HUGEPAGE);  // advice only: ignored where unsupported
#endif
        data_.reset(static_cast<T*>(p));
        size_ = n;
    }
    T* data() { return data_.get(); }
    const T* data() const { return data_.get(); }
    T& operator[](std::size_t i) { return data_.get()[i]; }
    const T& operator[](std::size_t i) const { return data_.get()[i]; }
    std::size_t size() const { return size_; }

   private:
    struct Free {
        void operator()(T* p) const { std::free(p); }
    };
    std::unique_ptr<T, Free> data_;
    std::size_t size_ = 0;
};

struct CGMNetNorm {
    int count_transform = 1;  // channel 0: 0 as it is, 1 log(1 + max(x, 0)), 2 occupancy (1 where x > 0, else 0)
    int depth_reference = 0;  // 0 sensor, 1 frame mean, 2 fence plane (a reference map is given per call)
    bool clip = false;      // clamp channel 1 of the cells with depth to [clip_lo, clip_hi]
    float clip_lo = 0.0f, clip_hi = 0.0f;
    float mean[2] = {0.0f, 0.0f};
    float std_[2] = {1.0f, 1.0f};
};

// The "pool" head (CGMNet head="pool") in torch's layout: conv3 (c3, c2, 3, 3), conv4 and conv5 (c3, c3, 3, 3),
// each padding 1 + ReLU, a max-pool 2 after conv3 and conv4; then each channel's max and mean over the map
// (2 c3 features) into a dense FC 1 (hidden, 2 c3).
struct CGMNetPoolHead {
    std::int64_t channels = 0;
    const float *w3 = nullptr, *b3 = nullptr, *w4 = nullptr, *b4 = nullptr, *w5 = nullptr, *b5 = nullptr;
};

class CGMNetEngine {
   public:
    // conv1 (c1, 2, 3, 3), conv2 (c2, c1, 3, 3), fc1 (hidden, c2 * h2 * w2) in torch's layout and flatten order
    // (channel-major), fc2 (classes, hidden); all float32, row-major. fc1 is kept as float32 (int8 = false) or
    // quantised to int8 with one symmetric scale per hidden unit (int8 = true). With a pool head, fc1 is
    // (hidden, 2 c3), dense, float32 only, and there is no reference vector (every feature is read).
    CGMNetEngine(std::int64_t height, std::int64_t width, const CGMNetNorm& norm, std::int64_t c1, const float* w1,
                 const float* b1, std::int64_t c2, const float* w2, const float* b2, std::int64_t hidden,
                 const float* fc1_w, const float* fc1_b, std::int64_t classes, const float* fc2_w,
                 const float* fc2_b, bool int8, const CGMNetPoolHead* head = nullptr);

    std::int64_t height() const { return h_; }
    std::int64_t width() const { return w_; }
    std::int64_t feature_count() const { return pool_ ? 2 * c3_ : static_cast<std::int64_t>(c2_ * h2_ * w2_); }
    bool pool_head() const { return pool_; }
    std::int64_t classes() const { return classes_; }
    std::int64_t hidden() const { return hidden_; }
    bool int8() const { return int8_; }
    bool needs_reference() const { return norm_.depth_reference == 2; }

    // Features entering FC 1 of one raw CGM (2, H, W), in torch's flatten order (c2, h2, w2), or with a pool
    // head each channel's max then each channel's mean (2 c3); reference is the (H, W) fence-plane depth for
    // depth_reference 2, else unused (may be null).
    void features(const float* cgm, const float* reference, float* out) const;
    // Sets FC 1's reference vector r (feature_count, torch order); folds W r into the bias.
    void set_reference(const float* r);
    // Logits (classes) of one raw CGM; returns how many FC 1 weight rows were read.
    std::int64_t forward(const float* cgm, const float* reference, float* logits) const;

   private:
    void normalize(const float* cgm, const float* reference, float* x) const;  // (2, H, W) -> x (2, H, W)
    void empty_outputs();  // x_empty_, e1_, e2_ from an empty map
    void features_hwc(const float* cgm, const float* reference, float* out_hwc) const;
    // Stages 1 and 2 of one map into the thread's scratch: (h2, w2, c2p) outputs and their live mask (h2, w2).
    const float* stages12(const float* cgm, const float* reference, const std::uint8_t** live2) const;
    // The pool head from stage 2's outputs: its 2 c3 features (max, mean). live2 null: compute everything.
    void pool_features(const float* out2, const std::uint8_t* live2, float* feats) const;
    // One of the head's conv 3x3 (padding 1) + ReLU + max-pool 2 stages: in (rows, cols, in_stride) channel-last
    // -> out (rows / 2, cols / 2, c3p). live_in (rows, cols) null: every window computed, and null returned; else
    // the stage's live windows (in live_out), the others given empty_map's own cell.
    std::uint8_t* padded_stage(const float* in, std::int64_t rows, std::int64_t cols, std::int64_t in_ch,
                               std::int64_t in_stride, const std::uint8_t* live_in, const float* k, const float* kb,
                               const float* empty_map, std::vector<std::uint8_t>& live_out, float* out) const;
    std::int64_t h_, w_, h1_, w1_, h2_, w2_;
    CGMNetNorm norm_;
    std::int64_t c1_, c1p_, c2_, c2p_, hidden_, classes_;
    bool int8_;
    std::vector<float> k1_, kb1_, k2_, kb2_;   // repacked: w1 [ci][ky][kx][c1p], w2 [ky][kx][ci][c2p]
    float x_empty_[2] = {0.0f, 0.0f};          // an empty cell's normalised channels
    static constexpr std::int32_t kLog1pLut = 256;
    float log1p_lut_[kLog1pLut] = {};           // log1p of the counts 0..255 (hit counts are whole numbers)
    std::vector<float> e1_, e2_;               // an empty window's pooled outputs of stage 1 (c1p), 2 (c2p)
    HugeArray<float> fc1_f_;                   // (features in HWC order, hidden), float path
    HugeArray<std::int8_t> fc1_q_;             // the same, int8 path
    std::vector<float> fc1_scale_;             // (hidden), int8 path (1 for float)
    std::vector<float> fc1_b_, fc1_b_eff_;     // bias, and bias + W r
    std::vector<float> ref_hwc_;               // r in HWC order
    std::vector<float> fc2_w_, fc2_b_;
    std::vector<std::int64_t> to_torch_;       // HWC feature index -> torch flatten index
    // pool head
    bool pool_ = false;
    std::int64_t c3_ = 0, c3p_ = 0, h3_ = 0, w3_ = 0, h4_ = 0, w4_ = 0;
    std::vector<float> k3_, kb3_, k4_, kb4_, k5_, kb5_;  // repacked [ky][kx][ci][c3p]
    std::vector<float> e3_map_, e4_map_;                 // an empty map's outputs of conv3 and conv4 stages, per cell
    std::vector<float> fcp_w_, fcp_b_;                   // FC 1 of the pool head, (hidden, 2 c3)
};

}  // namespace freespace
