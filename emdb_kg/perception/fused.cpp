// One training event of the classifier bank in one call: forward, hand-written
// backward and torch's fused-Adam arithmetic, for every step of every class.
//
// Built and loaded by emdb_kg/perception/fused.py (see its docstring for the
// contract). Plain C++ without torch headers, so it compiles in about two
// seconds; GCC vector extensions give SIMD code at the width of whatever the
// target has (16 floats with AVX-512, 8 with AVX2, 4 elsewhere). One thread, no
// reductions whose order depends on anything but the shapes: the same inputs
// give the same bits, and a class gives the same bits alone as among others
// (each class is trained on its own, start to finish).

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#endif

namespace {

// The vector: the target's own width. A vector wider than the target's registers is
// legal GCC, but GCC lowers it through the stack, a tenth of the speed.
#if defined(__AVX512F__)
#define EMDB_LANES 16
#elif defined(__AVX__)
#define EMDB_LANES 8
#else
#define EMDB_LANES 4
#endif
constexpr int64_t kLanes = EMDB_LANES;  // floats per vector
constexpr int64_t kPad = 16;            // every width is padded to 16 floats (64 bytes)
constexpr int kMaxLayers = 32;          // weight layers of a network
typedef float vf __attribute__((vector_size(4 * kLanes)));
typedef float vfu __attribute__((vector_size(4 * kLanes), aligned(4)));
typedef int vi __attribute__((vector_size(4 * kLanes)));

inline vf load(const float* p) { return *reinterpret_cast<const vfu*>(p); }
inline void store(float* p, vf x) { *reinterpret_cast<vfu*>(p) = x; }
inline vf splat(float s) { return vf{} + s; }
inline int64_t padded(int64_t n) { return (n + kPad - 1) / kPad * kPad; }

enum Epilogue { kNone = 0, kRelu = 1, kMask = 2 };

// C[r, :] = bias + sum_k A[r*ars + k*aks] * B[k, :] for MR rows and NV vectors
// of columns, kept in registers; then ReLU, or zero where mask[r, :] <= 0
// (the ReLU's backward, torch's threshold_backward with threshold 0).
template <int MR, int NV, int EPI, bool BIAS>
inline void block(int64_t K, const float* A, int64_t ars, int64_t aks, const float* B,
                  int64_t ldb, float* C, int64_t ldc, const float* bias, const float* mask,
                  int64_t ldm) {
    vf acc[MR][NV];
#pragma GCC unroll 16
    for (int v = 0; v < NV; ++v) {
        vf b0 = BIAS ? load(bias + kLanes * v) : vf{};
#pragma GCC unroll 24
        for (int r = 0; r < MR; ++r) acc[r][v] = b0;
    }
    for (int64_t k = 0; k < K; ++k) {
        vf b[NV];
#pragma GCC unroll 16
        for (int v = 0; v < NV; ++v) b[v] = load(B + k * ldb + kLanes * v);
#pragma GCC unroll 24
        for (int r = 0; r < MR; ++r) {
            vf a = splat(A[r * ars + k * aks]);
#pragma GCC unroll 16
            for (int v = 0; v < NV; ++v) acc[r][v] += a * b[v];
        }
    }
#pragma GCC unroll 24
    for (int r = 0; r < MR; ++r) {
#pragma GCC unroll 16
        for (int v = 0; v < NV; ++v) {
            vf x = acc[r][v];
            if (EPI == kRelu) x = x > 0.0f ? x : vf{};
            if (EPI == kMask) x = load(mask + r * ldm + kLanes * v) > 0.0f ? x : vf{};
            store(C + r * ldc + kLanes * v, x);
        }
    }
}

// Register blocking: a block keeps MR x NV accumulators and NV vectors of B in
// registers, and past the register file it spills. AVX-512 has 32 vector registers,
// AVX2 and SSE 16. The blocking only decides which outputs are computed together:
// each is the same sum in the same order, so the bits do not depend on it.
#if EMDB_LANES == 16
constexpr int kWidestPanel = 8;
template <int NV>
constexpr int rows_for() {
    return NV >= 8 ? 3 : NV >= 6 ? 4 : NV >= 4 ? 6 : NV >= 3 ? 8 : 12;
}
#else
// measured on AVX2 (AMD EPYC, Zen 3): 3 x 4 reaches 0.9-1.0 of MKL's sgemm at the step's
// shapes, where 6 x 2 reaches 0.73 (its B operands come from memory, so 3 x 4 fits)
constexpr int kWidestPanel = 4;
template <int NV>
constexpr int rows_for() {
    return NV >= 4 ? 3 : NV >= 2 ? 6 : 12;
}
#endif

// The last rows of a panel, fewer than a full block.
template <int R, int NV, int EPI, bool BIAS>
inline void tail(int64_t rows, int64_t K, const float* A, int64_t ars, int64_t aks,
                 const float* B, int64_t ldb, float* C, int64_t ldc, const float* bias,
                 const float* mask, int64_t ldm) {
    if (rows == R) {
        block<R, NV, EPI, BIAS>(K, A, ars, aks, B, ldb, C, ldc, bias, mask, ldm);
    } else if constexpr (R > 1) {
        tail<R - 1, NV, EPI, BIAS>(rows, K, A, ars, aks, B, ldb, C, ldc, bias, mask, ldm);
    }
}

// M rows of NV vectors of columns.
template <int NV, int EPI, bool BIAS>
void panel(int64_t M, int64_t K, const float* A, int64_t ars, int64_t aks, const float* B,
           int64_t ldb, float* C, int64_t ldc, const float* bias, const float* mask, int64_t ldm) {
    constexpr int MR = rows_for<NV>();
    int64_t r = 0;
    for (; r + MR <= M; r += MR) {
        block<MR, NV, EPI, BIAS>(K, A + r * ars, ars, aks, B, ldb, C + r * ldc, ldc, bias,
                                 EPI == kMask ? mask + r * ldm : nullptr, ldm);
    }
    if (r < M) {
        tail<MR - 1, NV, EPI, BIAS>(M - r, K, A + r * ars, ars, aks, B, ldb, C + r * ldc, ldc,
                                    bias, EPI == kMask ? mask + r * ldm : nullptr, ldm);
    }
}

// C (M x kLanes*nvec) = [bias +] A (M x K, element (r, k) at A[r*ars + k*aks]) @ B (K x
// kLanes*nvec), with the epilogue EPI. Columns go in panels of up to kWidestPanel vectors.
template <int EPI, bool BIAS>
void gemm(int64_t M, int64_t K, int64_t nvec, const float* A, int64_t ars, int64_t aks,
          const float* B, int64_t ldb, float* C, int64_t ldc, const float* bias,
          const float* mask, int64_t ldm) {
    int64_t c = 0;
    while (c < nvec) {
        const int64_t o = c * kLanes;
        const float* bo = BIAS ? bias + o : nullptr;
        const float* mo = EPI == kMask ? mask + o : nullptr;
        const int64_t left = nvec - c;
        if constexpr (kWidestPanel >= 8) {
            if (left >= 8) {
                panel<8, EPI, BIAS>(M, K, A, ars, aks, B + o, ldb, C + o, ldc, bo, mo, ldm);
                c += 8;
                continue;
            }
        }
        if constexpr (kWidestPanel >= 4) {
            if (left >= 4) {
                panel<4, EPI, BIAS>(M, K, A, ars, aks, B + o, ldb, C + o, ldc, bo, mo, ldm);
                c += 4;
                continue;
            }
        }
        if constexpr (kWidestPanel >= 2) {
            if (left >= 2) {
                panel<2, EPI, BIAS>(M, K, A, ars, aks, B + o, ldb, C + o, ldc, bo, mo, ldm);
                c += 2;
                continue;
            }
        }
        panel<1, EPI, BIAS>(M, K, A, ars, aks, B + o, ldb, C + o, ldc, bo, mo, ldm);
        c += 1;
    }
}

// The sum of a vector's lanes, as a tree: lane j and lane j + half added, half
// halving down to one.
inline float hsum(vf x) {
    float t[kLanes];
    std::memcpy(t, &x, sizeof t);
#pragma GCC unroll 4
    for (int64_t half = kLanes / 2; half >= 1; half /= 2) {
#pragma GCC unroll 8
        for (int64_t j = 0; j < half; ++j) t[j] += t[j + half];
    }
    return t[0];
}

// sum_i scale[i] * rows[i*ld + 0..kLanes-1] over `count` rows (scale null: 1), in four
// interleaved partial sums so the additions do not wait on each other.
inline vf column_sum(const float* rows, int64_t ld, int64_t count, const float* scale) {
    vf acc[4] = {vf{}, vf{}, vf{}, vf{}};
    int64_t i = 0;
    for (; i + 4 <= count; i += 4) {
#pragma GCC unroll 4
        for (int u = 0; u < 4; ++u) {
            const vf x = load(rows + (i + u) * ld);
            acc[u] += scale ? splat(scale[i + u]) * x : x;
        }
    }
    for (; i < count; ++i) {
        const vf x = load(rows + i * ld);
        acc[0] += scale ? splat(scale[i]) * x : x;
    }
    return (acc[0] + acc[1]) + (acc[2] + acc[3]);
}

// Where everything of one network sits in its padded, 64-byte aligned form.
// Hidden layer l (1..L-1) has W_l (n[l-1] x p[l]) and b_l (p[l]), p = n padded to
// kPad; the one-unit output layer has w_out (p[L-1]) and b_out (kPad, value at 0).
// Padding is zero and stays zero through Adam (zero gradient, zero moments).
// Where the classes' parameters (or Adam moments) live: tensor i of W1, b1, W2, b2, ...
// at address addr[i], class c's block of it at addr[i] + c * stride[i] floats, row-major
// within the block (a weight fan_in x fan_out, a bias fan_out). The bank's per-layer
// storage and a flat (k, P) row per class are both of this form.
struct Layers {
    const int64_t* addr;
    const int64_t* stride;
    float* at(int i, int64_t c) const { return reinterpret_cast<float*>(addr[i]) + c * stride[i]; }
};

struct Net {
    int n_layers = 0;  // L: weight layers, the last one with one unit
    int64_t n[kMaxLayers + 1] = {};
    int64_t p[kMaxLayers + 1] = {};
    int64_t off_w[kMaxLayers + 1] = {};
    int64_t off_b[kMaxLayers + 1] = {};
    int64_t size = 0;  // floats of the padded form

