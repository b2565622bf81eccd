#include "core/nn/categorical.h"

#include <cmath>

#include "core/nn/check.h"

namespace scfl::nn {
namespace {

void CheckActions(const Matrix& logits, const std::vector<int>& actions) {
  SCFL_NN_CHECK(static_cast<Eigen::Index>(actions.size()) == logits.cols(),
                "actions.size() != logits.cols()");
  for (int a : actions) {
    SCFL_NN_CHECK(a >= 0 && a < logits.rows(), "action out of range");
  }
}

}  // namespace

Matrix LogSoftmax(const Matrix& logits) {
  SCFL_NN_CHECK(logits.rows() > 0, "LogSoftmax: no actions");
  Matrix out(logits.rows(), logits.cols());
  for (Eigen::Index b = 0; b < logits.cols(); ++b) {
    // (z - max) - log sum exp(z - max): the shift is exact for the largest logits, so large or
    // tiny logits lose no precision.
    const Scalar m = logits.col(b).maxCoeff();
    out.col(b).array() = logits.col(b).array() - m;
    out.col(b).array() -= std::log(out.col(b).array().exp().sum());
  }
  return out;
}

Vector LogProb(const Matrix& logits, const std::vector<int>& actions) {
  CheckActions(logits, actions);
  const Matrix log_p = LogSoftmax(logits);
  Vector out(logits.cols());
  for (Eigen::Index b = 0; b < logits.cols(); ++b) out(b) = log_p(actions[b], b);
  return out;
}

Vector Entropy(const Matrix& logits) {
  const Matrix log_p = LogSoftmax(logits);
  Vector out(logits.cols());
  for (Eigen::Index b = 0; b < logits.cols(); ++b) {
    Scalar h = 0;
    for (Eigen::Index a = 0; a < logits.rows(); ++a) {
      const Scalar p = std::exp(log_p(a, b));
      if (p > 0) h -= p * log_p(a, b);
    }
    out(b) = h;
  }
  return out;
}

Matrix DLogProbDLogits(const Matrix& logits, const std::vector<int>& actions) {
  CheckActions(logits, actions);
  Matrix out = -LogSoftmax(logits).array().exp().matrix();
  for (Eigen::Index b = 0; b < logits.cols(); ++b) out(actions[b], b) += 1.0;
  return out;
}

Matrix DEntropyDLogits(const Matrix& logits) {
  const Matrix log_p = LogSoftmax(logits);
  const Vector h = Entropy(logits);
  Matrix out(logits.rows(), logits.cols());
  for (Eigen::Index b = 0; b < logits.cols(); ++b) {
    for (Eigen::Index a = 0; a < logits.rows(); ++a) {
      const Scalar p = std::exp(log_p(a, b));
      out(a, b) = p > 0 ? -p * (log_p(a, b) + h(b)) : 0.0;
    }
  }
  return out;
}

int Sample(const Eigen::Ref<const Vector>& logits, Rng& rng) {
  SCFL_NN_CHECK(logits.size() > 0, "Sample: no actions");
  const Scalar m = logits.maxCoeff();
  const Vector p = (logits.array() - m).exp().matrix();
  const Scalar u = rng.Uniform() * p.sum();
  Scalar cumulative = 0;
  int last_positive = 0;
  for (Eigen::Index a = 0; a < p.size(); ++a) {
    if (p(a) <= 0) continue;
    cumulative += p(a);
    last_positive = static_cast<int>(a);
    if (u < cumulative) return last_positive;
  }
  return last_positive;  // u rounded up to the total
}

int Greedy(const Eigen::Ref<const Vector>& logits) {
  SCFL_NN_CHECK(logits.size() > 0, "Greedy: no actions");
  Eigen::Index best = 0;
  for (Eigen::Index a = 1; a < logits.size(); ++a) {
    if (logits(a) > logits(best)) best = a;
  }
  return static_cast<int>(best);
}

}  // namespace scfl::nn
