// A spectrally normalised weight, W / sigma, as one autograd function (models/src/spectral_norm.rs says
// what it saves). sigma = u . (M v) for the weight's matrix M (out x rest) and vectors u, v that one
// power iteration refines in training; the gradient flows through W in the numerator and in sigma:
//
//   dL/dW = (G - (sum(G * W) / sigma) u v^T) / sigma,   G = dL/d(W / sigma),
//
// which is two kernels (a dot product and one rank-one update), where autograd's graph of the same
// formula runs the division's, the matrix-vector products', the dot product's and the casts' backward
// nodes, each a pass over the weight.

#include <ATen/ATen.h>
#include <torch/csrc/autograd/custom_function.h>

#include <cstring>

namespace {

using torch::autograd::AutogradContext;
using torch::autograd::tensor_list;

constexpr double kEps = 1e-12;

at::Tensor l2_normalised(const at::Tensor& x) { return x / (x.norm() + kEps); }

struct SpectralNormalised : public torch::autograd::Function<SpectralNormalised> {
  // `u` and `v` are the stored vectors: updated in place in training, read otherwise. The graph holds
  // this call's own vectors, never the stored ones, which the next training forward changes.
  static at::Tensor forward(AutogradContext* ctx, const at::Tensor& weight, const at::Tensor& u,
                            const at::Tensor& v, bool train, at::ScalarType dtype, bool channels_last) {
    TORCH_CHECK(weight.scalar_type() == at::kFloat && weight.is_contiguous(),
                "spectral_normalised takes a contiguous fp32 weight");
    const at::Tensor matrix = weight.view({weight.size(0), -1});
    at::Tensor u_now, v_now;
    if (train) {
      v_now = l2_normalised(at::mv(matrix.t(), u));
      u_now = l2_normalised(at::mv(matrix, v_now));
      v.copy_(v_now);
      u.copy_(u_now);
    } else {
      u_now = u.clone();
      v_now = v.clone();
    }
    const at::Tensor sigma = at::dot(u_now, at::mv(matrix, v_now));
    const auto format = channels_last && weight.dim() == 4 ? at::MemoryFormat::ChannelsLast
                                                           : at::MemoryFormat::Contiguous;
    // One pass: the division writes straight into the cast, laid-out result.
    at::Tensor out = at::empty(weight.sizes(), weight.options().dtype(dtype).memory_format(format));
    at::div_out(out, weight, sigma);
    ctx->save_for_backward({weight, u_now, v_now, sigma});
    return out;
  }

  static tensor_list backward(AutogradContext* ctx, tensor_list grads) {
    const auto saved = ctx->get_saved_variables();
    const at::Tensor& weight = saved[0];
    const at::Tensor& u = saved[1];
    const at::Tensor& v = saved[2];
    const double sigma = saved[3].item<double>();
    const at::Tensor g = grads[0].to(at::kFloat, false, false, at::MemoryFormat::Contiguous);
    const double along = at::dot(g.view(-1), weight.view(-1)).item<double>() / sigma;
    const at::Tensor grad = at::addr(g.view({weight.size(0), -1}), u, v, 1.0 / sigma, -along / sigma);
    return {grad.view(weight.sizes()), at::Tensor(), at::Tensor(), at::Tensor(), at::Tensor(), at::Tensor()};
  }
};

}  // namespace

// The C entry point for Rust (models/src/spectral_norm.rs), with the conventions of wsc_conv_leaky:
// tch's tensor handles in, a new handle in `*out`, null or a message to free() returned.
extern "C" char* wsc_spectral_normalised(const at::Tensor* weight, const at::Tensor* u, const at::Tensor* v,
                                         bool train, bool bf16, bool channels_last, at::Tensor** out) {
  try {
    const auto dtype = bf16 ? at::kBFloat16 : at::kFloat;
    *out = new at::Tensor(SpectralNormalised::apply(*weight, *u, *v, train, dtype, channels_last));
    return nullptr;
  } catch (const std::exception& e) {
    return strdup(e.what());
  }
}