    bool init(int layers, const int64_t* dims) {
        if (layers < 1 || layers > kMaxLayers || dims[layers] != 1) return false;
        n_layers = layers;
        for (int l = 0; l <= layers; ++l) {
            if (dims[l] < 1) return false;
            n[l] = dims[l];
            p[l] = padded(dims[l]);
        }
        int64_t at = 0;
        for (int l = 1; l <= layers; ++l) {
            off_w[l] = at;
            at += l < layers ? n[l - 1] * p[l] : p[l - 1];
            off_b[l] = at;
            at += l < layers ? p[l] : kPad;
        }
        size = at;
        return true;
    }

    // one class's layered form (see Layers) <-> the padded form
    void unpack(const Layers& src, int64_t c, float* pad) const {
        std::memset(pad, 0, sizeof(float) * size);
        const int L = n_layers;
        for (int l = 1; l < L; ++l) {
            const float* w = src.at(2 * (l - 1), c);
            for (int64_t r = 0; r < n[l - 1]; ++r) {
                std::memcpy(pad + off_w[l] + r * p[l], w + r * n[l], sizeof(float) * n[l]);
            }
            std::memcpy(pad + off_b[l], src.at(2 * l - 1, c), sizeof(float) * n[l]);
        }
        std::memcpy(pad + off_w[L], src.at(2 * (L - 1), c), sizeof(float) * n[L - 1]);
        pad[off_b[L]] = src.at(2 * L - 1, c)[0];
    }

