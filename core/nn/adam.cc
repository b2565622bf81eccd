#include "core/nn/adam.h"

#include <cmath>

#include "absl/strings/str_format.h"
#include "core/nn/check.h"
#include "core/nn/fast_math.h"

namespace scfl::nn {

Adam::Adam(Eigen::Index n, AdamOptions options)
    : options_(options), m_(Vector::Zero(n)), v_(Vector::Zero(n)) {}

Adam::StepScalars Adam::AdvanceMoments(const Vector& grad) {
  ++t_;
  // The step's scalars in double: in float32, 1 - beta2^t loses digits to cancellation.
  const double b1 = options_.beta1;
  const double b2 = options_.beta2;
  const double c1 = 1.0 - std::pow(b1, static_cast<double>(t_));  // bias corrections
  const double c2 = 1.0 - std::pow(b2, static_cast<double>(t_));
  // In place (each entry reads only its own old value), so nothing is allocated.
  m_.array() = static_cast<Scalar>(b1) * m_.array() + static_cast<Scalar>(1.0 - b1) * grad.array();
  v_.array() = static_cast<Scalar>(b2) * v_.array() +
               static_cast<Scalar>(1.0 - b2) * grad.array().square();
  // -lr m_hat / (sqrt(v_hat) + eps) with m_hat = m / c1, sqrt(v_hat) = sqrt(v) / sqrt(c2).
  return {static_cast<Scalar>(-options_.lr / c1), static_cast<Scalar>(1.0 / std::sqrt(c2)),
          static_cast<Scalar>(options_.eps)};
}

Vector Adam::Step(const Vector& grad) {
  Vector dtheta;
  Step(grad, &dtheta);
  return dtheta;
}

void Adam::Step(const Vector& grad, Vector* dtheta) {
  SCFL_NN_CHECK(grad.size() == m_.size(), "Adam::Step: grad.size() != size()");
  const ScopedFlushSubnormals flush;  // see the class comment in adam.h
  const StepScalars k = AdvanceMoments(grad);
  *dtheta = (k.scale * m_.array() / (v_.array().sqrt() * k.inv_sqrt_c2 + k.eps)).matrix();
}

void Adam::StepInPlace(const Vector& grad, Eigen::Ref<Vector> theta) {
  SCFL_NN_CHECK(grad.size() == m_.size() && theta.size() == m_.size(),
                "Adam::StepInPlace: grad.size() or theta.size() != size()");
  const ScopedFlushSubnormals flush;  // see the class comment in adam.h
  const StepScalars k = AdvanceMoments(grad);
  theta.array() += k.scale * m_.array() / (v_.array().sqrt() * k.inv_sqrt_c2 + k.eps);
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
