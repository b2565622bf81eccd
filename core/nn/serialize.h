// A tagged little-endian binary format for checkpoints (parameters, Adam moments, anchors).
// Every item is: magic byte 0xA5, a type tag ('d' scalar, 'i' int, 'v' vector, 's' string), then
//   scalar: 8 bytes, the IEEE-754 bits of the double (so -0.0, denormals, inf and NaN payloads
//           round-trip bit-exactly);
//   int:    8 bytes, two's complement;
//   vector: 8-byte element count n, then n entries as 8-byte doubles (a float32 Scalar is widened
//           on write, exactly, and narrowed on read; an entry beyond float range is refused);
//   string: 8-byte length n, then n raw bytes.
// All multi-byte fields are little-endian regardless of the host.
//
// Each Read* consumes one item from the front of *in on success. On failure it returns
// InvalidArgument naming the item and the cause (truncation, bad magic, tag mismatch) and leaves *in
// unchanged.
#ifndef SCFL_CORE_NN_SERIALIZE_H_
#define SCFL_CORE_NN_SERIALIZE_H_

#include <cstdint>
#include <string>
#include <string_view>

#include "absl/status/statusor.h"
#include "core/nn/types.h"

namespace scfl::nn {

// Each Append* appends one item to *out. REQUIRES: out != nullptr.
void AppendScalar(std::string* out, double v);
void AppendInt(std::string* out, int64_t v);
void AppendVector(std::string* out, const Vector& v);
// The same 'v' item from a double vector (statistics kept in double whatever Scalar is).
void AppendDoubles(std::string* out, const Eigen::VectorXd& v);
void AppendString(std::string* out, std::string_view s);

// Each Read* returns the item at the front of *in and advances *in past it.
// REQUIRES: in != nullptr.
absl::StatusOr<double> ReadScalar(std::string_view* in);
absl::StatusOr<int64_t> ReadInt(std::string_view* in);
absl::StatusOr<Vector> ReadVector(std::string_view* in);
// A 'v' item read into a double vector, bit-exactly.
absl::StatusOr<Eigen::VectorXd> ReadDoubles(std::string_view* in);
// ReadVector of exactly `n` entries; InvalidArgument "<what> has M entries, expected n" otherwise.
absl::StatusOr<Vector> ReadVectorOfSize(std::string_view* in, Eigen::Index n, std::string_view what);
absl::StatusOr<std::string> ReadString(std::string_view* in);

}  // namespace scfl::nn

#endif  // SCFL_CORE_NN_SERIALIZE_H_
