// services/common: conversions (round trips, refusals naming the field), status mapping, client
// deadlines, the metrics registry (families, values, `promtool check metrics`) and the server
// bootstrap's argument checks.
#include <sys/wait.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <regex>
#include <set>
#include <string>
#include <thread>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/common/version.h"
#include "services/common/convert.h"
#include "services/common/metrics.h"
#include "services/common/server.h"
#include "services/env/env_service.h"
#include "services/federation/federation_service.h"
#include "tests/integration/process_util.h"

namespace scfl::services {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
namespace pb = ::scfl::v1;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

#define EXPECT_REFUSED(expr, needle)                                              \
  do {                                                                            \
    const absl::Status _s = (expr).status();                                      \
    EXPECT_EQ(_s.code(), absl::StatusCode::kInvalidArgument) << _s;               \
    EXPECT_THAT(std::string(_s.message()), HasSubstr(needle));                    \
  } while (0)

TEST(ConvertMatrix, RoundTripIsBitExactAndColumnMajor) {
  nn::Matrix m(3, 2);
  m << 1.0, -2.5, 1e-30, 0.1, 3.0, -0.0;  // 1e-30 and 0.1: inexact in binary, float32 or double
  pb::Matrix p;
  ToProto(m, &p);
  EXPECT_EQ(p.rows(), 3);
  EXPECT_EQ(p.cols(), 2);
  ASSERT_EQ(p.data_size(), 6);
  EXPECT_EQ(p.data(1), static_cast<double>(nn::Scalar{1e-30}));  // (1, 0): column-major
  EXPECT_EQ(p.data(3), -2.5);    // (0, 1)
  absl::StatusOr<nn::Matrix> back = FromProto(p, "m", 3, 2);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(*back, m);
  EXPECT_TRUE(std::signbit((*back)(2, 1)));
  // "any" shape
  ASSERT_TRUE(FromProto(p, "m").ok());
  // An empty matrix.
  ToProto(nn::Matrix(0, 4), &p);
  absl::StatusOr<nn::Matrix> empty = FromProto(p, "m", 0, 4);
  ASSERT_TRUE(empty.ok()) << empty.status();
  EXPECT_EQ(empty->cols(), 4);
}

TEST(ConvertMatrix, RefusalsNameTheField) {
  pb::Matrix p;
  ToProto(nn::Matrix(nn::Matrix::Ones(50, 4)), &p);
  EXPECT_REFUSED(FromProto(p, "clients[2].rewards", 50, 5),
                 "clients[2].rewards: expected 50 x 5, got 50 x 4");
  EXPECT_REFUSED(FromProto(p, "x", -1, 3), "x: expected any x 3, got 50 x 4");
  p.add_data(1.0);
  EXPECT_REFUSED(FromProto(p, "obs"), "obs: 201 values for a 50 x 4 matrix");
  ToProto(nn::Matrix(nn::Matrix::Ones(2, 2)), &p);
  p.set_data(3, kNaN);
  EXPECT_REFUSED(FromProto(p, "obs", 2, 2), "obs: entry (1, 1) must be finite");
  p.set_data(3, kInf);
  EXPECT_REFUSED(FromProto(p, "obs", 2, 2), "obs: entry (1, 1) must be finite");
  p.set_rows(-2);
  p.set_cols(-2);
  EXPECT_REFUSED(FromProto(p, "obs"), "obs: negative shape");
}

TEST(ConvertVector, RoundTripAndRefusals) {
  nn::Vector v(4);
  v << 0.5, -1e9, 3.25, 7.0;
  pb::RewardStats holder;  // any message with a repeated double
  ToProto(v, holder.mutable_mean());
  ASSERT_EQ(holder.mean_size(), 4);
  absl::StatusOr<nn::Vector> back = FromProto(holder.mean(), "state", 4);
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(*back, v);
  // Overwrites, does not append.
  ToProto(nn::Vector(nn::Vector::Zero(2)), holder.mutable_mean());
  EXPECT_EQ(holder.mean_size(), 2);
  EXPECT_REFUSED(FromProto(holder.mean(), "state", 3), "state: expected 3 values, got 2");
  holder.set_mean(1, kNaN);
  EXPECT_REFUSED(FromProto(holder.mean(), "state"), "state[1]: must be finite");
}

TEST(ConvertRewardStats, RoundTripAndRefusals) {
  align::RewardStats s(3);
  Eigen::MatrixXd batch(4, 3);
  batch << 1, 2, 3, 4, 5, 6, -1, 0.5, 2, 8, 1, 0;
  ASSERT_TRUE(s.Update(batch).ok());
  pb::RewardStats p;
  ToProto(s, &p);
  EXPECT_EQ(p.count(), 4);
  absl::StatusOr<align::RewardStats> back = FromProto(p, "stats", 3);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->count(), 4);
  EXPECT_EQ(back->Mean(), s.Mean());
  EXPECT_EQ(back->M2(), s.M2());

  EXPECT_REFUSED(FromProto(p, "clients[1].stats", 5), "clients[1].stats.mean: expected 5 values");
  pb::RewardStats bad = p;
  bad.set_count(-1);
  EXPECT_REFUSED(FromProto(bad, "stats", 3), "stats.count: must be >= 0");
  bad = p;
  bad.set_m2(1, -0.5);
  EXPECT_REFUSED(FromProto(bad, "stats", 3), "stats.m2[1]: must be >= 0");
  bad = p;
  bad.set_mean(2, kInf);
  EXPECT_REFUSED(FromProto(bad, "stats", 3), "stats.mean[2]: must be finite");
  bad = p;
  bad.set_count(0);
  EXPECT_REFUSED(FromProto(bad, "stats", 3), "stats: count 0 with a non-zero mean or m2");
  // Empty statistics are fine.
  ToProto(align::RewardStats(3), &p);
  ASSERT_TRUE(FromProto(p, "stats", 3).ok());
}