    void pack(const float* pad, const Layers& dst, int64_t c) const {
        const int L = n_layers;
        for (int l = 1; l < L; ++l) {
            float* w = dst.at(2 * (l - 1), c);
            for (int64_t r = 0; r < n[l - 1]; ++r) {
                std::memcpy(w + r * n[l], pad + off_w[l] + r * p[l], sizeof(float) * n[l]);
            }
            std::memcpy(dst.at(2 * l - 1, c), pad + off_b[l], sizeof(float) * n[l]);
        }
        std::memcpy(dst.at(2 * (L - 1), c), pad + off_w[L], sizeof(float) * n[L - 1]);
        dst.at(2 * L - 1, c)[0] = pad[off_b[L]];
    }
};

// Adam as torch's fused Adam computes it (aten/src/ATen/native/cpu/FusedAdamKernel.cpp,
// float, no weight decay, no amsgrad), the moments operation for operation:
//   m = fma(c1, g - m, m)               (exp_avg.lerp_(grad, 1 - beta1))
//   v = fma(c2 * g, g, v * beta2)
// and the step without torch's two divisions, which bound it (a vector's sqrt and two
// divisions took about 30 cycles, a fifth of a training step):
//   p = p + (-step_size * m) * recip(sqrt(v) * (1 / sqrt(bc2)) + eps)
// where recip, with AVX-512, is the 14-bit reciprocal estimate refined by one Newton
// step (elsewhere a true division). A step lands within a few ulps of torch's, most
// within one; the constants are rounded to float as torch rounds them.
struct AdamConst {
    float coeff, c2, beta2, inv_bc2_sqrt, eps, neg_step;
    bool small;
};

AdamConst adam_constants(double lr, double beta1, double beta2, double eps, double step) {
    const double bc1 = 1.0 - std::pow(beta1, step);
    const double bc2 = 1.0 - std::pow(beta2, step);
    const float c1 = static_cast<float>(1.0 - beta1);
    AdamConst k;
    k.small = std::fabs(c1) < 0.5f;
    k.coeff = k.small ? c1 : c1 - 1.0f;
    k.c2 = static_cast<float>(1.0 - beta2);
    k.beta2 = static_cast<float>(beta2);
    k.inv_bc2_sqrt = static_cast<float>(1.0 / std::sqrt(bc2));
    k.eps = static_cast<float>(eps);
    k.neg_step = static_cast<float>(-(lr / bc1));
    return k;
}

// The moments and the step of one parameter (the form without the vector unit).
inline void adam_one(const AdamConst& k, float& p, float g, float& m, float& v) {
    const float md = std::fma(k.coeff, g - m, k.small ? m : g);
    const float vd = std::fma(k.c2 * g, g, v * k.beta2);
    m = md;
    v = vd;
    p = p + (k.neg_step * md) / (std::sqrt(vd) * k.inv_bc2_sqrt + k.eps);
}

void adam(const AdamConst& k, int64_t size, float* __restrict p, const float* __restrict g,
          float* __restrict m, float* __restrict v) {
    int64_t d = 0;
#if defined(__AVX512F__)
    const __m512 coeff = _mm512_set1_ps(k.coeff), c2 = _mm512_set1_ps(k.c2);
    const __m512 beta2 = _mm512_set1_ps(k.beta2), inv = _mm512_set1_ps(k.inv_bc2_sqrt);
    const __m512 eps = _mm512_set1_ps(k.eps), neg_step = _mm512_set1_ps(k.neg_step);
    const __m512 one = _mm512_set1_ps(1.0f);
    for (; d + kLanes <= size; d += kLanes) {
        const __m512 gd = _mm512_loadu_ps(g + d), m0 = _mm512_loadu_ps(m + d);
        const __m512 md = _mm512_fmadd_ps(coeff, _mm512_sub_ps(gd, m0), k.small ? m0 : gd);
        const __m512 vd =
            _mm512_fmadd_ps(_mm512_mul_ps(c2, gd), gd, _mm512_mul_ps(_mm512_loadu_ps(v + d), beta2));
        _mm512_storeu_ps(m + d, md);
        _mm512_storeu_ps(v + d, vd);
        // 1 / denom: the 14-bit estimate and one Newton step
        const __m512 denom = _mm512_fmadd_ps(_mm512_sqrt_ps(vd), inv, eps);
        const __m512 r0 = _mm512_rcp14_ps(denom);
        const __m512 r = _mm512_fmadd_ps(r0, _mm512_fnmadd_ps(denom, r0, one), r0);
        const __m512 num = _mm512_mul_ps(neg_step, md);
        _mm512_storeu_ps(p + d, _mm512_fmadd_ps(num, r, _mm512_loadu_ps(p + d)));
    }
#endif
    for (; d < size; ++d) adam_one(k, p[d], g[d], m[d], v[d]);
}

// Scratch memory kept between calls, one block per thread: a fresh block of
// this size would come from mmap, and its page faults cost more than a short
// training event's arithmetic.
float* scratch(int64_t floats) {
    struct Block {
        float* mem = nullptr;
        int64_t size = 0;
        ~Block() { std::free(mem); }
    };
    static thread_local Block block;
    if (block.size < floats) {
        std::free(block.mem);
        const int64_t size = padded(floats);
        block.mem = static_cast<float*>(std::aligned_alloc(64, sizeof(float) * size));
        block.size = block.mem ? size : 0;
    }
    return block.mem;
}

// Scratch of one class's steps, 64-byte aligned and zeroed (padding must be zero).
struct Work {
    float *par, *grad, *m, *v, *x, *y, *w, *z;
    float* h[kMaxLayers + 1];
    float* dh[kMaxLayers + 1];
    float* wt[kMaxLayers + 1];

