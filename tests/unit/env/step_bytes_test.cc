// The env's bytes, pinned: a digest (FNV-1a 64 over the IEEE-754 bits) of everything a step
// produces — the network snapshot (rx_mw, total_mw, serving, sinr, rate_bps, loads), the KPIs, the
// reward vectors, the counterfactual KPIs, the observations, the state, the energies and the
// violation counts — over 60 steps of random actions, for M from 1 to 203 (every remainder mod 4,
// which decides which users Eigen's vectorised exp/log reach and which the scalar std:: ones), the
// three phases and environments, the three reward schemes, both load credits and the GBS map.
//
// The expected digests were captured from the env before the issue-22 speed-up (0e54a1c's
// core/env); the speed-up must not change one bit (runs' episodes.csv / rounds.jsonl /
// evaluations.csv byte-identical). A failure prints the digest found: a deliberate change of the
// model updates it here, with the reason in the commit.
#include <cstdint>
#include <cstring>
#include <ostream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "core/common/random.h"
#include "core/env/swarm_env.h"
#include "core/env/task_chain.h"

namespace scfl::env {
namespace {

class Digest {
 public:
  void Add(double v) {
    uint64_t bits;
    std::memcpy(&bits, &v, sizeof bits);
    Add64(bits);
  }
  void Add(int v) { Add64(static_cast<uint64_t>(static_cast<int64_t>(v))); }
  template <typename Derived>
  void Add(const Eigen::DenseBase<Derived>& x) {
    for (Eigen::Index j = 0; j < x.cols(); ++j)
      for (Eigen::Index i = 0; i < x.rows(); ++i) Add(static_cast<double>(x(i, j)));
  }
  void Add(const std::vector<int>& x) {
    for (int v : x) Add(v);
  }
  void Add(const Kpis& k) {
    Add(k.throughput_mbps);
    Add(k.jfi_rate);
    Add(k.coverage);
    Add(k.min_qos_mbps);
    Add(k.jfi_load);
  }
  uint64_t value() const { return h_; }

 private:
  void Add64(uint64_t bits) {
    for (int b = 0; b < 8; ++b) {
      h_ ^= (bits >> (8 * b)) & 0xff;
      h_ *= 1099511628211ULL;
    }
  }
  uint64_t h_ = 1469598103934665603ULL;
};

void AddStep(const SwarmEnv& env, Digest* d) {
  const NetworkSnapshot& s = env.snapshot();
  d->Add(s.rx_mw);
  d->Add(s.total_mw);
  d->Add(s.serving);
  d->Add(s.sinr);
  d->Add(s.rate_bps);
  d->Add(s.loads);
  d->Add(s.noise_mw);
  const StepResult& r = env.last();
  d->Add(r.kpis);
  d->Add(r.rewards);
  d->Add(r.total_reward);
  d->Add(r.observations);
  d->Add(r.state);
  d->Add(r.energy_j);
  d->Add(r.violations_boundary);
  d->Add(r.violations_collision);
  const auto& cf = env.reward_model().counterfactuals();
  const auto& p = env.config().reward;
  if (p.scheme == RewardScheme::kDifference || p.load_credit == LoadCredit::kDifference) {
    for (int i = 0; i < env.num_uavs(); ++i) {
      d->Add(cf.without(i));
      d->Add(cf.min_rate_bps(i));
    }
  }
}

struct Case {
  const char* name;
  RewardScheme scheme;
  LoadCredit credit;
  int global_grid;
  uint64_t expected;
};

// One digest over every M and phase for one reward configuration.
uint64_t RunCase(const Case& k) {
  Digest d;
  for (int m : {1, 2, 3, 4, 5, 6, 7, 37, 40, 101, 140, 141, 203}) {
    for (int phase = 0; phase < 3; ++phase) {
      SwarmConfig c;
      c.reward.scheme = k.scheme;
      c.reward.load_credit = k.credit;
      c.obs_global_grid = k.global_grid;
      // UAVs close together and near a corner, so that C1-C3 are hit and users move between them.
      if (phase == 1) c.initial_xy = {{100, 100}, {130, 100}, {100, 130}, {130, 130}};
      SwarmEnv env(c);
      const PhaseSpec spec = phase == 0   ? UrbanPhase(m, 1)
                             : phase == 1 ? SuburbanPhase(m, 1)
                                          : RuralPhase(m, 1);
      EXPECT_TRUE(env.Reset(1000 + m * 3 + phase, spec).ok());
      AddStep(env, &d);
      Rng rng(77 + m + phase);
      std::vector<int> actions(c.num_uavs);
      for (int t = 0; t < 60; ++t) {
        for (auto& a : actions) a = static_cast<int>(rng.UniformInt(kNumActions));
        EXPECT_TRUE(env.Step(actions).ok());
        AddStep(env, &d);
      }
    }
  }
  return d.value();
}

void PrintTo(const Case& k, std::ostream* os) { *os << k.name; }

class StepBytes : public ::testing::TestWithParam<Case> {};

TEST_P(StepBytes, DigestOfSixtyStepsIsPinned) {
  const Case& k = GetParam();
  const uint64_t found = RunCase(k);
  EXPECT_EQ(found, k.expected) << k.name << ": digest 0x" << std::hex << found;
}

INSTANTIATE_TEST_SUITE_P(
    Schemes, StepBytes,
    ::testing::Values(
        Case{"difference", RewardScheme::kDifference, LoadCredit::kShared, 0, 0x4c3c559de825dd3aULL},
        Case{"local", RewardScheme::kLocal, LoadCredit::kShared, 0, 0xdb8a37daf694b014ULL},
        Case{"team_grid4", RewardScheme::kTeam, LoadCredit::kShared, 4, 0x4d5161a2eebc560eULL},
        Case{"local_credit_grid3", RewardScheme::kLocal, LoadCredit::kDifference, 3,
             0x3058719e52968709ULL},
        Case{"difference_credit_grid1", RewardScheme::kDifference, LoadCredit::kDifference, 1,
             0x271841287cbe9e06ULL}),
    [](const ::testing::TestParamInfo<Case>& info) { return std::string(info.param.name); });

}  // namespace
}  // namespace scfl::env