// A fractional count (the GBS's ema memory, RewardStats::Decay) travels in `weight`, bit for bit,
// with `count` its floor; whole counts leave `weight` unset, as before the field existed.
TEST(ConvertRewardStats, FractionalCountsTravelInWeight) {
  align::RewardStats s(2);
  Eigen::MatrixXd batch(3, 2);
  batch << 1, 2, 3, 4, 5, 7;
  ASSERT_TRUE(s.Update(batch).ok());
  ASSERT_TRUE(s.Decay(0.9).ok());  // count 2.7
  pb::RewardStats p;
  ToProto(s, &p);
  EXPECT_EQ(p.count(), 2);
  EXPECT_EQ(p.weight(), 3 * 0.9);
  absl::StatusOr<align::RewardStats> back = FromProto(p, "global", 2);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->count(), 3 * 0.9);
  EXPECT_EQ(back->M2(), s.M2());
  EXPECT_EQ(back->Std(), s.Std());
  // Reusing the message for whole statistics clears the weight.
  ToProto(align::RewardStats(2), &p);
  EXPECT_EQ(p.weight(), 0.0);
  EXPECT_EQ(p.count(), 0);
  ToProto(s, &p);
  pb::RewardStats bad = p;
  bad.set_count(3);
  EXPECT_REFUSED(FromProto(bad, "global", 2), "global.weight: is 2.7 but count is 3");
  bad = p;
  bad.set_weight(-1);
  EXPECT_REFUSED(FromProto(bad, "global", 2), "global.weight: must be finite and > 0");
  bad.set_weight(kInf);
  EXPECT_REFUSED(FromProto(bad, "global", 2), "global.weight: must be finite and > 0");
}

TEST(ConvertRows, KpisEpisodeRoundAndDiagnosticsRoundTrip) {
  env::Kpis k{101.5, 0.75, 0.9, 0.125, 0.6};
  pb::Kpis pk;
  ToProto(k, &pk);
  const env::Kpis kb = FromProto(pk);
  EXPECT_EQ(kb.throughput_mbps, 101.5);
  EXPECT_EQ(kb.jfi_rate, 0.75);
  EXPECT_EQ(kb.coverage, 0.9);
  EXPECT_EQ(kb.min_qos_mbps, 0.125);
  EXPECT_EQ(kb.jfi_load, 0.6);

  experiment::EpisodeRow row;
  row.method = "scfl";
  row.seed = 18446744073709551615ULL;
  row.phase = "rural";
  row.episode = 5;
  row.episode_in_phase = 1;
  row.num_users = 20;
  row.kpis = k;
  row.total_reward = -3.5;
  row.energy_j = 1234.5;
  row.violations = 7;
  row.rounds = 4;
  pb::EpisodeSummary ps;
  ToProto(row, 20, &ps);
  EXPECT_EQ(ps.steps(), 20);
  const experiment::EpisodeRow rb = FromProto(ps);
  EXPECT_EQ(rb.method, row.method);
  EXPECT_EQ(rb.seed, row.seed);
  EXPECT_EQ(rb.phase, row.phase);
  EXPECT_EQ(rb.episode, 5);
  EXPECT_EQ(rb.episode_in_phase, 1);
  EXPECT_EQ(rb.num_users, 20);
  EXPECT_EQ(rb.kpis.jfi_load, 0.6);
  EXPECT_EQ(rb.total_reward, -3.5);
  EXPECT_EQ(rb.energy_j, 1234.5);
  EXPECT_EQ(rb.violations, 7);
  EXPECT_EQ(rb.rounds, 4);

  experiment::RoundSummary r;
  r.round = 41;
  r.client_ids = {0, 1};
  r.weights = {0.25, 0.75};
  r.cosines = {0.1, 0.9};
  r.client_grad_norms = {2.0, 3.0};
  r.conflicting_pairs = {3, 1};
  r.conflicts_resolved = {2, 0};
  r.g_agg_norm = 1.5;
  r.ewc_penalty = 0.01;
  r.ewc_grad_norm = 0.02;
  r.update_norm_before = 4.0;
  r.update_norm_after = 3.5;
  r.anchor_norms = {1.0};
  r.anchor_dot_before = {-0.5};
  r.anchor_dot_after = {0.0};
  r.num_projections = 1;
  r.step_norm = 3.5e-4;
  r.entropies = {1.9, 1.25};
  r.approx_kls = {1e-3, 3e-3};
  r.clip_fractions = {0.0, 0.375};
  r.objective_grad_norms = {{0.1, 0.2, 0.3, 0.4, 0.5}, {0.75}};
  pb::RoundSummary pr;
  ToProto(r, &pr);
  const experiment::RoundSummary b = FromProto(pr);
  EXPECT_EQ(b.round, 41);
  EXPECT_EQ(b.client_ids, r.client_ids);
  EXPECT_EQ(b.weights, r.weights);
  EXPECT_EQ(b.cosines, r.cosines);
  EXPECT_EQ(b.client_grad_norms, r.client_grad_norms);
  EXPECT_EQ(b.conflicting_pairs, r.conflicting_pairs);
  EXPECT_EQ(b.conflicts_resolved, r.conflicts_resolved);
  EXPECT_EQ(b.g_agg_norm, 1.5);
  EXPECT_EQ(b.ewc_penalty, 0.01);
  EXPECT_EQ(b.ewc_grad_norm, 0.02);
  EXPECT_EQ(b.update_norm_before, 4.0);
  EXPECT_EQ(b.update_norm_after, 3.5);
  EXPECT_EQ(b.anchor_norms, r.anchor_norms);
  EXPECT_EQ(b.anchor_dot_before, r.anchor_dot_before);
  EXPECT_EQ(b.anchor_dot_after, r.anchor_dot_after);
  EXPECT_EQ(b.num_projections, 1);
  EXPECT_EQ(b.step_norm, 3.5e-4);
  EXPECT_EQ(b.entropies, r.entropies);
  EXPECT_EQ(b.approx_kls, r.approx_kls);
  EXPECT_EQ(b.clip_fractions, r.clip_fractions);
  EXPECT_EQ(b.objective_grad_norms, r.objective_grad_norms);
  ASSERT_EQ(pr.objective_grad_norms_size(), 2);
  EXPECT_EQ(pr.objective_grad_norms(1).values_size(), 1);
  // A summary without diagnostics stays without them (no empty per-client entries appear).
  experiment::RoundSummary bare;
  bare.client_ids = {0};
  pb::RoundSummary pbare;
  ToProto(bare, &pbare);
  const experiment::RoundSummary bare_back = FromProto(pbare);
  EXPECT_TRUE(bare_back.entropies.empty());
  EXPECT_TRUE(bare_back.objective_grad_norms.empty());

  experiment::LocalDiagnostics d;
  d.client_id = 3;
  d.conflicting_pairs = 4;
  d.conflicts_resolved = 2;
  d.grad_norm = 0.5;
  d.objective_grad_norms = Eigen::VectorXd::LinSpaced(5, 0.1, 0.5);
  d.entropy = 1.9;
  d.approx_kl = 1e-3;
  d.clip_fraction = 0.2;
  d.num_samples = 64;
  pb::LocalDiagnostics pd;
  ToProto(d, &pd);
  EXPECT_EQ(pd.uav_id(), 3);
  absl::StatusOr<experiment::LocalDiagnostics> db = FromProto(pd, "diagnostics", 3);
  ASSERT_TRUE(db.ok()) << db.status();
  EXPECT_EQ(db->client_id, 3);
  EXPECT_EQ(db->conflicting_pairs, 4);
  EXPECT_EQ(db->conflicts_resolved, 2);
  EXPECT_EQ(db->grad_norm, 0.5);
  EXPECT_EQ(db->objective_grad_norms, d.objective_grad_norms);
  EXPECT_EQ(db->entropy, 1.9);
  EXPECT_EQ(db->approx_kl, 1e-3);
  EXPECT_EQ(db->clip_fraction, 0.2);
  EXPECT_EQ(db->num_samples, 64);
}