    bool init(const Net& net, int64_t batch) {
        const int L = net.n_layers;
        const int64_t bp = padded(batch);
        int64_t total = 4 * net.size + padded(batch * net.n[0]) + 3 * bp;
        for (int l = 1; l < L; ++l) total += 2 * batch * net.p[l];
        for (int l = 2; l < L; ++l) total += net.n[l] * net.p[l - 1];
        float* mem = scratch(total);
        if (!mem) return false;
        std::memset(mem, 0, sizeof(float) * total);
        float* at = mem;
        auto take = [&at](int64_t count) {
            float* out = at;
            at += count;
            return out;
        };
        par = take(net.size);
        grad = take(net.size);
        m = take(net.size);
        v = take(net.size);
        x = take(padded(batch * net.n[0]));
        y = take(bp);
        w = take(bp);
        z = take(bp);
        h[0] = x;
        for (int l = 1; l < L; ++l) {
            h[l] = take(batch * net.p[l]);
            dh[l] = take(batch * net.p[l]);
        }
        for (int l = 2; l < L; ++l) wt[l] = take(net.n[l] * net.p[l - 1]);
        return true;
    }
};

// Forward and backward of one batch of `rows` samples (x, y, w in the work
// area): the weighted-BCE gradient, as _AdamRun computes it, into work.grad.
void gradient(const Net& net, Work& wk, int64_t rows) {
    const int L = net.n_layers;
    const int64_t* n = net.n;
    const int64_t* p = net.p;
    const float* par = wk.par;
    float* grad = wk.grad;
    // forward: h[l] = relu(h[l-1] @ W_l + b_l); h[0] is (rows x n[0]) with stride n[0]
    for (int l = 1; l < L; ++l) {
        const int64_t lda = l == 1 ? n[0] : p[l - 1];
        gemm<kRelu, true>(rows, n[l - 1], p[l] / kLanes, wk.h[l - 1], lda, 1, par + net.off_w[l],
                          p[l], wk.h[l], p[l], par + net.off_b[l], nullptr, 0);
    }
    // output unit, loss: dz = w (sigmoid(z) - y)
    const int64_t top = p[L - 1];
    const float* h_top = wk.h[L - 1];
    const float* w_out = par + net.off_w[L];
    const float b_out = par[net.off_b[L]];
    for (int64_t i = 0; i < rows; ++i) {
        vf acc{};
        for (int64_t c = 0; c < top; c += kLanes) {
            acc += load(h_top + i * top + c) * load(w_out + c);
        }
        const float z = hsum(acc) + b_out;
        const float sig = 1.0f / (1.0f + std::exp(-z));
        wk.z[i] = (sig - wk.y[i]) * wk.w[i];
    }
    // output layer's gradient, and the gradient at the last hidden layer
    {
        float* gw = grad + net.off_w[L];
        float gb = 0.0f;
        for (int64_t c = 0; c < top; c += kLanes) {
            store(gw + c, column_sum(h_top + c, top, rows, wk.z));
        }
        for (int64_t i = 0; i < rows; ++i) gb += wk.z[i];
        grad[net.off_b[L]] = gb;
        if (L > 1) {
            float* d = wk.dh[L - 1];
            for (int64_t i = 0; i < rows; ++i) {
                const vf dz = splat(wk.z[i]);
                for (int64_t c = 0; c < top; c += kLanes) {
                    const vf g = dz * load(w_out + c);
                    store(d + i * top + c, load(h_top + i * top + c) > 0.0f ? g : vf{});
                }
            }
        }
    }
    // hidden layers, last to first
    for (int l = L - 1; l >= 1; --l) {
        const int64_t lda = l == 1 ? n[0] : p[l - 1];
        const float* d = wk.dh[l];
        // dW_l = h[l-1]^T @ dh[l]: rows are h's columns, the sum runs over the batch
        gemm<kNone, false>(n[l - 1], rows, p[l] / kLanes, wk.h[l - 1], 1, lda, d, p[l],
                           grad + net.off_w[l], p[l], nullptr, nullptr, 0);
        float* gb = grad + net.off_b[l];
        for (int64_t c = 0; c < p[l]; c += kLanes) {
            store(gb + c, column_sum(d + c, p[l], rows, nullptr));
        }
        if (l > 1) {
            // dh[l-1] = (dh[l] @ W_l^T) where h[l-1] > 0
            gemm<kMask, false>(rows, n[l], p[l - 1] / kLanes, d, p[l], 1, wk.wt[l], p[l - 1],
                               wk.dh[l - 1], p[l - 1], nullptr, wk.h[l - 1], p[l - 1]);
        }
    }
}

// A kLanes x kLanes tile transposed in registers: log2(kLanes) rounds of the perfect
// shuffle (row k and row k + kLanes/2 interleaved into rows 2k and 2k + 1) rotate the
// bits of (row, column) by half their number, which swaps row and column.
inline void transpose_tile(const float* src, int64_t lds, float* dst, int64_t ldd) {
#if EMDB_LANES == 16
    constexpr int kRounds = 4;
    const vi lo = {0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23};
    const vi hi = {8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31};
#elif EMDB_LANES == 8
    constexpr int kRounds = 3;
    const vi lo = {0, 8, 1, 9, 2, 10, 3, 11};
    const vi hi = {4, 12, 5, 13, 6, 14, 7, 15};
#else
    constexpr int kRounds = 2;
    const vi lo = {0, 4, 1, 5};
    const vi hi = {2, 6, 3, 7};
#endif
    vf a[kLanes], b[kLanes];
#pragma GCC unroll 16
    for (int i = 0; i < kLanes; ++i) a[i] = load(src + i * lds);
#pragma GCC unroll 4
    for (int round = 0; round < kRounds; ++round) {
#pragma GCC unroll 8
        for (int i = 0; i < kLanes / 2; ++i) {
            b[2 * i] = __builtin_shuffle(a[i], a[i + kLanes / 2], lo);
            b[2 * i + 1] = __builtin_shuffle(a[i], a[i + kLanes / 2], hi);
        }
#pragma GCC unroll 16
        for (int i = 0; i < kLanes; ++i) a[i] = b[i];
    }
#pragma GCC unroll 16
    for (int i = 0; i < kLanes; ++i) store(dst + i * ldd, a[i]);
}

// W_l^T (n[l] x p[l-1], zero padding columns) for the backward pass.
void transpose_weights(const Net& net, Work& wk) {
    for (int l = 2; l < net.n_layers; ++l) {
        const float* w = wk.par + net.off_w[l];
        float* t = wk.wt[l];
        const int64_t rows = net.n[l - 1], cols = net.n[l], pw = net.p[l], pt = net.p[l - 1];
        const int64_t full_r = rows / kLanes * kLanes, full_c = cols / kLanes * kLanes;
        for (int64_t r = 0; r < full_r; r += kLanes) {
            for (int64_t c = 0; c < full_c; c += kLanes) {
                transpose_tile(w + r * pw + c, pw, t + c * pt + r, pt);
            }
        }
        for (int64_t r = 0; r < rows; ++r) {
            for (int64_t c = r < full_r ? full_c : 0; c < cols; ++c) t[c * pt + r] = w[r * pw + c];
        }
    }
}

struct FlushDenormals {
#if defined(__x86_64__) || defined(__i386__)
    unsigned int saved;
    FlushDenormals() : saved(_mm_getcsr()) { _mm_setcsr(saved | 0x8040u); }  // FTZ | DAZ
    ~FlushDenormals() { _mm_setcsr(saved); }
#endif
};

}  // namespace

