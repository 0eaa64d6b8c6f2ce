// One Adam update of a parameter buffer, its two moments and its gradient in a single pass
// (models/src/adam.rs keeps the state and says how the update is written):
//
//   m <- m + (1 - beta1) (g - m),   u <- beta2 u + g^2,   p <- p + m / (sqrt(u) root_scale + eps_scaled).
//
// As libtorch operations this is seven kernels (lerp_, mul_, addcmul_, sqrt, mul_, add_, addcdiv_),
// about twenty passes over the buffers; the update is bound by memory bandwidth, and this pass reads
// four buffers and writes three.

#include <ATen/ATen.h>
#include "isa.h"
#include "parallel.h"
#include <torch/csrc/autograd/variable.h>

#include <immintrin.h>

// GCC 12 reports its own intrinsics' `_mm512_undefined_*` placeholders as maybe uninitialised once
// inlined here (a false positive of the compiler's headers, as in conv_leaky.cpp).
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"

#include <cmath>
#include <cstdint>
#include <cstring>

namespace {

struct Coefficients {
  float first_weight;  // 1 - beta1
  float beta2;
  float root_scale;
  float eps_scaled;
};

inline void update_scalar(float* p, const float* g, float* m, float* u, int64_t n, const Coefficients& k) {
  for (int64_t i = 0; i < n; ++i) {
    m[i] += k.first_weight * (g[i] - m[i]);
    u[i] = k.beta2 * u[i] + g[i] * g[i];
    p[i] += m[i] / (std::sqrt(u[i]) * k.root_scale + k.eps_scaled);
  }
}

__attribute__((target("avx512f"))) void update_avx512(float* p, const float* g, float* m, float* u, int64_t n,
                                                      const Coefficients& k) {
  const __m512 w = _mm512_set1_ps(k.first_weight), b2 = _mm512_set1_ps(k.beta2);
  const __m512 scale = _mm512_set1_ps(k.root_scale), eps = _mm512_set1_ps(k.eps_scaled);
  int64_t i = 0;
  for (; i + 16 <= n; i += 16) {
    const __m512 gv = _mm512_loadu_ps(g + i);
    const __m512 mv = _mm512_fmadd_ps(w, _mm512_sub_ps(gv, _mm512_loadu_ps(m + i)), _mm512_loadu_ps(m + i));
    const __m512 uv = _mm512_fmadd_ps(gv, gv, _mm512_mul_ps(b2, _mm512_loadu_ps(u + i)));
    const __m512 d = _mm512_fmadd_ps(_mm512_sqrt_ps(uv), scale, eps);
    _mm512_storeu_ps(m + i, mv);
    _mm512_storeu_ps(u + i, uv);
    _mm512_storeu_ps(p + i, _mm512_add_ps(_mm512_loadu_ps(p + i), _mm512_div_ps(mv, d)));
  }
  update_scalar(p + i, g + i, m + i, u + i, n - i, k);
}

// The same pass eight values at a time, for CPUs with AVX2 and FMA but no AVX-512 (AMD Zen, older Xeons):
// without it they ran the scalar loop, which the baseline x86-64 target compiles to 4-wide SSE.
__attribute__((target("avx2,fma"))) void update_avx2(float* p, const float* g, float* m, float* u, int64_t n,
                                                    const Coefficients& k) {
  const __m256 w = _mm256_set1_ps(k.first_weight), b2 = _mm256_set1_ps(k.beta2);
  const __m256 scale = _mm256_set1_ps(k.root_scale), eps = _mm256_set1_ps(k.eps_scaled);
  int64_t i = 0;
  for (; i + 8 <= n; i += 8) {
    const __m256 gv = _mm256_loadu_ps(g + i);
    const __m256 mv = _mm256_fmadd_ps(w, _mm256_sub_ps(gv, _mm256_loadu_ps(m + i)), _mm256_loadu_ps(m + i));
    const __m256 uv = _mm256_fmadd_ps(gv, gv, _mm256_mul_ps(b2, _mm256_loadu_ps(u + i)));
    const __m256 d = _mm256_fmadd_ps(_mm256_sqrt_ps(uv), scale, eps);
    _mm256_storeu_ps(m + i, mv);
    _mm256_storeu_ps(u + i, uv);
    _mm256_storeu_ps(p + i, _mm256_add_ps(_mm256_loadu_ps(p + i), _mm256_div_ps(mv, d)));
  }
  update_scalar(p + i, g + i, m + i, u + i, n - i, k);
}

enum class Path { kScalar, kAvx2, kAvx512 };

// The widest vector path this CPU has and the environment allows (isa.h).
Path vector_path() {
  static const Path path = [] {
    if (__builtin_cpu_supports("avx512f") && !avx512_capped_by_environment()) {
      return Path::kAvx512;
    }
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && !avx2_capped_by_environment()) {
      return Path::kAvx2;
    }
    return Path::kScalar;
  }();
  return path;
}

