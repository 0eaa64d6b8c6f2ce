// A 4x4 stride-2 SAME convolution followed by a leaky ReLU as one autograd function, for the
// spectrally normalised convolution stacks (models/src/conv_leaky.rs says what it saves). libtorch's C
// API, which tch binds, has neither the fused kernel nor a way to define an autograd function.
//
// Forward: oneDNN's convolution with the leaky ReLU as a post-op (`mkldnn::_convolution_pointwise`,
// the fused kernel libtorch registers for its CPU compiler), so the activation costs no pass of its own.
// Backward: the leaky ReLU's mask applied to the incoming gradient (read off the saved output: for a
// positive slope, y > 0 exactly where the convolution's output is > 0), then libtorch's convolution
// backward for the input and weight gradients that are needed, and the bias gradient as a sum.

#include <ATen/ATen.h>
#include "isa.h"
#include "parallel.h"
#include <ATen/core/dispatch/Dispatcher.h>
#include <torch/csrc/autograd/custom_function.h>

#include <immintrin.h>

// GCC 12 reports its own intrinsics' `_mm512_undefined_*` placeholders as maybe uninitialised once
// inlined here (a false positive of the compiler's headers).
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <string>
#include <tuple>

namespace {

using torch::autograd::AutogradContext;
using torch::autograd::tensor_list;

constexpr int64_t kStride = 2;
constexpr int64_t kPadding = 1;

at::Tensor convolution_with_leaky_relu(const at::Tensor& x, const at::Tensor& w, const at::Tensor& b,
                                       double slope) {
  static const auto op =
      c10::Dispatcher::singleton().findSchemaOrThrow("mkldnn::_convolution_pointwise", "");
  std::vector<c10::IValue> stack;
  stack.reserve(10);
  stack.emplace_back(x);
  stack.emplace_back(w);
  stack.emplace_back(b);
  stack.emplace_back(std::vector<int64_t>{kPadding, kPadding});
  stack.emplace_back(std::vector<int64_t>{kStride, kStride});
  stack.emplace_back(std::vector<int64_t>{1, 1});
  stack.emplace_back(int64_t{1});
  stack.emplace_back(std::string("leaky_relu"));
  c10::List<std::optional<at::Scalar>> scalars;
  scalars.push_back(at::Scalar(slope));
  stack.emplace_back(scalars);
  stack.emplace_back(c10::IValue());
  op.callBoxed(&stack);
  return stack[0].toTensor();
}

// g * (y > 0 ? 1 : slope) over bf16 values, 32 at a time; y > 0 compares the raw bits as signed
// 16-bit integers (positive bf16 values are exactly the positive integers). With `streaming`, `out`
// must be 64-byte aligned and n a multiple of 32: the results go to memory with non-temporal stores,
// which skip reading the destination's cache lines first. The kernel is bound by memory bandwidth
// (about 15 GB/s here while a training step runs), so that read was a quarter of its traffic: the
// masks of one bf16 iteration went from 7.9-9.6 to 6.9-7.7 ms (bench/RESULTS.md).
__attribute__((target("avx512f,avx512bw,avx512bf16"))) void leaky_mask_bf16_avx512(
    const uint16_t* g, const uint16_t* y, uint16_t* out, int64_t n, float slope, bool streaming) {
  const __m512 s = _mm512_set1_ps(slope);
  const __m512i zero = _mm512_setzero_si512();
  int64_t i = 0;
  for (; i + 32 <= n; i += 32) {
    const __m512i gv = _mm512_loadu_si512(g + i);
    const __m512i yv = _mm512_loadu_si512(y + i);
    const __mmask32 positive = _mm512_cmpgt_epi16_mask(yv, zero);
    const __m512 lo = _mm512_cvtpbh_ps((__m256bh)_mm512_castsi512_si256(gv));
    const __m512 hi = _mm512_cvtpbh_ps((__m256bh)_mm512_extracti64x4_epi64(gv, 1));
    const __m512i scaled = (__m512i)_mm512_cvtne2ps_pbh(_mm512_mul_ps(hi, s), _mm512_mul_ps(lo, s));
    const __m512i result = _mm512_mask_blend_epi16(positive, scaled, gv);
    if (streaming) {
      _mm512_stream_si512(reinterpret_cast<__m512i*>(out + i), result);
    } else {
      _mm512_storeu_si512(out + i, result);
    }
  }
  if (streaming) {
    // Non-temporal stores are weakly ordered: make them visible before the threads join.
    _mm_sfence();
  }
  for (; i < n; ++i) {
    if (static_cast<int16_t>(y[i]) > 0) {
      out[i] = g[i];
    } else {
      const float v = c10::BFloat16(g[i], c10::BFloat16::from_bits()) * slope;
      out[i] = c10::BFloat16(v).x;
    }
  }
}

bool has_avx512_bf16() {
  static const bool has = __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512bf16") &&
                          !avx512_capped_by_environment();
  return has;
}

at::Tensor leaky_relu_mask(const at::Tensor& grad, const at::Tensor& y, double slope) {
  if (grad.scalar_type() != at::kBFloat16 || y.scalar_type() != at::kBFloat16 ||
      !has_avx512_bf16() || !y.is_non_overlapping_and_dense()) {
    return at::leaky_relu_backward(grad, y, slope, true);
  }
  const at::Tensor g = grad.strides() == y.strides() ? grad : grad.contiguous(y.suggest_memory_format());
  if (g.strides() != y.strides()) {
    return at::leaky_relu_backward(grad, y, slope, true);
  }
  at::Tensor out = at::empty_like(y);
  const auto* gp = reinterpret_cast<const uint16_t*>(g.data_ptr());
  const auto* yp = reinterpret_cast<const uint16_t*>(y.data_ptr());
  auto* op = reinterpret_cast<uint16_t*>(out.data_ptr());
  const float s = static_cast<float>(slope);
  const int64_t n = y.numel(), lanes = 32;
  const bool aligned = reinterpret_cast<uintptr_t>(op) % 64 == 0;
  // Whole 64-byte blocks over the threads (chunks of 64 KiB or more keep their fixed costs small),
  // streamed where aligned; the tail after them in plain stores.
  const int64_t blocks = n / lanes;
  at::parallel_for(0, blocks, 1024, [&](int64_t begin, int64_t end) {
    leaky_mask_bf16_avx512(gp + begin * lanes, yp + begin * lanes, op + begin * lanes, (end - begin) * lanes, s,
                           aligned);
  });
  const int64_t done = blocks * lanes;
  leaky_mask_bf16_avx512(gp + done, yp + done, op + done, n - done, s, false);
  return out;
}

// Transposes a 32 x 32 tile of 16-bit values: row i of `dst` (rows `dst_stride` apart) gets column i of
// `src`. Five rounds in registers; in the round of block size b, rows i and i + b exchange their
// off-diagonal b x b blocks. With `streaming` the rows are stored non-temporally (64-byte aligned).
__attribute__((target("avx512f,avx512bw"))) void transpose_tile_u16(const uint16_t* src, int64_t src_stride,
                                                                   uint16_t* dst, int64_t dst_stride,
                                                                   bool streaming) {
  __m512i r[32];
  for (int i = 0; i < 32; ++i) {
    r[i] = _mm512_loadu_si512(src + i * src_stride);
  }
  for (int b = 16; b >= 1; b /= 2) {
    alignas(64) uint16_t keep_low[32], keep_high[32];
    for (int j = 0; j < 32; ++j) {
      // Indices 32 and up pick from row i + b. Row i keeps its element j where (j & b) == 0 and takes
      // row i + b's element j - b elsewhere; row i + b takes row i's element j + b where (j & b) == 0.
      keep_low[j] = static_cast<uint16_t>((j & b) ? 32 + j - b : j);
      keep_high[j] = static_cast<uint16_t>((j & b) ? 32 + j : j + b);
    }
    const __m512i low = _mm512_load_si512(keep_low), high = _mm512_load_si512(keep_high);
    for (int i = 0; i < 32; ++i) {
      if (i & b) {
        continue;
      }
      const __m512i a = r[i], c = r[i + b];
      r[i] = _mm512_permutex2var_epi16(a, low, c);
      r[i + b] = _mm512_permutex2var_epi16(a, high, c);
    }
  }
  for (int i = 0; i < 32; ++i) {
    if (streaming) {
      _mm512_stream_si512(reinterpret_cast<__m512i*>(dst + i * dst_stride), r[i]);
    } else {
      _mm512_storeu_si512(dst + i * dst_stride, r[i]);
    }
  }
}

bool has_avx512bw() {
  static const bool has = __builtin_cpu_supports("avx512bw") && !avx512_capped_by_environment();
  return has;
}

// A channels-last (N, C, H, W) tensor of 2-byte values as a channels-last (C, N, H, W) one: memory
// N,H,W,C to C,H,W,N, one N x C transpose per pixel, in 32 x 32 tiles (ATen's strided copy of this
// permutation runs at a twentieth of a plain copy's speed). Consecutive tiles go along N, so that the
// destination rows fill in order; whole tiles are transposed in registers and streamed out when the
// rows are aligned, partial ones element by element. Against a scalar transpose of every tile: 0.88
// against 1.27 ms for a 256 x 64 x 12 x 12 tensor alone, and 1.03-1.05 against 1.52-1.78 ms for the
// swaps of one bf16 training iteration (three alternating runs).
at::Tensor swap_batch_and_channels(const at::Tensor& x) {
  TORCH_CHECK(x.element_size() == 2 && x.is_contiguous(at::MemoryFormat::ChannelsLast),
              "swap_batch_and_channels takes a channels-last tensor of 2-byte values");
  const int64_t n = x.size(0), c = x.size(1), pixels = x.size(2) * x.size(3);
  at::Tensor out = at::empty({c, n, x.size(2), x.size(3)}, x.options().memory_format(at::MemoryFormat::ChannelsLast));
  const auto* src = reinterpret_cast<const uint16_t*>(x.data_ptr());
  auto* dst = reinterpret_cast<uint16_t*>(out.data_ptr());
  constexpr int64_t kTile = 32;
  const int64_t n_tiles = (n + kTile - 1) / kTile, c_tiles = (c + kTile - 1) / kTile;
  const bool simd = has_avx512bw();
  const bool streaming = n % kTile == 0 && reinterpret_cast<uintptr_t>(dst) % 64 == 0;
  at::parallel_for(0, pixels * c_tiles * n_tiles, 1, [&](int64_t begin, int64_t end) {
    for (int64_t task = begin; task < end; ++task) {
      const int64_t n0 = task % n_tiles * kTile, c0 = task / n_tiles % c_tiles * kTile;
      const int64_t p = task / (n_tiles * c_tiles);
      const int64_t n1 = std::min(n, n0 + kTile), c1 = std::min(c, c0 + kTile);
      const uint16_t* from = src + (n0 * pixels + p) * c + c0;
      uint16_t* to = dst + (c0 * pixels + p) * n + n0;
      if (simd && n1 - n0 == kTile && c1 - c0 == kTile) {
        transpose_tile_u16(from, pixels * c, to, pixels * n, streaming);
        continue;
      }
      for (int64_t ci = 0; ci < c1 - c0; ++ci) {
        for (int64_t ni = 0; ni < n1 - n0; ++ni) {
          to[ci * pixels * n + ni] = from[ni * pixels * c + ci];
        }
      }
    }
    if (streaming) {
      _mm_sfence();
    }
  });
  return out;
}

// The weight gradient of the 4x4 stride-2 convolution as a forward convolution over the batch:
// dW[o, c, a, b] = sum_n sum_ij x_pad[n, c, 2i + a, 2j + b] g[n, o, i, j], i.e. the images' channels
// as a batch, the images as channels and the output gradient as a kernel dilated by the stride.
at::Tensor weight_gradient_by_convolution(const at::Tensor& g, const at::Tensor& x) {
  const at::Tensor xt = swap_batch_and_channels(x.contiguous(at::MemoryFormat::ChannelsLast));
  const at::Tensor gt = swap_batch_and_channels(g.contiguous(at::MemoryFormat::ChannelsLast));
  const int64_t dilation = kStride;
  const at::Tensor out = at::conv2d(xt, gt, {}, {1, 1}, {kPadding, kPadding}, {dilation, dilation});
  return out.transpose(0, 1).contiguous(at::MemoryFormat::ChannelsLast);
}

struct ConvLeaky : public torch::autograd::Function<ConvLeaky> {
  static at::Tensor forward(AutogradContext* ctx, const at::Tensor& x, const at::Tensor& w,
                            const at::Tensor& b, double slope, bool weight_gradient_by_convolution) {
    at::Tensor y = convolution_with_leaky_relu(x, w, b, slope);
    ctx->save_for_backward({x, w, y});
    ctx->saved_data["slope"] = slope;
    ctx->saved_data["by_convolution"] = weight_gradient_by_convolution;
    return y;
  }

