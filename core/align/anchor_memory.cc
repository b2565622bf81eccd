#include "core/align/anchor_memory.h"

#include <cmath>
#include <limits>

#include "absl/strings/str_format.h"
#include "core/nn/serialize.h"

namespace scfl::align {
namespace {

constexpr std::string_view kAnchorMemoryTag = "scfl.align.AnchorMemory.v1";

}  // namespace

absl::Status AnchorMemory::Add(std::string_view task, const Vector& anchor) {
  if (anchor.size() == 0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("AnchorMemory::Add: empty anchor for task \"%s\"", task));
  }
  if (!empty() && anchor.size() != dimension()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("AnchorMemory::Add: anchor for task \"%s\" has %d entries, expected %d",
                        task, anchor.size(), dimension()));
  }
  if (!anchor.allFinite() ||
      anchor.cwiseAbs().maxCoeff() > static_cast<Scalar>(std::numeric_limits<float>::max())) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "AnchorMemory::Add: anchor for task \"%s\" has a NaN/Inf or out-of-float32-range entry",
        task));
  }
  Eigen::VectorXf stored = anchor.cast<float>();
  const Vector widened = stored.cast<Scalar>();
  const Scalar sq_norm = widened.squaredNorm();
  if (!(sq_norm > 0.0)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "AnchorMemory::Add: anchor for task \"%s\" is zero in float32; it constrains nothing",
        task));
  }
  const Eigen::Index m = size();
  a_.conservativeResize(widened.size(), m + 1);
  a_.col(m) = widened;
  sq_norms_.conservativeResize(m + 1);
  sq_norms_(m) = sq_norm;
  tasks_.emplace_back(task);
  anchors_.push_back(std::move(stored));
  return absl::OkStatus();
}

void AnchorMemory::Clear() {
  tasks_.clear();
  anchors_.clear();
  a_.resize(0, 0);
  sq_norms_.resize(0);
}

void AnchorMemory::AppendTo(std::string* out) const {
  nn::AppendString(out, kAnchorMemoryTag);
  nn::AppendInt(out, size());
  nn::AppendInt(out, dimension());
  for (int j = 0; j < size(); ++j) {
    nn::AppendString(out, tasks_[j]);
    nn::AppendVector(out, a_.col(j));  // float -> double is exact
  }
}

absl::StatusOr<AnchorMemory> AnchorMemory::Parse(std::string_view* in) {
  absl::StatusOr<std::string> tag = nn::ReadString(in);
  if (!tag.ok()) return tag.status();
  if (*tag != kAnchorMemoryTag) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "AnchorMemory::Parse: record tag \"%s\", expected \"%s\"", *tag, kAnchorMemoryTag));
  }
  absl::StatusOr<int64_t> m = nn::ReadInt(in);
  if (!m.ok()) return m.status();
  absl::StatusOr<int64_t> p = nn::ReadInt(in);
  if (!p.ok()) return p.status();
  if (*m < 0 || *p < 0 || (*m == 0) != (*p == 0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("AnchorMemory::Parse: inconsistent sizes m = %d, P = %d", *m, *p));
  }
  AnchorMemory memory;
  for (int64_t j = 0; j < *m; ++j) {
    absl::StatusOr<std::string> task = nn::ReadString(in);
    if (!task.ok()) return task.status();
    absl::StatusOr<Vector> a = nn::ReadVector(in);
    if (!a.ok()) return a.status();
    if (a->size() != *p) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "AnchorMemory::Parse: anchor %d has %d entries, expected %d", j, a->size(), *p));
    }
    if (!(a->cast<float>().cast<Scalar>().array() == a->array()).all()) {
      return absl::InvalidArgumentError(
          absl::StrFormat("AnchorMemory::Parse: anchor %d holds a value that is not a float32", j));
    }
    absl::Status added = memory.Add(*task, *a);
    if (!added.ok()) return added;
  }
  return memory;
}

}  // namespace scfl::align
