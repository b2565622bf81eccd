// The GBS's anchor memory for Stage 3 (paper Algorithm 1, "Memory Update"): one anchor gradient per
// finished task (or per final interval of it), stored in float32 as SPEC section 8 allows, with the
// name of the task it came from, and persisted with checkpoints.
#ifndef SCFL_CORE_ALIGN_ANCHOR_MEMORY_H_
#define SCFL_CORE_ALIGN_ANCHOR_MEMORY_H_

#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/nn/types.h"

namespace scfl::align {

using nn::Matrix;
using nn::Scalar;
using nn::Vector;

// A value type; not thread-safe for concurrent mutation.
class AnchorMemory {
 public:
  AnchorMemory() = default;

  // Stores `anchor` (a loss gradient of task `task`, P entries), rounded to float32, after the
  // anchors already stored. Errors (InvalidArgument; nothing is stored): an empty anchor, a size
  // different from dimension() when the memory is not empty, a NaN/Inf entry or one beyond the
  // float32 range, or an anchor that is zero after rounding (it would constrain nothing).
  absl::Status Add(std::string_view task, const Vector& anchor);

  int size() const { return static_cast<int>(anchors_.size()); }
  bool empty() const { return anchors_.empty(); }
  // Returns P, the length of every stored anchor; 0 when the memory is empty.
  Eigen::Index dimension() const { return a_.rows(); }
  // Removes every anchor.
  void Clear();

  // The j-th anchor as stored, and the task it came from. REQUIRES: 0 <= j < size().
  const Eigen::VectorXf& anchor(int j) const { return anchors_[j]; }
  const std::string& task(int j) const { return tasks_[j]; }
  // Returns A, the P x size() matrix whose column j is anchor(j) widened (exactly) to double.
  const Matrix& AsMatrix() const { return a_; }
  // Returns |a_j|^2 of every anchor (size()), from AsMatrix().
  const Vector& SquaredNorms() const { return sq_norms_; }

  // Appends the memory to *out in the core/nn/serialize.h format; Parse restores it bit-exactly.
  void AppendTo(std::string* out) const;
  // Reads a memory written by AppendTo from the front of *in, consuming it. Errors: InvalidArgument
  // on truncation, a wrong record tag, inconsistent sizes or a value that is not a float32.
  static absl::StatusOr<AnchorMemory> Parse(std::string_view* in);

 private:
  std::vector<std::string> tasks_;
  std::vector<Eigen::VectorXf> anchors_;  // as stored (float32)
  Matrix a_;                              // P x m, anchors_ widened to double
  Vector sq_norms_;                       // m, |a_j|^2
};

}  // namespace scfl::align

#endif  // SCFL_CORE_ALIGN_ANCHOR_MEMORY_H_