void adam_update(const at::Tensor& p, const at::Tensor& grad, const at::Tensor& m, const at::Tensor& u,
                 const Coefficients& k) {
  const at::Tensor g = grad.contiguous();
  const bool flat_fp32 = p.device().is_cpu() && g.device().is_cpu() && p.scalar_type() == at::kFloat &&
                         g.scalar_type() == at::kFloat && m.scalar_type() == at::kFloat &&
                         u.scalar_type() == at::kFloat && p.is_contiguous() && m.is_contiguous() &&
                         u.is_contiguous();
  TORCH_CHECK(g.numel() == p.numel() && m.numel() == p.numel() && u.numel() == p.numel(),
              "adam_update: the parameter, its gradient and its moments differ in size");
  if (!flat_fp32) {
    // Anything else (another device or dtype) in libtorch's operations.
    at::NoGradGuard no_grad;
    m.lerp_(g.view_as(m), k.first_weight);
    u.mul_(k.beta2).addcmul_(g.view_as(u), g.view_as(u));
    p.addcdiv_(m.view_as(p), u.sqrt().mul_(k.root_scale).add_(k.eps_scaled).view_as(p));
    return;
  }
  float* pp = p.data_ptr<float>();
  const float* gp = g.data_ptr<float>();
  float* mp = m.data_ptr<float>();
  float* up = u.data_ptr<float>();
  const Path path = vector_path();
  // Whole 16-value blocks over the threads and the tail after them, so that which values take the vector
  // path does not depend on the number of threads (it is the same arithmetic only where the compiler
  // contracts the scalar loop into the same fused multiply-adds).
  constexpr int64_t kBlock = 16;
  const int64_t blocks = p.numel() / kBlock;
  at::parallel_for(0, blocks, 1024, [&](int64_t begin, int64_t end) {
    const int64_t at = begin * kBlock, n = (end - begin) * kBlock;
    switch (path) {
      case Path::kAvx512:
        update_avx512(pp + at, gp + at, mp + at, up + at, n, k);
        break;
      case Path::kAvx2:
        update_avx2(pp + at, gp + at, mp + at, up + at, n, k);
        break;
      case Path::kScalar:
        update_scalar(pp + at, gp + at, mp + at, up + at, n, k);
        break;
    }
  });
  const int64_t done = blocks * kBlock;
  update_scalar(pp + done, gp + done, mp + done, up + done, p.numel() - done, k);
  // Written through raw pointers: tell autograd, as an in-place operation would, so that a graph
  // still holding these tensors refuses to backpropagate through the old values.
  for (const at::Tensor* t : {&p, &m, &u}) {
    torch::autograd::impl::bump_version(*t);
  }
}

}  // namespace

// The C entry point for Rust (models/src/adam.rs): updates `p`, `m` and `u` in place; null on
// success, else the error's message, to be released with free().
extern "C" char* wsc_adam_update(const at::Tensor* p, const at::Tensor* grad, const at::Tensor* m,
                                 const at::Tensor* u, double first_weight, double beta2, double root_scale,
                                 double eps_scaled) {
  try {
    const Coefficients k{static_cast<float>(first_weight), static_cast<float>(beta2),
                         static_cast<float>(root_scale), static_cast<float>(eps_scaled)};
    adam_update(*p, *grad, *m, *u, k);
    return nullptr;
  } catch (const std::exception& e) {
    return strdup(e.what());
  }
}

// The vector path the update takes on this CPU ("avx512", "avx2" or "scalar"), for the line every
// benchmark prints; a static string, not to be freed.
extern "C" const char* wsc_adam_vector_path() {
  switch (vector_path()) {
    case Path::kAvx512:
      return "avx512";
    case Path::kAvx2:
      return "avx2";
    case Path::kScalar:
      break;
  }
  return "scalar";
}