TEST(ConvertDiagnostics, RefusalsNameTheField) {
  experiment::LocalDiagnostics d;
  d.client_id = 1;
  d.objective_grad_norms = Eigen::VectorXd::Ones(5);
  pb::LocalDiagnostics p;
  ToProto(d, &p);
  ASSERT_TRUE(FromProto(p, "diagnostics", 1).ok());
  EXPECT_REFUSED(FromProto(p, "diagnostics", 2), "diagnostics.uav_id: expected 2, got 1");
  pb::LocalDiagnostics bad = p;
  bad.set_conflicting_pairs(-1);
  EXPECT_REFUSED(FromProto(bad, "diagnostics", 1), "diagnostics.conflicting_pairs: must be >= 0");
  bad = p;
  bad.set_conflicts_resolved(-3);
  EXPECT_REFUSED(FromProto(bad, "diagnostics", 1), "diagnostics.conflicts_resolved: must be >= 0");
  bad = p;
  bad.set_num_samples(-1);
  EXPECT_REFUSED(FromProto(bad, "diagnostics", 1), "diagnostics.num_samples: must be >= 0");
  bad = p;
  bad.set_grad_norm(kNaN);
  EXPECT_REFUSED(FromProto(bad, "diagnostics", 1), "diagnostics.grad_norm: must be finite");
  bad = p;
  bad.set_entropy(kInf);
  EXPECT_REFUSED(FromProto(bad, "diagnostics", 1), "diagnostics.entropy: must be finite");
  bad = p;
  bad.set_approx_kl(kNaN);
  EXPECT_REFUSED(FromProto(bad, "diagnostics", 1), "diagnostics.approx_kl");
  bad = p;
  bad.set_clip_fraction(-kInf);
  EXPECT_REFUSED(FromProto(bad, "diagnostics", 1), "diagnostics.clip_fraction");
  bad = p;
  bad.set_objective_grad_norms(4, kNaN);
  EXPECT_REFUSED(FromProto(bad, "diagnostics", 1), "diagnostics.objective_grad_norms[4]");
}

TEST(StatusMapping, EveryCodeAndMessageSurviveBothWays) {
  for (int c = 0; c <= 16; ++c) {
    const absl::Status s(static_cast<absl::StatusCode>(c), c == 0 ? "" : "t: expected 3, got 4");
    const grpc::Status g = ToGrpc(s);
    EXPECT_EQ(static_cast<int>(g.error_code()), c);
    if (c != 0) {
      EXPECT_EQ(g.error_message(), "t: expected 3, got 4");
    }
    const absl::Status back = FromGrpc(g);
    EXPECT_EQ(back, s);
  }
  EXPECT_EQ(ToGrpc(absl::InvalidArgumentError("x")).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(FromGrpc(grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED, "late")).code(),
            absl::StatusCode::kDeadlineExceeded);
}

