#include "core/nn/mlp.h"

#include <cmath>

#include <Eigen/QR>

#include "core/nn/check.h"
#include "core/nn/fast_math.h"

namespace scfl::nn {
namespace {

// An out x in matrix with orthonormal rows or columns (whichever are fewer), times `gain`.
Matrix OrthogonalInit(int out, int in, Scalar gain, Rng& rng) {
  const int rows = std::max(out, in);
  const int cols = std::min(out, in);
  Matrix a(rows, cols);
  for (Eigen::Index j = 0; j < a.cols(); ++j) {
    for (Eigen::Index i = 0; i < a.rows(); ++i) a(i, j) = rng.Normal();
  }
  Eigen::HouseholderQR<Matrix> qr(a);
  Matrix q = qr.householderQ() * Matrix::Identity(rows, cols);
  // Fold in the signs of diag(R) so the distribution is uniform over orthogonal matrices.
  const Matrix& r = qr.matrixQR();
  for (int j = 0; j < cols; ++j) {
    if (r(j, j) < 0) q.col(j) = -q.col(j);
  }
  if (out < in) q.transposeInPlace();
  return gain * q;
}

}  // namespace

Mlp::Mlp(const MlpSpec& spec, Rng& rng) : spec_(spec) {
  SCFL_NN_CHECK(spec.input > 0 && spec.output > 0, "Mlp needs positive input and output sizes");
  std::vector<int> dims = {spec.input};
  for (int h : spec.hidden) {
    SCFL_NN_CHECK(h > 0, "Mlp hidden widths must be positive");
    dims.push_back(h);
  }
  dims.push_back(spec.output);
  Eigen::Index offset = 0;
  for (size_t l = 0; l + 1 < dims.size(); ++l) {
    Layer layer;
    layer.in = dims[l];
    layer.out = dims[l + 1];
    layer.w_offset = offset;
    offset += static_cast<Eigen::Index>(layer.out) * layer.in;
    layer.b_offset = offset;
    offset += layer.out;
    layers_.push_back(layer);
  }
  params_ = Vector::Zero(offset);
  for (int l = 0; l < num_layers(); ++l) {
    const bool last = l + 1 == num_layers();
    const Scalar gain = last ? spec.output_gain : std::sqrt(2.0);
    Eigen::Map<Matrix>(params_.data() + layers_[l].w_offset, layers_[l].out, layers_[l].in) =
        OrthogonalInit(layers_[l].out, layers_[l].in, gain, rng);
  }
}

void Mlp::set_params(const Vector& p) {
  SCFL_NN_CHECK(p.size() == params_.size(), "set_params: size != num_params()");
  params_ = p;
}

void Mlp::Activate(Matrix* z) const {
  if (spec_.activation == Activation::kTanh) {
    TanhInPlace(z);
  } else {
    z->array() = z->array().max(Scalar{0});
  }
}

void Mlp::MultiplyActivationDerivative(const Matrix& h, Matrix* delta) const {
  if (spec_.activation == Activation::kTanh) {
    delta->array() *= 1.0 - h.array().square();  // tanh' = 1 - tanh^2
  } else {
    delta->array() *= (h.array() > 0).cast<Scalar>();  // relu' = [z > 0] = [h > 0]
  }
}

Matrix Mlp::Forward(const Matrix& x) const {
  SCFL_NN_CHECK(x.rows() == spec_.input, "Forward: x.rows() != spec().input");
  Matrix in = x;
  Matrix out;
  for (int l = 0; l < num_layers(); ++l) {
    out.noalias() = W(l) * in;
    out.colwise() += b(l);
    if (l + 1 < num_layers()) Activate(&out);
    in.swap(out);
  }
  return in;
}

const Matrix& Mlp::Forward(const Matrix& x, MlpCache* cache) const {
  SCFL_NN_CHECK(cache != nullptr, "Forward: cache is null");
  SCFL_NN_CHECK(x.rows() == spec_.input, "Forward: x.rows() != spec().input");
  cache->a.resize(num_layers() + 1);
  cache->a[0] = x;
  for (int l = 0; l < num_layers(); ++l) {
    Matrix& out = cache->a[l + 1];
    out.noalias() = W(l) * cache->a[l];
    out.colwise() += b(l);
    if (l + 1 < num_layers()) Activate(&out);
  }
  return cache->a.back();
}

void Mlp::Backward(const MlpCache& cache, const Matrix& dy, Vector* grad, Matrix* dx) const {
  SCFL_NN_CHECK(static_cast<int>(cache.a.size()) == num_layers() + 1, "Backward: cache not filled");
  const Eigen::Index batch = cache.a[0].cols();
  SCFL_NN_CHECK(dy.rows() == spec_.output && dy.cols() == batch, "Backward: dy shape");
  SCFL_NN_CHECK(grad != nullptr && grad->size() == num_params(), "Backward: grad size");
  std::vector<Matrix>& d = cache.backward_delta;  // d[l] = dL/dz_l, out_l x batch
  d.resize(num_layers());
  d.back() = dy;
  for (int l = num_layers() - 1; l >= 0; --l) {
    const Layer& layer = layers_[l];
    const Matrix& delta = d[l];
    Eigen::Map<Matrix> dw(grad->data() + layer.w_offset, layer.out, layer.in);
    dw.noalias() += delta * cache.a[l].transpose();
    Eigen::Map<Vector>(grad->data() + layer.b_offset, layer.out) += delta.rowwise().sum();
    if (l > 0) {
      d[l - 1].noalias() = W(l).transpose() * delta;
      MultiplyActivationDerivative(cache.a[l], &d[l - 1]);
    } else if (dx != nullptr) {
      dx->noalias() = W(0).transpose() * delta;
    }
  }
}

void Mlp::BackwardWeighted(const MlpCache& cache, const Matrix& dy, const Matrix& weights,
                           Matrix* grads) const {
  SCFL_NN_CHECK(static_cast<int>(cache.a.size()) == num_layers() + 1,
                "BackwardWeighted: cache not filled");
  const Eigen::Index batch = cache.a[0].cols();
  SCFL_NN_CHECK(dy.rows() == spec_.output && dy.cols() == batch, "BackwardWeighted: dy shape");
  SCFL_NN_CHECK(weights.rows() == batch, "BackwardWeighted: weights.rows() != batch");
  SCFL_NN_CHECK(grads != nullptr, "BackwardWeighted: grads is null");
  const Eigen::Index num_objectives = weights.cols();
  grads->resize(num_params(), num_objectives);  // every entry is written below
  Matrix delta = dy;     // Delta_l = dL/dz_l for the unit-weight upstream dy, out x batch
  Matrix next;
  Matrix scaled_delta;   // Delta_l diag(weights_k)
  Matrix db;
  for (int l = num_layers() - 1; l >= 0; --l) {
    const Layer& layer = layers_[l];
    const Matrix& x = cache.a[l];  // X_{l-1}
    // Scaling the contiguous columns of Delta_l and letting the GEMM read X^T transposed measured
    // faster than scaling rows of X^T or one concatenated (out x K*in) GEMM (bench/ppo_bench.cc).
    for (Eigen::Index k = 0; k < num_objectives; ++k) {
      scaled_delta.noalias() = delta * weights.col(k).asDiagonal();
      Eigen::Map<Matrix> dw(grads->col(k).data() + layer.w_offset, layer.out, layer.in);
      dw.noalias() = scaled_delta * x.transpose();
    }
    db.noalias() = delta * weights;  // bias gradients of all K objectives, out x K
    for (Eigen::Index k = 0; k < num_objectives; ++k) {
      Eigen::Map<Vector>(grads->col(k).data() + layer.b_offset, layer.out) = db.col(k);
    }
    if (l > 0) {
      next.noalias() = W(l).transpose() * delta;
      MultiplyActivationDerivative(x, &next);
      delta.swap(next);
    }
  }
}

void Mlp::BackwardDeltas(const Matrix& dy, MlpCache* cache) const {
  SCFL_NN_CHECK(cache != nullptr && static_cast<int>(cache->a.size()) == num_layers() + 1,
                "BackwardDeltas: cache not filled");
  const Eigen::Index batch = cache->a[0].cols();
  SCFL_NN_CHECK(dy.rows() == spec_.output && dy.cols() == batch, "BackwardDeltas: dy shape");
  cache->delta.resize(num_layers());
  cache->delta.back() = dy;
  for (int l = num_layers() - 1; l > 0; --l) {
    Matrix& prev = cache->delta[l - 1];
    prev.noalias() = W(l).transpose() * cache->delta[l];
    MultiplyActivationDerivative(cache->a[l], &prev);
  }
}

void Mlp::PerSampleGradientGram(MlpCache* cache, Matrix* gram) const {
  SCFL_NN_CHECK(cache != nullptr && static_cast<int>(cache->delta.size()) == num_layers() &&
                    static_cast<int>(cache->a.size()) == num_layers() + 1,
                "PerSampleGradientGram: BackwardDeltas not called");
  SCFL_NN_CHECK(gram != nullptr, "PerSampleGradientGram: gram is null");
  const Eigen::Index batch = cache->a[0].cols();
  gram->setZero(batch, batch);
  for (int l = 0; l < num_layers(); ++l) {
    // (X^T X + 1) .* (Delta^T Delta), X = the layer's input, Delta = dL/dz_l.
    cache->scratch_x.noalias() = cache->a[l].transpose() * cache->a[l];
    cache->scratch_d.noalias() = cache->delta[l].transpose() * cache->delta[l];
    gram->array() += (cache->scratch_x.array() + Scalar{1}) * cache->scratch_d.array();
  }
}

}  // namespace scfl::nn