extern "C" {

// Train k classes on their schedules, in place. classes (k,): which classes of the
// storage; par, m, v: the parameters and Adam's two moments in the layered form of
// Layers (addresses and class strides, 2L each); steps: one float Adam step count per
// class of the storage, at steps[c]; buf_x (k, buf_size, D), buf_y (k, buf_size):
// the j-th class's FIFO; slot_of (k, n_steps, batch) int64 and weight (k, n_steps,
// batch) float: sample slots and loss weights per step (weight 0 = padding, which
// contributes exactly nothing); total (k,): the steps each class takes. The caller
// vouches for the storage's shapes; the schedule is checked here.
// Returns 0, or a negative code for arguments that do not fit.
int emdb_train_event(int n_layers, const int64_t* dims, int64_t k, const int64_t* classes,
                     const int64_t* par_addr, const int64_t* par_stride, const int64_t* m_addr,
                     const int64_t* m_stride, const int64_t* v_addr, const int64_t* v_stride,
                     float* steps, const float* buf_x, const float* buf_y, int64_t buf_size,
                     const int64_t* slot_of, const float* weight, int64_t n_steps, int64_t batch,
                     const int64_t* total, double lr, double beta1, double beta2, double eps) {
    Net net;
    if (!net.init(n_layers, dims)) return -1;
    Work wk;
    if (!wk.init(net, batch)) return -3;
    // every argument is checked before anything is written
    for (int64_t j = 0; j < k; ++j) {
        if (total[j] < 0 || total[j] > n_steps) return -4;
        for (int64_t b = 0; b < total[j] * batch; ++b) {
            const int64_t at = j * n_steps * batch + b;
            if (weight[at] != 0.0f && (slot_of[at] < 0 || slot_of[at] >= buf_size)) return -5;
        }
    }
    const Layers par{par_addr, par_stride}, mom{m_addr, m_stride}, var{v_addr, v_stride};
    FlushDenormals flush;
    const int64_t D = net.n[0];
    for (int64_t j = 0; j < k; ++j) {
        if (total[j] == 0) continue;
        const int64_t c = classes[j];
        net.unpack(par, c, wk.par);
        net.unpack(mom, c, wk.m);
        net.unpack(var, c, wk.v);
        const float* bx = buf_x + j * buf_size * D;
        const float* by = buf_y + j * buf_size;
        for (int64_t s = 0; s < total[j]; ++s) {
            const int64_t* slots = slot_of + (j * n_steps + s) * batch;
            const float* ws = weight + (j * n_steps + s) * batch;
            int64_t rows = 0;
            for (int64_t b = 0; b < batch; ++b) {
                if (ws[b] == 0.0f) continue;
                const int64_t slot = slots[b];
                std::memcpy(wk.x + rows * D, bx + slot * D, sizeof(float) * D);
                wk.y[rows] = by[slot];
                wk.w[rows] = ws[b];
                ++rows;
            }
            transpose_weights(net, wk);
            gradient(net, wk, rows);
            steps[c] += 1.0f;
            const double t = static_cast<double>(steps[c]);
            adam(adam_constants(lr, beta1, beta2, eps, t), net.size, wk.par, wk.grad, wk.m, wk.v);
        }
        net.pack(wk.par, par, c);
        net.pack(wk.m, mom, c);
        net.pack(wk.v, var, c);
    }
    return 0;
}

// The logits of k classes at S states, out (k, S): for each class on its own,
// h_l = relu(h_{l-1} @ W_l + b_l) and z = h_top . w_out + b_out, straight from the
// bank's per-layer storage (layer l of class c at layers[2(l-1)] + c * n[l-1] * n[l],
// its bias at layers[2l-1] + c * n[l]). Every hidden width must be a multiple of 16
// (the vectors need no padding then); classes (k,) picks the classes, null: 0..k-1.
// A class's logits do not depend on the other classes or on S's chunking.
// Returns 0, or a negative code for arguments that do not fit.
int emdb_logits(int n_layers, const int64_t* dims, const int64_t* layers, int64_t k,
                const int64_t* classes, int64_t S, const float* x, float* out) {
    if (n_layers < 1 || n_layers > kMaxLayers || dims[n_layers] != 1) return -1;
    int64_t widest = 1;
    for (int l = 1; l < n_layers; ++l) {
        if (dims[l] < 1 || dims[l] % kPad != 0) return -2;
        if (dims[l] > widest) widest = dims[l];
    }
    constexpr int64_t kChunk = 48;  // states at a time: two hidden blocks stay in L1/L2
    static thread_local float* work = nullptr;
    static thread_local int64_t have = 0;
    const int64_t need = 2 * kChunk * widest;
    if (have < need) {
        std::free(work);
        work = static_cast<float*>(std::aligned_alloc(64, sizeof(float) * padded(need)));
        have = work ? padded(need) : 0;
        if (!work) return -3;
    }
    const int L = n_layers;
    const int64_t D = dims[0];
    for (int64_t j = 0; j < k; ++j) {
        const int64_t c = classes ? classes[j] : j;
        const float* w_out = reinterpret_cast<const float*>(layers[2 * (L - 1)]) + c * dims[L - 1];
        const float b_out = reinterpret_cast<const float*>(layers[2 * L - 1])[c];
        for (int64_t s0 = 0; s0 < S; s0 += kChunk) {
            const int64_t rows = S - s0 < kChunk ? S - s0 : kChunk;
            const float* h = x + s0 * D;
            int64_t lda = D;
            float* next = work;
            for (int l = 1; l < L; ++l) {
                const float* W = reinterpret_cast<const float*>(layers[2 * (l - 1)]) +
                                 c * dims[l - 1] * dims[l];
                const float* b = reinterpret_cast<const float*>(layers[2 * l - 1]) + c * dims[l];
                gemm<kRelu, true>(rows, dims[l - 1], dims[l] / kLanes, h, lda, 1, W, dims[l],
                                  next, dims[l], b, nullptr, 0);
                h = next;
                lda = dims[l];
                next = next == work ? work + kChunk * widest : work;
            }
            const int64_t top = dims[L - 1];
            for (int64_t i = 0; i < rows; ++i) {
                float z;
                if (L > 1) {
                    vf acc{};
                    for (int64_t q = 0; q < top; q += kLanes) {
                        acc += load(h + i * top + q) * load(w_out + q);
                    }
                    z = hsum(acc);
                } else {
                    z = 0.0f;
                    for (int64_t q = 0; q < top; ++q) z += h[i * top + q] * w_out[q];
                }
                out[j * S + s0 + i] = z + b_out;
            }
        }
    }
    return 0;
}

}  // extern "C"