// Issue 24: an error that echoes a long request is cut to kMaxErrorMessageBytes, names the
// whole length, keeps the start (the field) and never splits a UTF-8 character.
TEST(StatusMapping, LongMessagesAreCutNamingTheirLength) {
  const std::string exact(kMaxErrorMessageBytes, 'a');
  EXPECT_EQ(ToGrpc(absl::InvalidArgumentError(exact)).error_message(), exact);
  const std::string echo = "config: env.foo: unknown key in \"" + std::string(200000, 'x') + "\"";
  const grpc::Status g = ToGrpc(absl::InvalidArgumentError(echo));
  EXPECT_EQ(g.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_LE(g.error_message().size(), kMaxErrorMessageBytes);
  EXPECT_THAT(g.error_message(), ::testing::StartsWith("config: env.foo: unknown key"));
  EXPECT_THAT(g.error_message(), HasSubstr(absl::StrCat(echo.size(), " bytes in all")));
  // A cut inside a multi-byte character backs off to its first byte.
  std::string utf8(kMaxErrorMessageBytes - 129, 'b');
  for (int i = 0; i < 200; ++i) utf8 += "\xc3\xa9";  // U+00E9, 2 bytes
  const std::string cut = BoundedMessage(utf8);
  EXPECT_LE(cut.size(), kMaxErrorMessageBytes);
  const size_t dots = cut.find("...");
  ASSERT_NE(dots, std::string::npos);
  EXPECT_NE(static_cast<unsigned char>(cut[dots - 1]), 0xc3);  // no lone lead byte
  EXPECT_EQ((dots - (kMaxErrorMessageBytes - 129)) % 2, 0u);    // whole characters only
}

TEST(SetDeadline, SetsNowPlusTimeout) {
  grpc::ClientContext c;
  const auto before = std::chrono::system_clock::now();
  SetDeadline(&c, std::chrono::milliseconds(1500));
  const auto after = std::chrono::system_clock::now();
  EXPECT_GE(c.deadline(), before + std::chrono::milliseconds(1500));
  EXPECT_LE(c.deadline(), after + std::chrono::milliseconds(1500));
}

// ---------------------------------------------------------------------------------------------
// Metrics.

// Runs Debian's promtool on the text; returns its exit status and output.
std::pair<int, std::string> Promtool(const std::string& text) {
  const std::string path =
      (std::filesystem::path(::testing::TempDir()) / "scfl_metrics_common_test.prom").string();
  std::ofstream(path) << text;
  FILE* p = popen(("/usr/bin/promtool check metrics < " + path + " 2>&1").c_str(), "r");
  if (p == nullptr) return {-1, "popen failed"};
  std::string out;
  char buf[512];
  while (fgets(buf, sizeof buf, p) != nullptr) out += buf;
  const int status = pclose(p);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

void RecordOneOfEverything(Metrics* m) {
  pb::EpisodeSummary e;
  e.set_method("scfl");
  e.set_seed(7);
  e.set_phase("urban");
  e.set_episode(3);
  e.mutable_kpis()->set_throughput_mbps(250.5);
  e.mutable_kpis()->set_jfi_rate(0.75);
  e.mutable_kpis()->set_coverage(0.875);
  e.mutable_kpis()->set_min_qos_mbps(1.25);
  e.mutable_kpis()->set_jfi_load(0.5);
  e.set_total_reward(-12.5);
  e.set_energy_j(4000);
  e.set_violations(2);
  m->RecordEpisode(e, 1234.0);
  m->RecordEpisode(e, 1234.0);

  pb::RoundSummary r;
  for (int i = 0; i < 2; ++i) {
    r.add_client_ids(i);
    r.add_weights(i == 0 ? 0.25 : 0.75);
    r.add_client_grad_norms(1.0 + i);
    r.add_conflicting_pairs(3);
    r.add_conflicts_resolved(2);
    r.add_entropies(i == 0 ? 1.5 : 2.0);
    auto* norms = r.add_objective_grad_norms();
    for (double v : {1.0, 2.0, 3.0, 4.0, 5.0}) norms->add_values(v);
  }
  r.add_anchor_dot_before(-0.5);
  r.add_anchor_dot_before(0.25);
  r.add_anchor_dot_after(0.0);
  r.add_anchor_dot_after(0.25);
  r.set_num_projections(1);
  r.set_g_agg_norm(0.5);
  m->RecordRound("scfl", r);
  m->RecordRound("scfl", r);
  m->RecordTaskEnd("scfl", 1, 0);
  m->RecordCriticFit("scfl", 400.0, 300.0, {0.5, -0.25, 0.0, 0.125, 1.0});
  m->RecordEnvStep(3e-5);
  m->RecordEnvStep(2e-3);
  m->RecordRpc("EnvService", "Step", 1e-4, absl::StatusCode::kOk);
  m->RecordRpc("EnvService", "Step", 2e-4, absl::StatusCode::kInvalidArgument);
  m->StartLearners("scfl", 3, 2);
  m->RecordMembership("scfl", 2, false, 2);
  m->RecordMembership("scfl", 2, true, 3);
  m->RecordMembership("scfl", 2, false, 2);
}

TEST(Metrics, EveryFamilyIsRegisteredWithHelpAndPassesPromtool) {
  Metrics m;
  m.SetRun("runs/scfl-seed1/");
  RecordOneOfEverything(&m);
  const std::string text = m.Serialize();
  for (const char* family :
       {"scfl_build_info", "scfl_episode_throughput_bytes_per_second", "scfl_episode_jfi_rate",
        "scfl_episode_jfi_load", "scfl_episode_coverage_ratio",
        "scfl_episode_min_qos_bytes_per_second", "scfl_episode_reward",
        "scfl_episode_energy_joules", "scfl_episode_violations",
        "scfl_last_episode_throughput_bytes_per_second", "scfl_last_episode_jfi_rate",
        "scfl_last_episode_jfi_load", "scfl_last_episode_coverage_ratio",
        "scfl_last_episode_min_qos_bytes_per_second", "scfl_last_episode_reward",
        "scfl_last_episode_energy_joules", "scfl_last_episode_violations",
        "scfl_last_episode_index", "scfl_episodes_total", "scfl_run_steps_per_second",
        "scfl_federation_rounds_total", "scfl_stage1_conflicting_pairs_total",
        "scfl_stage1_objective_pairs_total", "scfl_stage1_projections_total",
        "scfl_stage3_projections_total", "scfl_stage3_anchor_dot_min",
        "scfl_cosine_weight", "scfl_client_grad_norm", "scfl_policy_entropy_nats",
        "scfl_critic_value_loss", "scfl_critic_explained_variance",
        "scfl_anchor_memory_size", "scfl_ewc_tasks",
        "scfl_task_ends_total", "scfl_env_steps_total", "scfl_env_step_duration_seconds",
        "scfl_rpc_duration_seconds", "scfl_rpc_errors_total", "scfl_learner_dropouts_total",
        "scfl_learner_rejoins_total", "scfl_learners_present", "scfl_learners_quorum"}) {
    EXPECT_THAT(text, HasSubstr(std::string("# HELP ") + family + " ")) << family;
    EXPECT_THAT(text, HasSubstr(std::string("# TYPE ") + family + " ")) << family;
  }
  // Every family has a help text.
  std::set<std::string> typed, helped;
  const std::regex type_re("# TYPE (\\S+) "), help_re("# HELP (\\S+) \\S");
  for (std::sregex_iterator it(text.begin(), text.end(), type_re), end; it != end; ++it) {
    typed.insert((*it)[1]);
  }
  for (std::sregex_iterator it(text.begin(), text.end(), help_re), end; it != end; ++it) {
    helped.insert((*it)[1]);
  }
  EXPECT_EQ(typed, helped);
  const auto [code, out] = Promtool(text);
  EXPECT_EQ(code, 0) << out << "\n" << text;
  EXPECT_EQ(out, "") << "promtool found problems";
}

TEST(Metrics, RecordedValuesAppearInTheExposition) {
  Metrics m;
  m.SetRun("runs/scfl-seed1/");
  RecordOneOfEverything(&m);
  const std::string text = m.Serialize();
  const std::string ep = "{method=\"scfl\",phase=\"urban\",run=\"scfl-seed1\",seed=\"7\"}";
  // Mbit/s are exported in bytes per second (x 125000).
  EXPECT_THAT(text, HasSubstr("scfl_last_episode_throughput_bytes_per_second" + ep + " 31312500"));
  EXPECT_THAT(text, HasSubstr("scfl_last_episode_min_qos_bytes_per_second" + ep + " 156250"));
  EXPECT_THAT(text, HasSubstr("scfl_last_episode_coverage_ratio" + ep + " 0.875"));
  EXPECT_THAT(text, HasSubstr("scfl_last_episode_reward" + ep + " -12.5"));
  EXPECT_THAT(text, HasSubstr("scfl_last_episode_energy_joules" + ep + " 4000"));
  EXPECT_THAT(text, HasSubstr("scfl_last_episode_index" + ep + " 3"));
  EXPECT_THAT(text, HasSubstr("scfl_episodes_total" + ep + " 2"));
  // Every episode is an observation of the histograms: none is lost between two scrapes.
  EXPECT_THAT(text, HasSubstr("scfl_episode_reward_count" + ep + " 2"));
  EXPECT_THAT(text, HasSubstr("scfl_episode_reward_sum" + ep + " -25"));
  EXPECT_THAT(text, HasSubstr("scfl_episode_coverage_ratio_bucket{method=\"scfl\",phase=\"urban\","
                              "run=\"scfl-seed1\",seed=\"7\",le=\"0.85\"} 0"));
  EXPECT_THAT(text, HasSubstr("scfl_episode_coverage_ratio_bucket{method=\"scfl\",phase=\"urban\","
                              "run=\"scfl-seed1\",seed=\"7\",le=\"0.9\"} 2"));
  EXPECT_THAT(text, HasSubstr("scfl_episode_violations_sum" + ep + " 4"));
  EXPECT_THAT(text, HasSubstr("scfl_run_steps_per_second{method=\"scfl\",run=\"scfl-seed1\"} 1234"));
  EXPECT_THAT(text, HasSubstr("scfl_federation_rounds_total{method=\"scfl\"} 2"));
  EXPECT_THAT(text, HasSubstr("scfl_stage1_conflicting_pairs_total{method=\"scfl\"} 12"));
  // K = 5 objectives: 10 pairs per client, 2 clients, 2 rounds.
  EXPECT_THAT(text, HasSubstr("scfl_stage1_objective_pairs_total{method=\"scfl\"} 40"));
  EXPECT_THAT(text, HasSubstr("scfl_stage1_projections_total{method=\"scfl\"} 8"));
  EXPECT_THAT(text, HasSubstr("scfl_stage3_projections_total{method=\"scfl\"} 2"));
  EXPECT_THAT(text, HasSubstr("scfl_stage3_anchor_dot_min{method=\"scfl\",when=\"before\"} -0.5"));
  EXPECT_THAT(text, HasSubstr("scfl_stage3_anchor_dot_min{method=\"scfl\",when=\"after\"} 0"));
  EXPECT_THAT(text, HasSubstr("scfl_cosine_weight{method=\"scfl\",uav=\"1\"} 0.75"));
  EXPECT_THAT(text, HasSubstr("scfl_client_grad_norm{method=\"scfl\",uav=\"0\"} 1"));
  EXPECT_THAT(text, HasSubstr("scfl_policy_entropy_nats{method=\"scfl\"} 1.75"));
  EXPECT_THAT(text, HasSubstr("scfl_critic_value_loss{method=\"scfl\",when=\"before\"} 400"));
  EXPECT_THAT(text, HasSubstr("scfl_critic_value_loss{method=\"scfl\",when=\"after\"} 300"));
  EXPECT_THAT(text,
              HasSubstr("scfl_critic_explained_variance{method=\"scfl\",objective=\"fair\"} -0.25"));
  EXPECT_THAT(text,
              HasSubstr("scfl_critic_explained_variance{method=\"scfl\",objective=\"qos\"} 1"));
  EXPECT_THAT(text, HasSubstr("scfl_anchor_memory_size{method=\"scfl\"} 1"));
  // Quorum and rejoin: every UAV's counters from the start, at 0 until it drops out.
  const std::string uav = "{method=\"scfl\",run=\"scfl-seed1\",uav=\"";
  EXPECT_THAT(text, HasSubstr("scfl_learner_dropouts_total" + uav + "0\"} 0"));
  EXPECT_THAT(text, HasSubstr("scfl_learner_dropouts_total" + uav + "2\"} 2"));
  EXPECT_THAT(text, HasSubstr("scfl_learner_rejoins_total" + uav + "1\"} 0"));
  EXPECT_THAT(text, HasSubstr("scfl_learner_rejoins_total" + uav + "2\"} 1"));
  EXPECT_THAT(text, HasSubstr("scfl_learners_present{method=\"scfl\",run=\"scfl-seed1\"} 2"));
  EXPECT_THAT(text, HasSubstr("scfl_learners_quorum{method=\"scfl\",run=\"scfl-seed1\"} 2"));
  EXPECT_THAT(text, HasSubstr("scfl_ewc_tasks{method=\"scfl\"} 0"));
  EXPECT_THAT(text, HasSubstr("scfl_task_ends_total{method=\"scfl\"} 1"));
  EXPECT_THAT(text, HasSubstr("scfl_env_steps_total 2"));
  EXPECT_THAT(text, HasSubstr("scfl_env_step_duration_seconds_count 2"));
  EXPECT_THAT(text, HasSubstr("scfl_env_step_duration_seconds_bucket{le=\"5e-05\"} 1"));
  // The RPC's name is the `rpc` label (`method` means a training method), the service its full
  // gRPC name.
  EXPECT_THAT(text, HasSubstr("scfl_rpc_duration_seconds_count{rpc=\"Step\","
                              "service=\"scfl.v1.EnvService\"} 2"));
  EXPECT_THAT(text, HasSubstr("scfl_rpc_errors_total{code=\"INVALID_ARGUMENT\",rpc=\"Step\","
                              "service=\"scfl.v1.EnvService\"} 1"));
  EXPECT_THAT(text, HasSubstr("scfl_build_info{commit=\"" + std::string(GitCommit()) +
                              "\",version=\"" + std::string(Version()) + "\"} 1"));
}

// A process exports only the families it recorded into (plus its build info): a learner or the
// federation has no env-step series, the driver no RPC series.
TEST(Metrics, OnlyRecordedFamiliesAreExported) {
  Metrics m;
  std::string text = m.Serialize();
  EXPECT_THAT(text, HasSubstr("scfl_build_info{"));
  EXPECT_THAT(text, Not(HasSubstr("scfl_env_steps_total")));
  EXPECT_THAT(text, Not(HasSubstr("scfl_env_step_duration_seconds")));
  EXPECT_THAT(text, Not(HasSubstr("scfl_rpc_duration_seconds")));
  EXPECT_THAT(text, Not(HasSubstr("scfl_episode_")));
  m.RecordRpc("scfl.v1.LearnerService", "Act", 1e-4, absl::StatusCode::kOk);
  text = m.Serialize();
  EXPECT_THAT(text, HasSubstr("scfl_rpc_duration_seconds_count{rpc=\"Act\","
                              "service=\"scfl.v1.LearnerService\"} 1"));
  EXPECT_THAT(text, Not(HasSubstr("scfl_env_steps_total")));
  EXPECT_THAT(text, Not(HasSubstr("scfl_rpc_errors_total{")));
}

// ---------------------------------------------------------------------------------------------
// Server bootstrap.

TEST(StartServer, RefusesBadArgumentsNamingThem) {
  Metrics m;
  absl::StatusOr<std::unique_ptr<RunningServer>> s = StartServer({"t", "localhost", -1}, {}, &m);
  EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(s.status().message()), HasSubstr("listen"));
  s = StartServer({"t", "127.0.0.1:70000", -1}, {}, &m);
  EXPECT_THAT(std::string(s.status().message()), HasSubstr("listen"));
  s = StartServer({"t", "127.0.0.1:0", -2}, {}, &m);
  EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(s.status().message()), HasSubstr("metrics_port"));
  s = StartServer({"t", "256.1.1.1:0", -1}, {}, &m);
  EXPECT_EQ(s.status().code(), absl::StatusCode::kUnavailable) << s.status();
}

