#include "services/common/convert.h"

#include <cmath>
#include <cstdint>
#include <limits>
#include <utility>

#include "absl/strings/str_cat.h"

namespace scfl::services {
namespace {

namespace pb = ::scfl::v1;

// Debian's Abseil has its own string_view, which StrCat takes but std::string_view does not convert to.
absl::string_view Sv(std::string_view s) { return absl::string_view(s.data(), s.size()); }

absl::Status Bad(std::string_view field, std::string_view what) {
  return absl::InvalidArgumentError(absl::StrCat(Sv(field), ": ", Sv(what)));
}

template <typename T>
void CopyTo(const std::vector<T>& v, google::protobuf::RepeatedField<T>* out) {
  out->Clear();
  out->Reserve(static_cast<int>(v.size()));
  for (const T& x : v) out->Add(x);
}

template <typename T>
std::vector<T> CopyFrom(const google::protobuf::RepeatedField<T>& v) {
  return std::vector<T>(v.begin(), v.end());
}

absl::Status CheckFinite(double x, std::string_view field) {
  if (!std::isfinite(x)) return Bad(field, absl::StrCat("must be finite (got ", x, ")"));
  return absl::OkStatus();
}

absl::Status CheckCount(int64_t x, std::string_view field) {
  if (x < 0) return Bad(field, absl::StrCat("must be >= 0 (got ", x, ")"));
  return absl::OkStatus();
}

}  // namespace

namespace {

// Checks that a finite double fits the target scalar type (float32 for the networks' values).
template <typename T>
absl::Status CheckRange(double x, std::string_view field) {
  if constexpr (sizeof(T) < sizeof(double)) {
    if (std::abs(x) > static_cast<double>(std::numeric_limits<T>::max())) {
      return Bad(field, absl::StrCat("is outside the range of 32-bit floats (got ", x, ")"));
    }
  }
  return absl::OkStatus();
}

template <typename T>
absl::StatusOr<Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic>> MatrixFromProto(
    const pb::Matrix& m, std::string_view field, int rows, int cols) {
  if (m.rows() < 0 || m.cols() < 0) {
    return Bad(field, absl::StrCat("negative shape ", m.rows(), " x ", m.cols()));
  }
  const int64_t expected_size = static_cast<int64_t>(m.rows()) * m.cols();
  if (expected_size != m.data_size()) {
    return Bad(field, absl::StrCat(m.data_size(), " values for a ", m.rows(), " x ", m.cols(),
                                   " matrix (expected ", expected_size, ")"));
  }
  if ((rows >= 0 && m.rows() != rows) || (cols >= 0 && m.cols() != cols)) {
    return Bad(field, absl::StrCat("expected ", rows >= 0 ? absl::StrCat(rows) : "any", " x ",
                                   cols >= 0 ? absl::StrCat(cols) : "any", ", got ", m.rows(),
                                   " x ", m.cols()));
  }
  Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic> out(m.rows(), m.cols());
  for (int i = 0; i < m.data_size(); ++i) {
    const double x = m.data(i);
    if (!std::isfinite(x)) {
      return Bad(field, absl::StrCat("entry (", i % m.rows(), ", ", i / m.rows(),
                                     ") must be finite (got ", x, ")"));
    }
    if (absl::Status s = CheckRange<T>(
            x, absl::StrCat(Sv(field), " entry (", i % m.rows(), ", ", i / m.rows(), ")"));
        !s.ok()) {
      return s;
    }
    out.data()[i] = static_cast<T>(x);
  }
  return out;
}

template <typename T>
absl::StatusOr<Eigen::Matrix<T, Eigen::Dynamic, 1>> VectorFromProto(
    const google::protobuf::RepeatedField<double>& v, std::string_view field, int size) {
  if (size >= 0 && v.size() != size) {
    return Bad(field, absl::StrCat("expected ", size, " values, got ", v.size()));
  }
  Eigen::Matrix<T, Eigen::Dynamic, 1> out(v.size());
  for (int i = 0; i < v.size(); ++i) {
    const std::string entry = absl::StrCat(Sv(field), "[", i, "]");
    if (!std::isfinite(v[i])) return Bad(entry, absl::StrCat("must be finite (got ", v[i], ")"));
    if (absl::Status s = CheckRange<T>(v[i], entry); !s.ok()) return s;
    out[i] = static_cast<T>(v[i]);
  }
  return out;
}

}  // namespace


absl::StatusOr<nn::Matrix> FromProto(const pb::Matrix& m, std::string_view field, int rows,
                                     int cols) {
  return MatrixFromProto<nn::Scalar>(m, field, rows, cols);
}

absl::StatusOr<Eigen::MatrixXd> FromProtoDouble(const pb::Matrix& m, std::string_view field,
                                                int rows, int cols) {
  return MatrixFromProto<double>(m, field, rows, cols);
}


absl::StatusOr<nn::Vector> FromProto(const google::protobuf::RepeatedField<double>& v,
                                     std::string_view field, int size) {
  return VectorFromProto<nn::Scalar>(v, field, size);
}

absl::StatusOr<Eigen::VectorXd> FromProtoDouble(const google::protobuf::RepeatedField<double>& v,
                                                std::string_view field, int size) {
  return VectorFromProto<double>(v, field, size);
}

void ToProto(const align::RewardStats& s, pb::RewardStats* out) {
  out->set_count(static_cast<int64_t>(std::floor(s.count())));
  out->set_weight(s.whole_count() ? 0.0 : s.count());  // fractional: a decayed global memory
  ToProto(s.Mean(), out->mutable_mean());
  ToProto(s.M2(), out->mutable_m2());
}

absl::StatusOr<align::RewardStats> FromProto(const pb::RewardStats& s, std::string_view field,
                                             int num_objectives) {
  if (absl::Status st = CheckCount(s.count(), absl::StrCat(Sv(field), ".count")); !st.ok()) return st;
  absl::StatusOr<Eigen::VectorXd> mean =
      FromProtoDouble(s.mean(), absl::StrCat(Sv(field), ".mean"), num_objectives);
  if (!mean.ok()) return mean.status();
  absl::StatusOr<Eigen::VectorXd> m2 =
      FromProtoDouble(s.m2(), absl::StrCat(Sv(field), ".m2"), num_objectives);
  if (!m2.ok()) return m2.status();
  for (Eigen::Index k = 0; k < m2->size(); ++k) {
    if ((*m2)[k] < 0) {
      return Bad(absl::StrCat(Sv(field), ".m2[", k, "]"),
                 absl::StrCat("must be >= 0 (got ", (*m2)[k], ")"));
    }
  }
  double count = static_cast<double>(s.count());
  if (s.weight() != 0) {
    const std::string wkey = absl::StrCat(Sv(field), ".weight");
    if (!std::isfinite(s.weight()) || !(s.weight() > 0)) {
      return Bad(wkey, absl::StrCat("must be finite and > 0 when set (got ", s.weight(), ")"));
    }
    if (std::floor(s.weight()) != count) {
      return Bad(wkey, absl::StrCat("is ", s.weight(), " but count is ", s.count(),
                                    " (count must be floor(weight))"));
    }
    count = s.weight();
  }
  if (count == 0 && (!mean->isZero(0) || !m2->isZero(0))) {
    return Bad(field, "count 0 with a non-zero mean or m2");
  }
  absl::StatusOr<align::RewardStats> out = align::RewardStats::FromMoments(count, *mean, *m2);
  if (!out.ok()) return Bad(field, std::string(out.status().message()));
  return out;
}

void ToProto(const env::Kpis& k, pb::Kpis* out) {
  out->set_throughput_mbps(k.throughput_mbps);
  out->set_jfi_rate(k.jfi_rate);
  out->set_coverage(k.coverage);
  out->set_min_qos_mbps(k.min_qos_mbps);
  out->set_jfi_load(k.jfi_load);
}

env::Kpis FromProto(const pb::Kpis& k) {
  env::Kpis out;
  out.throughput_mbps = k.throughput_mbps();
  out.jfi_rate = k.jfi_rate();
  out.coverage = k.coverage();
  out.min_qos_mbps = k.min_qos_mbps();
  out.jfi_load = k.jfi_load();
  return out;
}

void ToProto(const experiment::EpisodeRow& row, int steps, pb::EpisodeSummary* out) {
  out->set_method(row.method);
  out->set_seed(row.seed);
  out->set_phase(row.phase);
  out->set_episode(row.episode);
  out->set_episode_in_phase(row.episode_in_phase);
  out->set_num_users(row.num_users);
  ToProto(row.kpis, out->mutable_kpis());
  out->set_total_reward(row.total_reward);
  out->set_energy_j(row.energy_j);
  out->set_violations(row.violations);
  out->set_rounds(row.rounds);
  out->set_steps(steps);
}

experiment::EpisodeRow FromProto(const pb::EpisodeSummary& s) {
  experiment::EpisodeRow row;
  row.method = s.method();
  row.seed = s.seed();
  row.phase = s.phase();
  row.episode = s.episode();
  row.episode_in_phase = s.episode_in_phase();
  row.num_users = s.num_users();
  row.kpis = FromProto(s.kpis());
  row.total_reward = s.total_reward();
  row.energy_j = s.energy_j();
  row.violations = s.violations();
  row.rounds = s.rounds();
  return row;
}

void ToProto(const experiment::RoundSummary& s, pb::RoundSummary* out) {
  out->set_round(s.round);
  CopyTo(s.client_ids, out->mutable_client_ids());
  CopyTo(s.weights, out->mutable_weights());
  CopyTo(s.cosines, out->mutable_cosines());
  CopyTo(s.client_grad_norms, out->mutable_client_grad_norms());
  CopyTo(s.conflicting_pairs, out->mutable_conflicting_pairs());
  CopyTo(s.conflicts_resolved, out->mutable_conflicts_resolved());
  out->set_g_agg_norm(s.g_agg_norm);
  out->set_ewc_penalty(s.ewc_penalty);
  out->set_ewc_grad_norm(s.ewc_grad_norm);
  out->set_update_norm_before(s.update_norm_before);
  out->set_update_norm_after(s.update_norm_after);
  CopyTo(s.anchor_norms, out->mutable_anchor_norms());
  CopyTo(s.anchor_dot_before, out->mutable_anchor_dot_before());
  CopyTo(s.anchor_dot_after, out->mutable_anchor_dot_after());
  out->set_num_projections(s.num_projections);
  out->set_step_norm(s.step_norm);
  CopyTo(s.entropies, out->mutable_entropies());
  CopyTo(s.approx_kls, out->mutable_approx_kls());
  CopyTo(s.clip_fractions, out->mutable_clip_fractions());
  out->clear_objective_grad_norms();
  for (const std::vector<double>& norms : s.objective_grad_norms) {
    CopyTo(norms, out->add_objective_grad_norms()->mutable_values());
  }
}

experiment::RoundSummary FromProto(const pb::RoundSummary& s) {
  experiment::RoundSummary out;
  out.round = s.round();
  out.client_ids = CopyFrom(s.client_ids());
  out.weights = CopyFrom(s.weights());
  out.cosines = CopyFrom(s.cosines());
  out.client_grad_norms = CopyFrom(s.client_grad_norms());
  out.conflicting_pairs = CopyFrom(s.conflicting_pairs());
  out.conflicts_resolved = CopyFrom(s.conflicts_resolved());
  out.g_agg_norm = s.g_agg_norm();
  out.ewc_penalty = s.ewc_penalty();
  out.ewc_grad_norm = s.ewc_grad_norm();
  out.update_norm_before = s.update_norm_before();
  out.update_norm_after = s.update_norm_after();
  out.anchor_norms = CopyFrom(s.anchor_norms());
  out.anchor_dot_before = CopyFrom(s.anchor_dot_before());
  out.anchor_dot_after = CopyFrom(s.anchor_dot_after());
  out.num_projections = s.num_projections();
  out.step_norm = s.step_norm();
  out.entropies = CopyFrom(s.entropies());
  out.approx_kls = CopyFrom(s.approx_kls());
  out.clip_fractions = CopyFrom(s.clip_fractions());
  out.objective_grad_norms.reserve(s.objective_grad_norms_size());
  for (const pb::RoundSummary::ObjectiveGradNorms& norms : s.objective_grad_norms()) {
    out.objective_grad_norms.push_back(CopyFrom(norms.values()));
  }
  return out;
}

void ToProto(const experiment::LocalDiagnostics& d, pb::LocalDiagnostics* out) {
  out->set_uav_id(d.client_id);
  out->set_conflicting_pairs(d.conflicting_pairs);
  out->set_conflicts_resolved(d.conflicts_resolved);
  out->set_grad_norm(d.grad_norm);
  ToProto(d.objective_grad_norms, out->mutable_objective_grad_norms());
  out->set_entropy(d.entropy);
  out->set_approx_kl(d.approx_kl);
  out->set_clip_fraction(d.clip_fraction);
  out->set_num_samples(d.num_samples);
}

absl::StatusOr<experiment::LocalDiagnostics> FromProto(const pb::LocalDiagnostics& d,
                                                       std::string_view field, int uav_id) {
  if (d.uav_id() != uav_id) {
    return Bad(absl::StrCat(Sv(field), ".uav_id"),
               absl::StrCat("expected ", uav_id, ", got ", d.uav_id()));
  }
  for (const auto& [value, name] : {std::pair<int64_t, const char*>{d.conflicting_pairs(),
                                                                    "conflicting_pairs"},
                                    {d.conflicts_resolved(), "conflicts_resolved"},
                                    {d.num_samples(), "num_samples"}}) {
    if (absl::Status s = CheckCount(value, absl::StrCat(Sv(field), ".", name)); !s.ok()) return s;
  }
  for (const auto& [value, name] : {std::pair<double, const char*>{d.grad_norm(), "grad_norm"},
                                    {d.entropy(), "entropy"},
                                    {d.approx_kl(), "approx_kl"},
                                    {d.clip_fraction(), "clip_fraction"}}) {
    if (absl::Status s = CheckFinite(value, absl::StrCat(Sv(field), ".", name)); !s.ok()) return s;
  }
  absl::StatusOr<Eigen::VectorXd> norms = FromProtoDouble(
      d.objective_grad_norms(), absl::StrCat(Sv(field), ".objective_grad_norms"));
  if (!norms.ok()) return norms.status();
  experiment::LocalDiagnostics out;
  out.client_id = d.uav_id();
  out.conflicting_pairs = d.conflicting_pairs();
  out.conflicts_resolved = d.conflicts_resolved();
  out.grad_norm = d.grad_norm();
  out.objective_grad_norms = std::move(*norms);
  out.entropy = d.entropy();
  out.approx_kl = d.approx_kl();
  out.clip_fraction = d.clip_fraction();
  out.num_samples = d.num_samples();
  return out;
}

}  // namespace scfl::services
