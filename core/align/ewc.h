// Elastic Weight Consolidation (Kirkpatrick et al., PNAS 2017) for the Fed-MAPPO w/ EWC baseline
// (SPEC section 8): a diagonal Fisher from squared per-sample policy log-prob gradients at each
// task end, and the penalty lambda/2 sum_tasks sum_i F_i (theta_i - theta*_i)^2 added to the loss.
#ifndef SCFL_CORE_ALIGN_EWC_H_
#define SCFL_CORE_ALIGN_EWC_H_

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/nn/types.h"

namespace scfl::align {

using nn::Matrix;
using nn::Scalar;
using nn::Vector;

inline constexpr Scalar kEwcLambda = 10.0;  // SPEC section 8

// Accumulates F = 1/n sum_samples (d log pi(a|o) / d theta)^2, elementwise. A value type.
class DiagonalFisher {
 public:
  // An empty accumulator over `num_params` parameters (a negative value is taken as 0).
  explicit DiagonalFisher(Eigen::Index num_params);

  // Adds one sample's log-prob gradient (P). Errors: InvalidArgument on a size mismatch or a
  // NaN/Inf entry (nothing is added then).
  absl::Status AddSample(const Vector& grad);
  // Adds every column of `grads` (P x B) as one sample. Errors as AddSample.
  absl::Status AddSamples(const Matrix& grads);
  // Adds another accumulator's samples (e.g. a client's).
  // Errors: InvalidArgument on a size mismatch.
  absl::Status Merge(const DiagonalFisher& other);

  // Returns the accumulator of `count` samples whose squared gradients sum to `sum_sq`: how a
  // Fisher travels between processes (a learner's sums and count, merged at the GBS), so that
  // FromSums(f.sum_sq(), f.count()) is f bit for bit. REQUIRES: count >= 0, every entry of sum_sq
  // finite and >= 0, all zero when count == 0 (a service validates what it receives first).
  static DiagonalFisher FromSums(Vector sum_sq, int64_t count);

  Eigen::Index num_params() const { return sum_sq_.size(); }
  int64_t count() const { return count_; }
  // Returns sum over samples of grad^2 (P).
  const Vector& sum_sq() const { return sum_sq_; }
  // Returns the diagonal Fisher F = sum_sq / count (P).
  // Errors: FailedPrecondition when count() == 0.
  absl::StatusOr<Vector> Mean() const;

 private:
  int64_t count_ = 0;
  Vector sum_sq_;  // sum over samples of grad^2
};

struct EwcOptions {
  Scalar lambda = kEwcLambda;  // penalty strength; REQUIRES >= 0
};

// The consolidated tasks (theta*_t, F_t) and the EWC penalty over them. A value type.
class Ewc {
 public:
  explicit Ewc(const EwcOptions& options = {});

  // Records task `task` as consolidated at parameters `theta_star` with diagonal Fisher `fisher`.
  // Errors (InvalidArgument; nothing recorded): sizes differ from each other or from earlier tasks,
  // an empty vector, a NaN/Inf entry, a negative Fisher entry.
  absl::Status Consolidate(std::string_view task, const Vector& theta_star, const Vector& fisher);

  int num_tasks() const { return static_cast<int>(tasks_.size()); }
  // Returns P of the consolidated tasks; 0 when there are none.
  Eigen::Index num_params() const { return tasks_.empty() ? 0 : tasks_.front().theta_star.size(); }
  const EwcOptions& options() const { return options_; }
  void Clear() { tasks_.clear(); }

  // Returns lambda/2 sum_t sum_i F_{t,i} (theta_i - theta*_{t,i})^2 (0 with no tasks).
  // Errors: InvalidArgument when tasks exist and theta.size() != num_params().
  absl::StatusOr<Scalar> Penalty(const Vector& theta) const;
  // Returns the penalty's gradient lambda sum_t F_t .* (theta - theta*_t) (zeros with no tasks).
  // Errors as Penalty.
  absl::StatusOr<Vector> Gradient(const Vector& theta) const;

  // Appends lambda and the tasks to *out in the core/nn/serialize.h format (bit-exact round trip).
  void AppendTo(std::string* out) const;
  // Reads an Ewc written by AppendTo from the front of *in, consuming it. Errors: InvalidArgument
  // on truncation, a wrong record tag or invalid contents.
  static absl::StatusOr<Ewc> Parse(std::string_view* in);

 private:
  struct Task {
    std::string name;
    Vector theta_star;  // theta*_t
    Vector fisher;      // F_t
  };
  absl::Status CheckTheta(const Vector& theta) const;

  EwcOptions options_;
  std::vector<Task> tasks_;
};

}  // namespace scfl::align

#endif  // SCFL_CORE_ALIGN_EWC_H_
