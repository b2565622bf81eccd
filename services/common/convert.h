// Proto <-> domain conversions, with the validation every service applies to what arrives: shapes,
// finiteness, ids. Errors are InvalidArgument naming the field by the dotted path the caller gives
// (e.g. "clients[2].rewards: expected 50 x 5, got 50 x 4").
#ifndef SCFL_SERVICES_COMMON_CONVERT_H_
#define SCFL_SERVICES_COMMON_CONVERT_H_

#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "core/align/gdpo.h"
#include "core/env/network.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/results.h"
#include "core/experiment/uav_learner.h"
#include "core/nn/types.h"
#include <Eigen/Core>
#include "scfl/v1/common.pb.h"
#include "google/protobuf/repeated_field.h"

namespace scfl::services {

// Matrices and vectors travel as doubles. The networks' values (nn::Matrix / nn::Vector, float32)
// widen exactly on the wire and narrow back exactly; the environment's values (observations,
// states, positions, rewards) stay double end to end (FromProtoDouble).
// Matrix. rows / cols < 0 mean "any". Checks rows * cols == data size, the expected shape, and
// that every entry is finite (and, for nn::Matrix, within float range).
template <typename Derived>
void ToProto(const Eigen::MatrixBase<Derived>& m, ::scfl::v1::Matrix* out) {
  out->set_rows(static_cast<int32_t>(m.rows()));
  out->set_cols(static_cast<int32_t>(m.cols()));
  auto* data = out->mutable_data();
  data->Resize(static_cast<int>(m.size()), 0.0);
  for (Eigen::Index j = 0, i = 0; j < m.cols(); ++j) {  // column-major, like the proto
    for (Eigen::Index r = 0; r < m.rows(); ++r, ++i) {
      data->Set(static_cast<int>(i), static_cast<double>(m(r, j)));
    }
  }
}
absl::StatusOr<nn::Matrix> FromProto(const ::scfl::v1::Matrix& m, std::string_view field,
                                     int rows = -1, int cols = -1);
absl::StatusOr<Eigen::MatrixXd> FromProtoDouble(const ::scfl::v1::Matrix& m,
                                                std::string_view field, int rows = -1,
                                                int cols = -1);

// Vectors (repeated double). size < 0 means "any"; every entry must be finite (and, for
// nn::Vector, within float range).
template <typename Derived>
void ToProto(const Eigen::MatrixBase<Derived>& v, google::protobuf::RepeatedField<double>* out) {
  out->Resize(static_cast<int>(v.size()), 0.0);
  for (Eigen::Index i = 0; i < v.size(); ++i) {
    out->Set(static_cast<int>(i), static_cast<double>(v(i)));
  }
}
absl::StatusOr<nn::Vector> FromProto(const google::protobuf::RepeatedField<double>& v,
                                     std::string_view field, int size = -1);
absl::StatusOr<Eigen::VectorXd> FromProtoDouble(const google::protobuf::RepeatedField<double>& v,
                                                std::string_view field, int size = -1);

// Reward statistics: K entries in mean and m2, count >= 0, finite, m2 >= 0, count 0 => all zero.
// A fractional count (RewardStats::Decay) travels in `weight`, with `count` = its floor; FromProto
// takes `weight` when non-zero (finite, > 0, floor(weight) == count) and `count` otherwise.
void ToProto(const align::RewardStats& s, ::scfl::v1::RewardStats* out);
absl::StatusOr<align::RewardStats> FromProto(const ::scfl::v1::RewardStats& s,
                                             std::string_view field, int num_objectives);

void ToProto(const env::Kpis& k, ::scfl::v1::Kpis* out);
env::Kpis FromProto(const ::scfl::v1::Kpis& k);

void ToProto(const experiment::EpisodeRow& row, int steps, ::scfl::v1::EpisodeSummary* out);
experiment::EpisodeRow FromProto(const ::scfl::v1::EpisodeSummary& s);

void ToProto(const experiment::RoundSummary& s, ::scfl::v1::RoundSummary* out);
experiment::RoundSummary FromProto(const ::scfl::v1::RoundSummary& s);

void ToProto(const experiment::LocalDiagnostics& d, ::scfl::v1::LocalDiagnostics* out);
// Checks finiteness and non-negative counts; the id must equal `uav_id`.
absl::StatusOr<experiment::LocalDiagnostics> FromProto(const ::scfl::v1::LocalDiagnostics& d,
                                                       std::string_view field, int uav_id);

// The env copies of an EnvService Reset or Step answer (training.rollout_envs; env.proto): the
// message's own fields are copy 0's, other_copies holds copies 1 .. E - 1. CheckCopies: OK when
// `m` holds `copies` of them, else InvalidArgument naming `rpc` and both counts (a reply that does
// not fit the run); CopyOf: copy c, c in [0, copies).
template <class M>
absl::Status CheckCopies(const M& m, int copies, const char* rpc) {
  if (m.other_copies_size() == copies - 1) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(rpc, " answered ", m.other_copies_size() + 1,
                                                 " env copies, expected ", copies));
}
template <class M>
const M& CopyOf(const M& m, int c) {
  return c == 0 ? m : m.other_copies(c - 1);
}

}  // namespace scfl::services

#endif  // SCFL_SERVICES_COMMON_CONVERT_H_