// ---------------------------------------------------------------- benchmark

namespace {

typedef void (*sgemm_fn)(const char*, const char*, const int*, const int*, const int*,
                         const float*, const float*, const int*, const float*, const int*,
                         const float*, float*, const int*);

// Row-major C (M x N) = op(A) @ op(B) through a Fortran (column-major) sgemm.
void blas(sgemm_fn f, bool ta, bool tb, int64_t m, int64_t n, int64_t k, const float* A,
          int64_t lda, const float* B, int64_t ldb, float* C, int64_t ldc) {
    const int M = static_cast<int>(m), N = static_cast<int>(n), K = static_cast<int>(k);
    const int la = static_cast<int>(lda), lb = static_cast<int>(ldb), lc = static_cast<int>(ldc);
    const float one = 1.0f, zero = 0.0f;
    const char na = tb ? 'T' : 'N', nb = ta ? 'T' : 'N';
    f(&na, &nb, &N, &M, &K, &one, B, &lb, A, &la, &zero, C, &lc);
}

}  // namespace

extern "C" {

// The matrix products of `iters` training steps on one batch of `batch`
// samples, and nothing else: forward (h[l] = h[l-1] @ W_l, the output unit)
// and backward (dW_l = h[l-1]^T @ dh[l], dh[l-1] = dh[l] @ W_l^T), on fixed
// data. mode 0: this file's kernels (W_l^T kept, not rebuilt); mode 1: the
// given Fortran sgemm for every product. The last weight gradients go to
// `out` (the padded layout, `out_size` floats) so the two modes can be
// checked against each other. Returns 0, or a negative code.
int emdb_shape_loop(int n_layers, const int64_t* dims, int64_t batch, int64_t iters, int mode,
                    void* sgemm, float* out, int64_t out_size) {
    Net net;
    if (!net.init(n_layers, dims) || batch < 1) return -1;
    if (mode == 1 && !sgemm) return -2;
    if (out && out_size != net.size) return -3;
    Work wk;
    if (!wk.init(net, batch)) return -4;
    const int L = net.n_layers;
    const int64_t* n = net.n;
    const int64_t* p = net.p;
    for (int64_t i = 0; i < net.size; ++i) wk.par[i] = 0.01f * static_cast<float>(i % 97) - 0.4f;
    for (int64_t i = 0; i < batch * n[0]; ++i) wk.x[i] = 0.001f * static_cast<float>(i % 1013);
    transpose_weights(net, wk);
    float* g = wk.grad;
    const sgemm_fn f = reinterpret_cast<sgemm_fn>(sgemm);
    const int64_t top = p[L - 1];
    float* h_top = wk.h[L - 1];
    const float* w_out = wk.par + net.off_w[L];
    const int in_top = static_cast<int>(n[L - 1]), b = static_cast<int>(batch);
    for (int64_t it = 0; it < iters; ++it) {
        for (int l = 1; l < L; ++l) {
            const int64_t lda = l == 1 ? n[0] : p[l - 1];
            const float* w = wk.par + net.off_w[l];
            if (mode == 0) {
                gemm<kNone, false>(batch, n[l - 1], p[l] / kLanes, wk.h[l - 1], lda, 1, w, p[l],
                                   wk.h[l], p[l], nullptr, nullptr, 0);
            } else {
                blas(f, false, false, b, n[l], n[l - 1], wk.h[l - 1], lda, w, p[l], wk.h[l], p[l]);
            }
        }
        if (mode == 0) {
            for (int64_t i = 0; i < batch; ++i) {
                vf acc{};
                for (int64_t c = 0; c < top; c += kLanes) {
                    acc += load(h_top + i * top + c) * load(w_out + c);
                }
                wk.z[i] = hsum(acc);
            }
            for (int64_t c = 0; c < top; c += kLanes) {
                vf acc{};
                for (int64_t i = 0; i < batch; ++i) {
                    acc += splat(wk.z[i]) * load(h_top + i * top + c);
                }
                store(g + net.off_w[L] + c, acc);
            }
            for (int64_t i = 0; i < batch; ++i) {
                const vf dz = splat(wk.z[i]);
                for (int64_t c = 0; c < top; c += kLanes) {
                    store(wk.dh[L - 1] + i * top + c, dz * load(w_out + c));
                }
            }
        } else {
            blas(f, false, false, b, 1, in_top, h_top, top, w_out, 1, wk.z, 1);
            blas(f, true, false, in_top, 1, b, h_top, top, wk.z, 1, g + net.off_w[L], 1);
            blas(f, false, false, b, in_top, 1, wk.z, 1, w_out, top, wk.dh[L - 1], top);
        }
        for (int l = L - 1; l >= 1; --l) {
            const int64_t lda = l == 1 ? n[0] : p[l - 1];
            float* gw = g + net.off_w[l];
            if (mode == 0) {
                gemm<kNone, false>(n[l - 1], batch, p[l] / kLanes, wk.h[l - 1], 1, lda, wk.dh[l],
                                   p[l], gw, p[l], nullptr, nullptr, 0);
                if (l > 1) {
                    gemm<kNone, false>(batch, n[l], p[l - 1] / kLanes, wk.dh[l], p[l], 1,
                                       wk.wt[l], p[l - 1], wk.dh[l - 1], p[l - 1], nullptr,
                                       nullptr, 0);
                }
            } else {
                blas(f, true, false, n[l - 1], n[l], b, wk.h[l - 1], lda, wk.dh[l], p[l], gw, p[l]);
                if (l > 1) {
                    blas(f, false, true, b, n[l - 1], n[l], wk.dh[l], p[l], wk.par + net.off_w[l],
                         p[l], wk.dh[l - 1], p[l - 1]);
                }
            }
        }
    }
    if (out) std::memcpy(out, g, sizeof(float) * net.size);
    return 0;
}

// `iters` Adam steps of one network (the padded layout) on a fixed gradient, and
// nothing else: what one training step's Adam update costs on its own (its square
// roots and reciprocals are not matrix arithmetic). Returns 0, or -1.
int emdb_adam_loop(int n_layers, const int64_t* dims, int64_t iters) {
    Net net;
    if (!net.init(n_layers, dims)) return -1;
    Work wk;
    if (!wk.init(net, 1)) return -1;
    for (int64_t i = 0; i < net.size; ++i) {
        wk.par[i] = 0.01f * static_cast<float>(i % 97) - 0.4f;
        wk.grad[i] = 0.001f * static_cast<float>(i % 89) - 0.04f;
    }
    for (int64_t it = 0; it < iters; ++it) {
        adam(adam_constants(1e-3, 0.9, 0.999, 1e-7, static_cast<double>(it + 1)), net.size,
             wk.par, wk.grad, wk.m, wk.v);
    }
    return 0;
}

int64_t emdb_padded_size(int n_layers, const int64_t* dims) {
    Net net;
    return net.init(n_layers, dims) ? net.size : -1;
}

}  // extern "C"
