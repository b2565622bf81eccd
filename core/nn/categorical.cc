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
  Matrix out, scratch;
  LogSoftmax(logits, &out, &scratch);
  return out;
}

void LogSoftmax(const Matrix& logits, Matrix* out, Matrix* scratch) {
  SCFL_NN_CHECK(logits.rows() > 0, "LogSoftmax: no actions");
  // (z - max) - log sum exp(z - max): the shift is exact for the largest logits, so large or tiny
  // logits lose no precision. Whole-matrix array ops so exp/log vectorise; the column reductions
  // go to *scratch (a broadcast of an expression would be evaluated into a new temporary).
  scratch->noalias() = logits.colwise().maxCoeff();
  *out = logits.rowwise() - scratch->row(0);
  scratch->noalias() = out->array().exp().colwise().sum().log().matrix();
  out->array().rowwise() -= scratch->array().row(0);
}

Vector LogProb(const Matrix& logits, const std::vector<int>& actions) {
  CheckActions(logits, actions);
  const Matrix log_p = LogSoftmax(logits);
  Vector out(logits.cols());
  for (Eigen::Index b = 0; b < logits.cols(); ++b) out(b) = log_p(actions[b], b);
  return out;
}

void EntropyFromLogSoftmax(const Matrix& log_p, Vector* h) {
  // H_b = -sum_a p_a log p_a, with 0 log 0 = 0.
  const auto p = log_p.array().exp();
  *h = -(p > 0).select(p * log_p.array(), 0.0).colwise().sum().transpose();
}

Vector Entropy(const Matrix& logits) {
  Vector h;
  EntropyFromLogSoftmax(LogSoftmax(logits), &h);
  return h;
}

Matrix DLogProbDLogits(const Matrix& logits, const std::vector<int>& actions) {
  CheckActions(logits, actions);
  Matrix out = -LogSoftmax(logits).array().exp().matrix();
  for (Eigen::Index b = 0; b < logits.cols(); ++b) out(actions[b], b) += 1.0;
  return out;
}

Matrix DEntropyDLogits(const Matrix& logits) {
  const Matrix log_p = LogSoftmax(logits);
  Vector h;
  EntropyFromLogSoftmax(log_p, &h);
  Matrix out;
  DEntropyDLogitsFromLogSoftmax(log_p, h, &out);
  return out;
}

void DEntropyDLogitsFromLogSoftmax(const Matrix& log_p, const Vector& h, Matrix* out) {
  const auto p = log_p.array().exp();
  *out = (p > 0).select(-p * (log_p.array().rowwise() + h.transpose().array()), 0.0).matrix();
}

int Sample(const Eigen::Ref<const Vector>& logits, Rng& rng) {
  Vector p;
  return Sample(logits, rng, &p);
}

int Sample(const Eigen::Ref<const Vector>& logits, Rng& rng, Vector* p_out) {
  SCFL_NN_CHECK(logits.size() > 0, "Sample: no actions");
  const Scalar m = logits.maxCoeff();
  Vector& p = *p_out;
  p = (logits.array() - m).exp().matrix();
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
