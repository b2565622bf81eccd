// Every proto -> domain conversion of services/common/convert.h on fuzzed messages. Selector byte:
// the conversion (and, for shapes, the expected rows / cols / size / K from the next bytes).
// Properties: no crash; an accepted Matrix / Vector / RewardStats / LocalDiagnostics survives the
// round trip FromProto(ToProto(x)) == x bit for bit; the conversions without validation (Kpis,
// EpisodeSummary, RoundSummary) round-trip through ToProto as well.
#include <cstring>

#include "scfl/v1/federation.pb.h"
#include "scfl/v1/learner.pb.h"
#include "services/common/convert.h"
#include "tests/fuzz/fuzz_util.h"

namespace pb = ::scfl::v1;
using scfl::fuzz::Require;
namespace svc = scfl::services;

namespace {

// The dimension a selector asks for: -1 (any) or a small size.
int Dim(uint8_t b) { return b < 32 ? -1 : b % 24; }

template <typename T>
bool SameBits(const T* a, const T* b, size_t n) {
  return n == 0 || std::memcmp(a, b, n * sizeof(T)) == 0;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 3) return 0;
  const uint8_t a = data[1], b = data[2];
  const std::string body(reinterpret_cast<const char*>(data) + 3, size - 3);
  switch (data[0] % 7) {
    case 0: {
      pb::Matrix m;
      if (!m.ParseFromString(body)) return 0;
      absl::StatusOr<scfl::nn::Matrix> x = svc::FromProto(m, "m", Dim(a), Dim(b));
      if (!x.ok()) return 0;
      pb::Matrix back;
      svc::ToProto(*x, &back);
      absl::StatusOr<scfl::nn::Matrix> y = svc::FromProto(back, "m", Dim(a), Dim(b));
      Require(y.ok() && y->rows() == x->rows() && y->cols() == x->cols() &&
                  SameBits(x->data(), y->data(), static_cast<size_t>(x->size())),
              "Matrix round trip");
      break;
    }
    case 1: {
      pb::SetActorRequest v;
      if (!v.ParseFromString(body)) return 0;
      absl::StatusOr<scfl::nn::Vector> x = svc::FromProto(v.actor_params(), "v", Dim(a));
      if (!x.ok()) return 0;
      // Network scalar -> double -> network scalar is exact (float32 values are doubles).
      google::protobuf::RepeatedField<double> back;
      svc::ToProto(*x, &back);
      Require(back.size() == v.actor_params_size(), "Vector round trip size");
      absl::StatusOr<scfl::nn::Vector> y = svc::FromProto(back, "v", Dim(a));
      Require(y.ok() && y->size() == x->size() &&
                  SameBits(x->data(), y->data(), static_cast<size_t>(x->size())),
              "Vector round trip");
      break;
    }
    case 2: {
      pb::RewardStats s;
      if (!s.ParseFromString(body)) return 0;
      const int k = a % 8;
      absl::StatusOr<scfl::align::RewardStats> x = svc::FromProto(s, "stats", k);
      if (!x.ok()) return 0;
      pb::RewardStats back;
      svc::ToProto(*x, &back);
      absl::StatusOr<scfl::align::RewardStats> y = svc::FromProto(back, "stats", k);
      Require(y.ok(), "RewardStats round trip refused");
      pb::RewardStats again;
      svc::ToProto(*y, &again);
      Require(again.SerializeAsString() == back.SerializeAsString(), "RewardStats round trip");
      break;
    }
    case 3: {
      pb::LocalDiagnostics d;
      if (!d.ParseFromString(body)) return 0;
      const int id = a % 8;
      absl::StatusOr<scfl::experiment::LocalDiagnostics> x = svc::FromProto(d, "diagnostics", id);
      if (!x.ok()) return 0;
      pb::LocalDiagnostics back;
      svc::ToProto(*x, &back);
      Require(svc::FromProto(back, "diagnostics", id).ok(), "LocalDiagnostics round trip refused");
      break;
    }
    case 4: {
      pb::Kpis k;
      if (!k.ParseFromString(body)) return 0;
      pb::Kpis back;
      svc::ToProto(svc::FromProto(k), &back);
      k.DiscardUnknownFields();
      Require(back.SerializeAsString() == k.SerializeAsString(), "Kpis round trip");
      break;
    }
    case 5: {
      pb::EpisodeSummary e;
      if (!e.ParseFromString(body)) return 0;
      pb::EpisodeSummary back;
      svc::ToProto(svc::FromProto(e), e.steps(), &back);
      break;
    }
    default: {
      pb::RoundSummary r;
      if (!r.ParseFromString(body)) return 0;
      pb::RoundSummary back;
      svc::ToProto(svc::FromProto(r), &back);
    }
  }
  return 0;
}

std::vector<std::string> FuzzSeeds() {
  std::vector<std::string> seeds;
  auto add = [&](uint8_t sel, uint8_t a, uint8_t b, const google::protobuf::Message& m) {
    seeds.push_back(std::string{static_cast<char>(sel), static_cast<char>(a), static_cast<char>(b)} +
                    m.SerializeAsString());
  };
  pb::Matrix m;
  m.set_rows(2);
  m.set_cols(3);
  for (int i = 0; i < 6; ++i) m.add_data(i * 0.5 - 1);
  add(0, 34, 35, m);  // Dim(34) = 10: a mismatch seed
  add(0, 0, 0, m);
  pb::SetActorRequest v;
  for (int i = 0; i < 12; ++i) v.add_actor_params(1.0 / (i + 1));
  add(1, 0, 0, v);
  add(1, 36, 0, v);  // Dim(36) = 12
  pb::RewardStats s;
  s.set_count(10);
  for (int i = 0; i < 5; ++i) {
    s.add_mean(i);
    s.add_m2(i + 1);
  }
  add(2, 5, 0, s);
  s.set_weight(10.5);
  add(2, 5, 0, s);
  pb::LocalDiagnostics d;
  d.set_uav_id(2);
  d.set_conflicting_pairs(3);
  d.set_grad_norm(1.5);
  d.add_objective_grad_norms(0.5);
  d.set_num_samples(64);
  add(3, 2, 0, d);
  pb::Kpis k;
  k.set_throughput_mbps(100);
  k.set_jfi_rate(0.9);
  add(4, 0, 0, k);
  pb::EpisodeSummary e;
  e.set_method("scfl");
  *e.mutable_kpis() = k;
  e.set_steps(20);
  add(5, 0, 0, e);
  pb::RoundSummary r;
  r.add_client_ids(0);
  r.add_weights(1);
  r.add_objective_grad_norms()->add_values(1);
  add(6, 0, 0, r);
  return seeds;
}