// A generated service with every method unimplemented: a server needs one service to start (the
// reflection plugin, which used to be there in every server, is only added with --reflection).
class NoopEnvService final : public pb::EnvService::Service {};

TEST(StartServer, PicksFreePortsAndShutsDown) {
  Metrics m;
  NoopEnvService noop;
  absl::StatusOr<std::unique_ptr<RunningServer>> s =
      StartServer({"t", "127.0.0.1:0", 0}, {&noop}, &m);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_GT((*s)->port(), 0);
  EXPECT_GT((*s)->metrics_port(), 0);
  EXPECT_NE((*s)->port(), (*s)->metrics_port());
  EXPECT_EQ((*s)->address(), "127.0.0.1:" + std::to_string((*s)->port()));
  (*s)->Shutdown();
  (*s)->Shutdown();  // idempotent
  absl::StatusOr<std::unique_ptr<RunningServer>> none =
      StartServer({"t", "127.0.0.1:0", -1}, {&noop}, &m);
  ASSERT_TRUE(none.ok()) << none.status();
  EXPECT_EQ((*none)->metrics_port(), -1);
}

TEST(StartServer, ListensOnAUnixSocket) {
  Metrics m;
  const std::string path = ::testing::TempDir() + "/scfl_common_test.sock";
  std::remove(path.c_str());
  NoopEnvService noop;
  absl::StatusOr<std::unique_ptr<RunningServer>> s =
      StartServer({"t", "unix:" + path, -1}, {&noop}, &m);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_EQ((*s)->address(), "unix:" + path);
  // A client reaches it there.
  std::shared_ptr<grpc::Channel> channel =
      grpc::CreateChannel((*s)->address(), grpc::InsecureChannelCredentials());
  EXPECT_TRUE(channel->WaitForConnected(std::chrono::system_clock::now() + std::chrono::seconds(5)));
  (*s)->Shutdown();
  EXPECT_EQ(StartServer({"t", "unix:", -1}, {}, &m).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// Health checking answers for the server ("") and for each service's full name, which container
// HEALTHCHECKs and `scfl health --service` ask for; an unknown name is NOT_FOUND; after Shutdown
// nothing is SERVING.
TEST(StartServer, HealthAnswersSERVINGForEachServiceName) {
  Metrics m;
  EnvGrpcService env(nullptr, &m);
  absl::StatusOr<std::unique_ptr<RunningServer>> s = StartServer({"t", "127.0.0.1:0", -1}, {&env}, &m);
  ASSERT_TRUE(s.ok()) << s.status();
  const std::string address = (*s)->address();
  const auto timeout = std::chrono::seconds(5);
  EXPECT_EQ(CheckHealth(address, "", timeout).value_or("error"), "SERVING");
  EXPECT_EQ(CheckHealth(address, "scfl.v1.EnvService", timeout).value_or("error"), "SERVING");
  absl::StatusOr<std::string> unknown = CheckHealth(address, "scfl.v1.Nope", timeout);
  EXPECT_EQ(unknown.status().code(), absl::StatusCode::kNotFound) << unknown.status();
  EXPECT_THAT(std::string(unknown.status().message()), HasSubstr("scfl.v1.Nope"));
  (*s)->Shutdown();
  EXPECT_NE(CheckHealth(address, "scfl.v1.EnvService", std::chrono::milliseconds(300))
                .value_or("error"),
            "SERVING");
}

// An EnvApi whose Configure answers `next` (the rest is never called here).
class ScriptedEnv final : public EnvApi {
 public:
  absl::Status next;
  absl::Status Configure(const pb::ConfigureEnvRequest&, pb::ConfigureEnvResponse*) override {
    return next;
  }
  absl::Status Reset(const pb::ResetRequest&, pb::ResetResponse*) override { return next; }
  absl::Status Step(const pb::StepRequest&, pb::StepResponse*) override { return next; }
  absl::Status SetAbsent(const pb::SetAbsentRequest&, pb::SetAbsentResponse*) override { return next; }
  absl::Status GetState(const pb::GetStateRequest&, pb::GetStateResponse*) override { return next; }
  absl::Status GetSteps(const pb::GetStepsRequest&, pb::GetStepsResponse*) override { return next; }
  absl::Status EvaluateDeployment(const pb::EvaluateDeploymentRequest&,
                                  pb::EvaluateDeploymentResponse*) override {
    return next;
  }
};

// A service that answered a call with a server-side fault (here RESOURCE_EXHAUSTED, what an
// allocation failure under a memory cap gives) is NOT_SERVING, and so is the server as a whole,
// until its next OK call; a client fault (INVALID_ARGUMENT) changes nothing either way; another
// server (another service) sharing the registry keeps serving.
TEST(StartServer, HealthIsNotServingAfterAServerSideFaultUntilTheNextOkCall) {
  Metrics m;
  ScriptedEnv impl;
  EnvGrpcService env(&impl, &m);
  absl::StatusOr<std::unique_ptr<RunningServer>> s =
      StartServer({"t", "127.0.0.1:0", -1}, {&env}, &m);
  ASSERT_TRUE(s.ok()) << s.status();
  FederationService fed(nullptr);
  FederationGrpcService fed_grpc(&fed, &m);
  absl::StatusOr<std::unique_ptr<RunningServer>> other =
      StartServer({"t", "127.0.0.1:0", -1}, {&fed_grpc}, &m);
  ASSERT_TRUE(other.ok()) << other.status();
  const std::string address = (*s)->address();
  const auto timeout = std::chrono::seconds(5);
  auto health = [&](const std::string& at, const std::string& service) {
    return CheckHealth(at, service, timeout).value_or("error");
  };
  std::unique_ptr<pb::EnvService::Stub> stub = pb::EnvService::NewStub(
      grpc::CreateChannel(address, grpc::InsecureChannelCredentials()));
  auto configure = [&](absl::Status answer) {
    impl.next = std::move(answer);
    grpc::ClientContext context;
    SetDeadline(&context, timeout);
    pb::ConfigureEnvResponse response;
    return stub->Configure(&context, pb::ConfigureEnvRequest(), &response).error_code();
  };
  ASSERT_EQ(health(address, "scfl.v1.EnvService"), "SERVING");
  EXPECT_EQ(configure(absl::InvalidArgumentError("config: bad")), grpc::INVALID_ARGUMENT);
  EXPECT_EQ(health(address, "scfl.v1.EnvService"), "SERVING");
  EXPECT_EQ(configure(absl::ResourceExhaustedError("out of memory")), grpc::RESOURCE_EXHAUSTED);
  EXPECT_EQ(health(address, "scfl.v1.EnvService"), "NOT_SERVING");
  EXPECT_EQ(health(address, ""), "NOT_SERVING");
  EXPECT_FALSE(m.Serving("EnvService"));
  EXPECT_EQ(health((*other)->address(), "scfl.v1.FederationService"), "SERVING");
  EXPECT_EQ(health((*other)->address(), ""), "SERVING");
  EXPECT_EQ(configure(absl::InvalidArgumentError("config: bad")), grpc::INVALID_ARGUMENT);
  EXPECT_EQ(health(address, "scfl.v1.EnvService"), "NOT_SERVING");
  EXPECT_EQ(configure(absl::OkStatus()), grpc::OK);
  EXPECT_EQ(health(address, "scfl.v1.EnvService"), "SERVING");
  EXPECT_EQ(health(address, ""), "SERVING");
  EXPECT_EQ(configure(absl::InternalError("bug")), grpc::INTERNAL);
  EXPECT_EQ(health(address, ""), "NOT_SERVING");
  // Shut down: NOT_SERVING whatever a finishing call answers (the sink is removed first).
  (*other)->Shutdown();
  EXPECT_EQ(configure(absl::OkStatus()), grpc::OK);
  EXPECT_EQ(health(address, "scfl.v1.EnvService"), "SERVING");
  (*s)->Shutdown();
  EXPECT_NE(CheckHealth(address, "scfl.v1.EnvService", std::chrono::milliseconds(300))
                .value_or("error"),
            "SERVING");
}

// An open stream holds a handler thread until it ends or idles out, so a process serves at most
// max_open_streams streams at once and refuses one more at once (RESOURCE_EXHAUSTED naming the
// cap): while idle streams are held, unary calls still find a thread. (Without the cap, idle
// streams take every thread and a unary call is RESOURCE_EXHAUSTED until their idle timeout.)
TEST(StartServer, StreamsBeyondTheCapAreRefusedAtOnceAndUnaryCallsStillGetAThread) {
  Metrics m;
  FederationService fed(&m);
  FederationGrpcService fed_grpc(&fed, &m);
  ServeOptions options;
  options.name = "t";
  options.metrics_port = -1;
  options.limits.max_threads = 8;
  options.limits.max_open_streams = 3;
  absl::StatusOr<std::unique_ptr<RunningServer>> s = StartServer(options, {&fed_grpc}, &m);
  ASSERT_TRUE(s.ok()) << s.status();
  std::unique_ptr<pb::FederationService::Stub> stub = pb::FederationService::NewStub(
      grpc::CreateChannel((*s)->address(), grpc::InsecureChannelCredentials()));
  StreamWatchdog& watchdog = StreamWatchdog::Global();
  ASSERT_EQ(watchdog.open(), 0);
  // Twelve streams that never send, opened one by one: each is either held or refused before the
  // next is opened (waits bounded by 30 s; no timing is asserted).
  constexpr int kStreams = 12;
  std::vector<std::unique_ptr<grpc::ClientContext>> contexts;
  std::vector<std::unique_ptr<grpc::ClientReaderWriter<pb::CentralActRequest, pb::CentralActResponse>>>
      streams;
  const int64_t refused_before = watchdog.refused();
  for (int i = 0; i < kStreams; ++i) {
    contexts.push_back(std::make_unique<grpc::ClientContext>());
    SetDeadline(contexts.back().get(), std::chrono::seconds(120));
    streams.push_back(stub->CentralAct(contexts.back().get()));
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (watchdog.open() + (watchdog.refused() - refused_before) < i + 1 &&
           std::chrono::steady_clock::now() < until) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    ASSERT_EQ(watchdog.open() + (watchdog.refused() - refused_before), i + 1)
        << "stream " << i << " reached no handler (every thread taken)";
  }
  EXPECT_EQ(watchdog.open(), 3);
  EXPECT_EQ(watchdog.refused() - refused_before, kStreams - 3);
  // A unary call is served while the three streams are held.
  {
    grpc::ClientContext context;
    SetDeadline(&context, std::chrono::seconds(10));
    pb::FederationStatus status;
    const grpc::Status answered = stub->GetStatus(&context, {}, &status);
    EXPECT_TRUE(answered.ok()) << answered.error_code() << " " << answered.error_message();
  }
  // The refused streams ended RESOURCE_EXHAUSTED naming the cap; the held ones end OK when their
  // client closes them.
  int refused = 0;
  for (int i = 0; i < kStreams; ++i) {
    streams[i]->WritesDone();
    const grpc::Status ended = streams[i]->Finish();
    if (ended.error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED) {
      ++refused;
      EXPECT_THAT(ended.error_message(), HasSubstr("CentralAct: 3 streams are open"));
    } else {
      EXPECT_TRUE(ended.ok()) << ended.error_code() << " " << ended.error_message();
    }
  }
  EXPECT_EQ(refused, kStreams - 3);
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  while (watchdog.open() > 0 && std::chrono::steady_clock::now() < until) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  EXPECT_EQ(watchdog.open(), 0);
}

TEST(ServerMemoryQuota, IsTwoLargestMessagesPlus64MiBAndAtLeast256MiB) {
  ChannelLimits limits;
  limits.max_message_bytes = 64ll << 20;
  EXPECT_EQ(ServerMemoryQuotaBytes(limits), 256ll << 20);  // 2 x 64 + 64 MiB is less
  limits.max_message_bytes = 200ll << 20;
  EXPECT_EQ(ServerMemoryQuotaBytes(limits), 464ll << 20);
  limits.max_buffered_bytes = 32ll << 20;
  EXPECT_EQ(ServerMemoryQuotaBytes(limits), 32ll << 20);
}

// With a final-scrape wait, an endpoint that is being scraped waits (up to the wait) for one more
// scrape before it goes; one that nobody scrapes goes at once.
TEST(MetricsEndpoint, WaitsForAFinalScrapeOnlyWhenScraped) {
  Metrics m;
  MetricsEndpoint::SetFinalScrapeWait(std::chrono::milliseconds(3000));
  {
    auto e = MetricsEndpoint::Start("127.0.0.1", 0, &m);
    ASSERT_TRUE(e.ok()) << e.status();
    const auto t0 = std::chrono::steady_clock::now();
    e->reset();
    EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::milliseconds(1500));
  }
  {
    auto e = MetricsEndpoint::Start("127.0.0.1", 0, &m);
    ASSERT_TRUE(e.ok()) << e.status();
    const int port = (*e)->port();
    auto get = [port] { return !testing_util::HttpGet(port, "/metrics").empty(); };
    ASSERT_TRUE(get());
    EXPECT_EQ((*e)->scrapes(), 1);
    // A scraper that comes back after 500 ms: the destructor waits for it, not for the 3 s.
    std::thread scraper([&] {
      std::this_thread::sleep_for(std::chrono::milliseconds(500));
      get();
    });
    const auto t0 = std::chrono::steady_clock::now();
    e->reset();
    const auto waited = std::chrono::steady_clock::now() - t0;
    scraper.join();
    EXPECT_GE(waited, std::chrono::milliseconds(400));
    EXPECT_LT(waited, std::chrono::milliseconds(2500));
  }
  MetricsEndpoint::SetFinalScrapeWait(std::chrono::milliseconds(0));
}

}  // namespace
}  // namespace scfl::services