  static tensor_list backward(AutogradContext* ctx, tensor_list grads) {
    const auto saved = ctx->get_saved_variables();
    const at::Tensor& x = saved[0];
    const at::Tensor& w = saved[1];
    const at::Tensor& y = saved[2];
    const double slope = ctx->saved_data["slope"].toDouble();
    const at::Tensor g = leaky_relu_mask(grads[0], y, slope);
    const bool by_convolution = ctx->saved_data["by_convolution"].toBool() && ctx->needs_input_grad(1) &&
                                x.element_size() == 2;
    // Asked for a bias gradient, oneDNN runs its whole weight-gradient kernel even when the weight's
    // is not wanted; the bias gradient alone is a sum.
    const bool bias_apart = by_convolution || !ctx->needs_input_grad(1);
    const std::array<bool, 3> needed = {ctx->needs_input_grad(0), ctx->needs_input_grad(1) && !by_convolution,
                                        ctx->needs_input_grad(2) && !bias_apart};
    std::tuple<at::Tensor, at::Tensor, at::Tensor> native;
    if (needed[0] || needed[1] || needed[2]) {
      native = at::convolution_backward(g, x, w, std::vector<int64_t>{w.size(0)}, {kStride, kStride},
                                        {kPadding, kPadding}, {1, 1}, false, {0, 0}, 1, needed);
    }
    at::Tensor gw = by_convolution ? weight_gradient_by_convolution(g, x) : std::get<1>(native);
    at::Tensor gb = bias_apart && ctx->needs_input_grad(2)
                        ? g.sum({0, 2, 3}, false, at::kFloat).to(g.scalar_type())
                        : std::get<2>(native);
    return {std::get<0>(native), gw, gb, at::Tensor(), at::Tensor()};
  }
};

}  // namespace

// The C entry point for Rust (models/src/conv_leaky.rs). Tensors are tch's handles (a heap-allocated
// at::Tensor each). On success `*out` is a new handle and the result is null; on failure the result is
// the error's message, to be released with free().
extern "C" char* wsc_conv_leaky(const at::Tensor* x, const at::Tensor* w, const at::Tensor* b, double slope,
                                bool weight_gradient_by_convolution, at::Tensor** out) {
  try {
    *out = new at::Tensor(ConvLeaky::apply(*x, *w, *b, slope, weight_gradient_by_convolution));
    return nullptr;
  } catch (const std::exception& e) {
    return strdup(e.what());
  }
}
