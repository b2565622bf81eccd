#include "core/nn/mlp.h"

#include <cmath>
#include <tuple>

#include <gtest/gtest.h>

#include "tests/unit/nn/gradient_check.h"

namespace scfl::nn {
namespace {

using testing::FiniteDifference;
using testing::Flatten;
using testing::MaxElementError;
using testing::RelativeError;
using testing::Unflatten;

Matrix RandomMatrix(Eigen::Index rows, Eigen::Index cols, Rng& rng, Scalar scale = 1.0) {
  Matrix m(rows, cols);
  for (Eigen::Index j = 0; j < cols; ++j)
    for (Eigen::Index i = 0; i < rows; ++i) m(i, j) = scale * rng.Normal();
  return m;
}

TEST(MlpTest, NumParamsCountsWeightsAndBiases) {
  Rng rng(1);
  Mlp mlp({.input = 3, .hidden = {5, 4}, .output = 2}, rng);
  EXPECT_EQ(mlp.num_params(), 3 * 5 + 5 + 5 * 4 + 4 + 4 * 2 + 2);
  EXPECT_EQ(mlp.num_layers(), 3);
  EXPECT_EQ(mlp.params().size(), mlp.num_params());
}

TEST(MlpTest, ParamLayoutIsWeightsThenBiasLayerByLayer) {
  Rng rng(2);
  Mlp mlp({.input = 2, .hidden = {3}, .output = 2, .activation = Activation::kTanh}, rng);
  Vector p(mlp.num_params());
  for (Eigen::Index i = 0; i < p.size(); ++i) p(i) = 0.1 * static_cast<Scalar>(i) - 0.7;
  mlp.set_params(p);
  const Matrix w1 = Eigen::Map<const Matrix>(p.data(), 3, 2);
  const Vector b1 = p.segment(6, 3);
  const Matrix w2 = Eigen::Map<const Matrix>(p.data() + 9, 2, 3);
  const Vector b2 = p.segment(15, 2);
  ASSERT_EQ(p.size(), 17);
  Matrix x(2, 2);
  x << 0.3, -1.0, 0.8, 0.5;
  const Matrix h = ((w1 * x).colwise() + b1).array().tanh().matrix();
  const Matrix expected = (w2 * h).colwise() + b2;
  EXPECT_LT((mlp.Forward(x) - expected).norm(), testing::Tol(1e-14, 1e-6));
}

TEST(MlpTest, InitIsOrthogonalWithGainsAndZeroBias) {
  Rng rng(3);
  const Scalar gain = 0.01;
  Mlp mlp({.input = 6, .hidden = {8, 8}, .output = 3, .output_gain = gain}, rng);
  const Vector& p = mlp.params();
  const Matrix w1 = Eigen::Map<const Matrix>(p.data(), 8, 6);         // out > in: W^T W = 2 I
  const Matrix w2 = Eigen::Map<const Matrix>(p.data() + 56, 8, 8);    // square
  const Matrix w3 = Eigen::Map<const Matrix>(p.data() + 56 + 72, 3, 8);  // out < in: W W^T = g^2 I
  // float32: the orthogonal factor is rounded entry by entry (relative eps = 6e-8), so W^T W is
  // off by ~eps x gain^2 x sqrt(n) per entry: ~1e-6 in norm for gain^2 = 2, ~1e-10 for gain 0.01.
  EXPECT_LT((w1.transpose() * w1 - 2.0 * Matrix::Identity(6, 6)).norm(), testing::Tol(1e-12, 5e-6));
  EXPECT_LT((w2.transpose() * w2 - 2.0 * Matrix::Identity(8, 8)).norm(), testing::Tol(1e-12, 5e-6));
  EXPECT_LT((w3 * w3.transpose() - gain * gain * Matrix::Identity(3, 3)).norm(),
            testing::Tol(1e-14, 2e-10));
  EXPECT_EQ(p.segment(48, 8).squaredNorm(), 0.0);
  EXPECT_EQ(p.segment(56 + 64, 8).squaredNorm(), 0.0);
  EXPECT_EQ(p.tail(3).squaredNorm(), 0.0);
}

TEST(MlpTest, InitIsDeterministicPerSeed) {
  Rng a(7), b(7), c(8);
  const MlpSpec spec{.input = 4, .hidden = {6}, .output = 2};
  Mlp ma(spec, a), mb(spec, b), mc(spec, c);
  EXPECT_EQ(ma.params(), mb.params());
  EXPECT_GT((ma.params() - mc.params()).norm(), 0.1);
}

TEST(MlpTest, ForwardWithAndWithoutCacheAgree) {
  Rng rng(4);
  Mlp mlp({.input = 5, .hidden = {7, 6}, .output = 3}, rng);
  const Matrix x = RandomMatrix(5, 9, rng);
  MlpCache cache;
  const Matrix y1 = mlp.Forward(x, &cache);
  EXPECT_EQ(y1, mlp.Forward(x));
  ASSERT_EQ(cache.a.size(), 4u);
  EXPECT_EQ(cache.a[0], x);
  EXPECT_EQ(cache.a[3], y1);
  // Reusing the cache with another batch gives the same result as a fresh one.
  const Matrix x2 = RandomMatrix(5, 4, rng);
  EXPECT_EQ(mlp.Forward(x2, &cache), mlp.Forward(x2));
}

// (activation, hidden widths) for the finite-difference checks.
class MlpGradientTest
    : public ::testing::TestWithParam<std::tuple<Activation, std::vector<int>>> {};

TEST_P(MlpGradientTest, BackwardMatchesFiniteDifferences) {
  const auto& [activation, hidden] = GetParam();
  Rng rng(11);
  const int input = 4, output = 3, batch = 5;
  Mlp mlp({.input = input, .hidden = hidden, .output = output, .activation = activation,
           .output_gain = 1.0},
          rng);
  // Non-zero biases so every layer's bias gradient is exercised away from the init point.
  Vector p = mlp.params();
  for (Eigen::Index i = 0; i < p.size(); ++i) p(i) += 0.1 * rng.Normal();
  mlp.set_params(p);
  const Matrix x = RandomMatrix(input, batch, rng);
  const Matrix r = RandomMatrix(output, batch, rng);  // L = sum(r .* y), so dL/dy = r

  MlpCache cache;
  mlp.Forward(x, &cache);
  Vector grad = Vector::Zero(mlp.num_params());
  Matrix dx;
  mlp.Backward(cache, r, &grad, &dx);

  Mlp probe = mlp;
  auto loss_of_params = [&](const Vector& theta) {
    probe.set_params(theta);
    return (r.array() * probe.Forward(x).array()).sum();
  };
  const Vector fd = FiniteDifference(loss_of_params, p);
  // float32 (h = kFdStep = 3e-3): the difference quotient is good to ~eps |f| / h ~ 1e-4 of the
  // gradient's scale, so 1e-3 norm-wise and 2e-2 per entry above 5 % of the largest entry. ReLU's
  // kinks lie within h of some pre-activations, where the quotient is off in the entries involved:
  // norm-wise 3e-2 and no entry check for it in float32 (the double build checks every entry of
  // both activations at h = 1e-5).
  const bool relu = activation == Activation::kRelu;
  const double norm_tol = testing::Tol(1e-6, relu ? 3e-2 : 1e-3);
  EXPECT_LT(RelativeError(grad, fd), norm_tol);
  if (!(testing::kFloat32 && relu)) {
    const Scalar floor = testing::kFloat32 ? 0.05 * grad.cwiseAbs().maxCoeff() : 1e-6;
    EXPECT_LT(MaxElementError(grad, fd, floor), testing::Tol(1e-5, 2e-2));
  }

  auto loss_of_input = [&](const Vector& xv) {
    return (r.array() * mlp.Forward(Unflatten(xv, input, batch)).array()).sum();
  };
  const Vector fd_x = FiniteDifference(loss_of_input, Flatten(x));
  EXPECT_LT(RelativeError(Flatten(dx), fd_x), norm_tol);
}

INSTANTIATE_TEST_SUITE_P(
    Shapes, MlpGradientTest,
    ::testing::Values(std::make_tuple(Activation::kTanh, std::vector<int>{}),
                      std::make_tuple(Activation::kTanh, std::vector<int>{6}),
                      std::make_tuple(Activation::kTanh, std::vector<int>{8, 5}),
                      std::make_tuple(Activation::kTanh, std::vector<int>{3, 9, 4}),
                      std::make_tuple(Activation::kRelu, std::vector<int>{6}),
                      std::make_tuple(Activation::kRelu, std::vector<int>{8, 5}),
                      std::make_tuple(Activation::kRelu, std::vector<int>{3, 9, 4})));

TEST(MlpTest, BackwardAccumulates) {
  Rng rng(5);
  Mlp mlp({.input = 3, .hidden = {4}, .output = 2}, rng);
  const Matrix x = RandomMatrix(3, 6, rng);
  const Matrix dy = RandomMatrix(2, 6, rng);
  MlpCache cache;
  mlp.Forward(x, &cache);
  Vector fresh = Vector::Zero(mlp.num_params());
  mlp.Backward(cache, dy, &fresh);
  Vector acc = Vector::Ones(mlp.num_params());
  mlp.Backward(cache, dy, &acc);
  // float32: adding to 1 rounds each O(1) entry (eps 6e-8; 26 parameters -> ~3e-7 in norm).
  EXPECT_LT((acc - Vector::Ones(mlp.num_params()) - fresh).norm(), testing::Tol(1e-13, 1e-6));
}

TEST(MlpTest, BackwardWeightedEqualsOneBackwardPerColumn) {
  for (Activation act : {Activation::kTanh, Activation::kRelu}) {
    Rng rng(6);
    Mlp mlp({.input = 5, .hidden = {7, 6}, .output = 4, .activation = act}, rng);
    const int batch = 8, k_count = 3;
    const Matrix x = RandomMatrix(5, batch, rng);
    const Matrix dy = RandomMatrix(4, batch, rng);
    const Matrix w = RandomMatrix(batch, k_count, rng);
    MlpCache cache;
    mlp.Forward(x, &cache);
    Matrix grads = Matrix::Constant(3, 1, 0.5);  // overwritten and resized
    mlp.BackwardWeighted(cache, dy, w, &grads);
    ASSERT_EQ(grads.rows(), mlp.num_params());
    ASSERT_EQ(grads.cols(), k_count);
    for (int k = 0; k < k_count; ++k) {
      Vector expected = Vector::Zero(mlp.num_params());
      mlp.Backward(cache, dy * w.col(k).asDiagonal(), &expected);
      // float32: the same sums in another order (one GEMM vs one per column), ~10 eps.
      EXPECT_LT(RelativeError(grads.col(k), expected), testing::Tol(1e-13, 1e-6)) << "objective " << k;
    }
  }
}

TEST(MlpTest, PerSampleGradientGramIsTheGramMatrixOfPerSampleGradients) {
  // Reference: the per-sample gradients formed one by one (one Backward per sample, the upstream
  // of the other samples zeroed), then their dot products.
  for (Activation act : {Activation::kTanh, Activation::kRelu}) {
    Rng rng(7);
    Mlp mlp({.input = 5, .hidden = {7, 6}, .output = 4, .activation = act}, rng);
    const int batch = 9;
    const Matrix x = RandomMatrix(5, batch, rng);
    const Matrix dy = RandomMatrix(4, batch, rng);
    MlpCache cache;
    mlp.Forward(x, &cache);
    Matrix per_sample(mlp.num_params(), batch);
    for (int b = 0; b < batch; ++b) {
      Matrix dy_b = Matrix::Zero(4, batch);
      dy_b.col(b) = dy.col(b);
      Vector g = Vector::Zero(mlp.num_params());
      mlp.Backward(cache, dy_b, &g);
      per_sample.col(b) = g;
    }
    const Matrix expected = per_sample.transpose() * per_sample;
    mlp.BackwardDeltas(dy, &cache);
    ASSERT_EQ(cache.delta.size(), 3u);
    EXPECT_EQ(cache.delta.back(), dy);
    Matrix gram;
    mlp.PerSampleGradientGram(&cache, &gram);
    ASSERT_EQ(gram.rows(), batch);
    ASSERT_EQ(gram.cols(), batch);
    // float32: dot products of ~150 terms formed in another order: ~sqrt(150) eps ~ 1e-6.
    const double gram_tol = testing::Tol(1e-13, 5e-6);
    EXPECT_LT((gram - expected).cwiseAbs().maxCoeff() / expected.cwiseAbs().maxCoeff(), gram_tol);
    // The weighted form: W^T gram W = the Gram matrix of BackwardWeighted's K columns.
    const Matrix w = RandomMatrix(batch, 3, rng);
    Matrix grads;
    mlp.BackwardWeighted(cache, dy, w, &grads);
    const Matrix weighted = grads.transpose() * grads;
    EXPECT_LT((w.transpose() * gram * w - weighted).cwiseAbs().maxCoeff() /
                  weighted.cwiseAbs().maxCoeff(),
              gram_tol);
  }
}

}  // namespace
}  // namespace scfl::nn
