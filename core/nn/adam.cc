#include "core/nn/adam.h"

#include <cmath>

#include "absl/strings/str_format.h"
#include "core/nn/check.h"

namespace scfl::nn {

Adam::Adam(Eigen::Index n, AdamOptions options)
    : options_(options), m_(Vector::Zero(n)), v_(Vector::Zero(n)) {}

Vector Adam::Step(const Vector& grad) {
  SCFL_NN_CHECK(grad.size() == m_.size(), "Adam::Step: grad.size() != size()");
  ++t_;
  const Scalar b1 = options_.beta1;
  const Scalar b2 = options_.beta2;
  m_ = b1 * m_ + (1.0 - b1) * grad;
  v_ = b2 * v_ + (1.0 - b2) * grad.cwiseAbs2();
  const Scalar c1 = 1.0 - std::pow(b1, static_cast<Scalar>(t_));  // bias corrections
  const Scalar c2 = 1.0 - std::pow(b2, static_cast<Scalar>(t_));
  return (-options_.lr * (m_.array() / c1) / ((v_.array() / c2).sqrt() + options_.eps)).matrix();
}

absl::Status Adam::Restore(const Vector& m, const Vector& v, int64_t t) {
  if (m.size() != m_.size() || v.size() != v_.size()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "Adam::Restore: moment sizes %d/%d, expected %d", m.size(), v.size(), m_.size()));
  }
  if (t < 0) return absl::InvalidArgumentError("Adam::Restore: negative step count t");
  if ((v.array() < 0).any() || !v.allFinite() || !m.allFinite()) {
    return absl::InvalidArgumentError("Adam::Restore: moments must be finite and v >= 0");
  }
  m_ = m;
  v_ = v;
  t_ = t;
  return absl::OkStatus();
}

}  // namespace scfl::nn
