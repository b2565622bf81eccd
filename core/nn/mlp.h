// A fully connected network over one flat parameter vector: the actor pi_theta (obs -> 128 -> 128 -> 7
// logits) and the multi-head critic V_phi (state -> 128 -> 128 -> K values) of SPEC section 8.
//
// Parameter layout (what params() returns): layer by layer, for l = 1..L, the weight matrix W_l
// (out_l x in_l, column-major) followed by its bias b_l (out_l). Layers are Eigen::Map views into this
// one vector, so the federation can add, project and average whole models as plain vectors and
// Forward/Backward never copy weights.
//
// Initialisation (seeded from the Rng given, nothing else): orthogonal weights (the Q factor of a
// Gaussian matrix with the signs of diag(R) folded in, as torch.nn.init.orthogonal_) scaled by
// sqrt(2) for the hidden layers and by spec.output_gain for the last layer; zero biases.
//
// Thread safety: const methods may be called concurrently; a MlpCache belongs to one caller.
#ifndef SCFL_CORE_NN_MLP_H_
#define SCFL_CORE_NN_MLP_H_

#include <vector>

#include "core/common/random.h"
#include "core/nn/types.h"

namespace scfl::nn {

enum class Activation { kTanh, kRelu };

struct MlpSpec {
  int input = 0;                           // input features
  std::vector<int> hidden = {128, 128};    // hidden layer widths (may be empty: a linear model)
  int output = 0;                          // outputs (logits or value heads)
  Activation activation = Activation::kTanh;  // of every hidden layer; the output layer is linear
  Scalar output_gain = 1.0;                // init scale of the last layer (0.01 for policy logits)
};

// Activations kept by Forward for Backward. a[0] is the input, a[l] the output of layer l
// (after the activation for hidden layers; the linear output for the last). Reusing one cache across
// calls with the same batch size allocates nothing.
struct MlpCache {
  std::vector<Matrix> a;
  // delta[l] = dL/dz_l (out_l x batch), the gradient at layer l's pre-activation, written by
  // BackwardDeltas; scratch holds temporaries of PerSampleGradientGram. Reused across calls.
  std::vector<Matrix> delta;
  Matrix scratch_x, scratch_d;
  // Backward's per-layer dL/dz_l, scratch of the call in progress (mutable: Backward reads the
  // cache as const), kept so that a backward pass allocates nothing.
  mutable std::vector<Matrix> backward_delta;
};

class Mlp {
 public:
  // REQUIRES: spec.input > 0, spec.output > 0, every hidden width > 0.
  Mlp(const MlpSpec& spec, Rng& rng);

  const MlpSpec& spec() const { return spec_; }
  int num_layers() const { return static_cast<int>(layers_.size()); }
  // Total parameter count: sum over layers of out * in + out.
  Eigen::Index num_params() const { return params_.size(); }
  // The flat parameter vector (layout in the file comment).
  const Vector& params() const { return params_; }
  // REQUIRES: p.size() == num_params().
  void set_params(const Vector& p);
  // The flat parameters to change in place (its size is fixed): an optimiser's in-place step.
  Eigen::Ref<Vector> mutable_params() { return params_; }

  // Returns the outputs (output x batch). REQUIRES: x.rows() == spec().input.
  Matrix Forward(const Matrix& x) const;
  // Same, keeping the activations in *cache for Backward; returns the outputs held in the cache
  // (valid until its next use). No allocation once the cache has seen this batch size.
  // REQUIRES: cache != nullptr.
  const Matrix& Forward(const Matrix& x, MlpCache* cache) const;

  // Accumulates (+=) dL/dtheta into *grad (flat, layout of params()) given dy = dL/dy
  // (output x batch) at the activations in `cache`; writes dL/dx into *dx when dx != nullptr.
  // REQUIRES: cache filled by Forward of this network, dy is output x batch,
  // grad->size() == num_params().
  void Backward(const MlpCache& cache, const Matrix& dy, Vector* grad, Matrix* dx = nullptr) const;

  // Objective-wise backward: writes (=, not +=) into grads->col(k), for every column k of `weights`
  // (batch x K), the parameter gradient for the upstream dy * diag(weights.col(k)), i.e. the gradient
  // of sum_b weights(b, k) * <dy_b, y_b>; *grads is resized to num_params() x K. Backprop is linear in
  // the upstream gradient and per-sample, so dy is propagated through the layers ONCE and each
  // layer's K weight gradients are (Delta_l diag(weights_k)) X_{l-1}^T: one GEMM per objective per
  // layer instead of K backward passes.
  // REQUIRES: cache filled by Forward, dy is output x batch, weights.rows() == batch,
  // grads != nullptr.
  void BackwardWeighted(const MlpCache& cache, const Matrix& dy, const Matrix& weights,
                        Matrix* grads) const;

  // Propagates dy = dL/dy (output x batch) through the layers WITHOUT forming parameter gradients:
  // fills cache->delta[l] = dL/dz_l for every layer l (delta.back() = dy).
  // REQUIRES: cache filled by Forward of this network, dy is output x batch.
  void BackwardDeltas(const Matrix& dy, MlpCache* cache) const;

  // Writes into *gram (batch x batch) the Gram matrix of the PER-SAMPLE parameter gradients of the
  // upstream given to the last BackwardDeltas: gram(b, c) = <dtheta_b, dtheta_c>, dtheta_b the
  // gradient of <dy_b, y_b>. Layer l contributes the weight gradient delta_b x_b^T and the bias
  // gradient delta_b, so <dtheta_b, dtheta_c> = sum_l (delta_b . delta_c)(x_b . x_c + 1), the
  // per-example gradient identity (Goodfellow, arXiv:1510.01799): O(batch^2 sum_l (in_l + out_l))
  // and no P-vector. For per-sample weights W (batch x K), the K weighted gradients
  // g_k = sum_b W(b, k) dtheta_b then have g_k . g_j = (W^T gram W)(k, j).
  // REQUIRES: BackwardDeltas called on *cache after its Forward, gram != nullptr.
  void PerSampleGradientGram(MlpCache* cache, Matrix* gram) const;

 private:
  struct Layer {
    int in = 0;
    int out = 0;
    Eigen::Index w_offset = 0;  // W_l starts here in params_
    Eigen::Index b_offset = 0;  // b_l starts here in params_
  };

  Eigen::Map<const Matrix> W(int l) const {
    return Eigen::Map<const Matrix>(params_.data() + layers_[l].w_offset, layers_[l].out,
                                    layers_[l].in);
  }
  Eigen::Map<const Vector> b(int l) const {
    return Eigen::Map<const Vector>(params_.data() + layers_[l].b_offset, layers_[l].out);
  }
  // Applies the hidden activation in place.
  void Activate(Matrix* z) const;
  // delta <- delta .* act'(h), h the activation output of a hidden layer.
  void MultiplyActivationDerivative(const Matrix& h, Matrix* delta) const;

  MlpSpec spec_;
  std::vector<Layer> layers_;
  Vector params_;
};

}  // namespace scfl::nn

#endif  // SCFL_CORE_NN_MLP_H_
