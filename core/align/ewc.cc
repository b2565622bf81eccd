#include "core/align/ewc.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_format.h"
#include "core/nn/serialize.h"

namespace scfl::align {
namespace {

constexpr std::string_view kEwcTag = "scfl.align.Ewc.v1";

}  // namespace

DiagonalFisher::DiagonalFisher(Eigen::Index num_params)
    : sum_sq_(Vector::Zero(std::max<Eigen::Index>(0, num_params))) {}

DiagonalFisher DiagonalFisher::FromSums(Vector sum_sq, int64_t count) {
  DiagonalFisher f(0);
  f.sum_sq_ = std::move(sum_sq);
  f.count_ = std::max<int64_t>(0, count);
  return f;
}

absl::Status DiagonalFisher::AddSample(const Vector& grad) {
  if (grad.size() != num_params()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "DiagonalFisher: gradient has %d entries, expected %d", grad.size(), num_params()));
  }
  if (!grad.allFinite()) {
    return absl::InvalidArgumentError("DiagonalFisher: gradient has a NaN or Inf entry");
  }
  sum_sq_ += grad.cwiseAbs2();
  ++count_;
  return absl::OkStatus();
}

absl::Status DiagonalFisher::AddSamples(const Matrix& grads) {
  if (grads.rows() != num_params()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "DiagonalFisher: gradients have %d rows, expected %d", grads.rows(), num_params()));
  }
  if (!grads.allFinite()) {
    return absl::InvalidArgumentError("DiagonalFisher: a gradient has a NaN or Inf entry");
  }
  for (Eigen::Index c = 0; c < grads.cols(); ++c) sum_sq_ += grads.col(c).cwiseAbs2();
  count_ += grads.cols();
  return absl::OkStatus();
}

absl::Status DiagonalFisher::Merge(const DiagonalFisher& other) {
  if (other.num_params() != num_params()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "DiagonalFisher::Merge: %d parameters into %d", other.num_params(), num_params()));
  }
  sum_sq_ += other.sum_sq_;
  count_ += other.count_;
  return absl::OkStatus();
}

absl::StatusOr<Vector> DiagonalFisher::Mean() const {
  if (count_ == 0) return absl::FailedPreconditionError("DiagonalFisher: no samples");
  return Vector(sum_sq_ / static_cast<Scalar>(count_));
}

Ewc::Ewc(const EwcOptions& options) : options_(options) {}

absl::Status Ewc::Consolidate(std::string_view task, const Vector& theta_star,
                              const Vector& fisher) {
  if (theta_star.size() == 0 || theta_star.size() != fisher.size()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "Ewc::Consolidate(\"%s\"): theta* has %d entries and F %d; need the same P >= 1", task,
        theta_star.size(), fisher.size()));
  }
  if (!tasks_.empty() && theta_star.size() != num_params()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("Ewc::Consolidate(\"%s\"): %d parameters, earlier tasks have %d", task,
                        theta_star.size(), num_params()));
  }
  if (!theta_star.allFinite() || !fisher.allFinite()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("Ewc::Consolidate(\"%s\"): theta* or F has a NaN or Inf entry", task));
  }
  if ((fisher.array() < 0.0).any()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("Ewc::Consolidate(\"%s\"): F has a negative entry", task));
  }
  tasks_.push_back(Task{std::string(task), theta_star, fisher});
  return absl::OkStatus();
}

absl::Status Ewc::CheckTheta(const Vector& theta) const {
  if (!tasks_.empty() && theta.size() != num_params()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "Ewc: theta has %d entries, consolidated tasks have %d", theta.size(), num_params()));
  }
  return absl::OkStatus();
}

absl::StatusOr<Scalar> Ewc::Penalty(const Vector& theta) const {
  if (absl::Status status = CheckTheta(theta); !status.ok()) return status;
  Scalar sum = 0.0;
  for (const Task& t : tasks_) {
    sum += (t.fisher.array() * (theta - t.theta_star).array().square()).sum();
  }
  return 0.5 * options_.lambda * sum;  // lambda/2 sum_t sum_i F_i (theta_i - theta*_i)^2
}

absl::StatusOr<Vector> Ewc::Gradient(const Vector& theta) const {
  if (absl::Status status = CheckTheta(theta); !status.ok()) return status;
  Vector grad = Vector::Zero(theta.size());
  for (const Task& t : tasks_) grad.array() += t.fisher.array() * (theta - t.theta_star).array();
  grad *= options_.lambda;
  return grad;
}

void Ewc::AppendTo(std::string* out) const {
  nn::AppendString(out, kEwcTag);
  nn::AppendScalar(out, options_.lambda);
  nn::AppendInt(out, num_tasks());
  for (const Task& t : tasks_) {
    nn::AppendString(out, t.name);
    nn::AppendVector(out, t.theta_star);
    nn::AppendVector(out, t.fisher);
  }
}

absl::StatusOr<Ewc> Ewc::Parse(std::string_view* in) {
  absl::StatusOr<std::string> tag = nn::ReadString(in);
  if (!tag.ok()) return tag.status();
  if (*tag != kEwcTag) {
    return absl::InvalidArgumentError(
        absl::StrFormat("Ewc::Parse: record tag \"%s\", expected \"%s\"", *tag, kEwcTag));
  }
  absl::StatusOr<double> lambda = nn::ReadScalar(in);
  if (!lambda.ok()) return lambda.status();
  if (!(*lambda >= 0.0) || !std::isfinite(*lambda)) {
    return absl::InvalidArgumentError(absl::StrFormat("Ewc::Parse: lambda = %g", *lambda));
  }
  absl::StatusOr<int64_t> n = nn::ReadInt(in);
  if (!n.ok()) return n.status();
  if (*n < 0) return absl::InvalidArgumentError(absl::StrFormat("Ewc::Parse: %d tasks", *n));
  Ewc ewc(EwcOptions{.lambda = *lambda});
  for (int64_t t = 0; t < *n; ++t) {
    absl::StatusOr<std::string> name = nn::ReadString(in);
    if (!name.ok()) return name.status();
    absl::StatusOr<Vector> theta_star = nn::ReadVector(in);
    if (!theta_star.ok()) return theta_star.status();
    absl::StatusOr<Vector> fisher = nn::ReadVector(in);
    if (!fisher.ok()) return fisher.status();
    if (absl::Status s = ewc.Consolidate(*name, *theta_star, *fisher); !s.ok()) return s;
  }
  return ewc;
}

}  // namespace scfl::align
