#include "core/baselines/maddpg_replay.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "core/nn/serialize.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace scfl::baselines {
namespace {

using nn::Matrix;
using nn::Vector;

constexpr int kAgents = 2, kObs = 3, kState = 4, kActions = 5;

// Transition number k: every entry is a distinct function of k, so any mix-up shows.
MaddpgTransition Numbered(int k) {
  MaddpgTransition t;
  t.state = Vector::LinSpaced(kState, k, k + 0.3);
  t.next_state = Vector::LinSpaced(kState, -k, -k - 0.3);
  t.obs.resize(kObs, kAgents);
  t.next_obs.resize(kObs, kAgents);
  for (int i = 0; i < kAgents; ++i) {
    for (int f = 0; f < kObs; ++f) {
      t.obs(f, i) = 100.0 * k + 10.0 * i + f;
      t.next_obs(f, i) = -(100.0 * k + 10.0 * i + f);
    }
  }
  t.actions = {k % kActions, (k + 2) % kActions};
  t.reward = 0.5 * k;
  t.done = k % 2 == 1;
  return t;
}

void ExpectColumnIs(const MaddpgBatch& batch, int col, int k) {
  const MaddpgTransition t = Numbered(k);
  EXPECT_EQ(batch.state.col(col), t.state);
  EXPECT_EQ(batch.next_state.col(col), t.next_state);
  for (int i = 0; i < kAgents; ++i) {
    EXPECT_EQ(batch.obs[i].col(col), t.obs.col(i));
    EXPECT_EQ(batch.next_obs[i].col(col), t.next_obs.col(i));
    EXPECT_EQ(batch.actions[i][col], t.actions[i]);
  }
  EXPECT_EQ(batch.reward(col), t.reward);
  EXPECT_EQ(batch.done(col), t.done ? 1.0 : 0.0);
}

MaddpgReplayBuffer MakeBuffer(int capacity) {
  absl::StatusOr<MaddpgReplayBuffer> buffer =
      MaddpgReplayBuffer::Create(capacity, kAgents, kObs, kState, kActions);
  EXPECT_TRUE(buffer.ok());
  return *std::move(buffer);
}

TEST(MaddpgReplayTest, RingOverwritesTheOldest) {
  MaddpgReplayBuffer buffer = MakeBuffer(3);
  for (int k = 0; k < 5; ++k) ASSERT_TRUE(buffer.Add(Numbered(k)).ok());
  EXPECT_EQ(buffer.size(), 3);
  // Columns: 0 <- 3, 1 <- 4, 2 <- 2.
  const MaddpgBatch batch = buffer.Gather({0, 1, 2});
  ExpectColumnIs(batch, 0, 3);
  ExpectColumnIs(batch, 1, 4);
  ExpectColumnIs(batch, 2, 2);
}

TEST(MaddpgReplayTest, SamplingIsSeededAndUniform) {
  MaddpgReplayBuffer buffer = MakeBuffer(10);
  for (int k = 0; k < 10; ++k) ASSERT_TRUE(buffer.Add(Numbered(k)).ok());
  Rng a(1), b(1);
  const MaddpgBatch x = buffer.Sample(50, a), y = buffer.Sample(50, b);
  EXPECT_EQ(x.state, y.state);
  EXPECT_EQ(x.reward, y.reward);
  // Each of 10 transitions drawn 20000 times in 200000: counts within 5 sd of 20000.
  std::vector<int> count(10, 0);
  Rng rng(2);
  const MaddpgBatch big = buffer.Sample(200000, rng);
  for (int c = 0; c < big.size(); ++c) ++count[static_cast<int>(big.reward(c) / 0.5)];
  const double sd = std::sqrt(200000 * 0.1 * 0.9);
  for (int k = 0; k < 10; ++k) EXPECT_NEAR(count[k], 20000, 5 * sd) << "transition " << k;
}

TEST(MaddpgReplayTest, RejectsMalformedTransitions) {
  MaddpgReplayBuffer buffer = MakeBuffer(4);
  MaddpgTransition t = Numbered(0);
  t.state.resize(kState + 1);
  EXPECT_FALSE(buffer.Add(t).ok());
  t = Numbered(0);
  t.next_obs.resize(kObs, kAgents + 1);
  EXPECT_FALSE(buffer.Add(t).ok());
  t = Numbered(0);
  t.actions[1] = kActions;
  EXPECT_FALSE(buffer.Add(t).ok());
  t = Numbered(0);
  t.actions.pop_back();
  EXPECT_FALSE(buffer.Add(t).ok());
  t = Numbered(0);
  t.reward = std::nan("");
  EXPECT_FALSE(buffer.Add(t).ok());
  EXPECT_EQ(buffer.size(), 0);
  EXPECT_FALSE(MaddpgReplayBuffer::Create(0, kAgents, kObs, kState, kActions).ok());
}

TEST(MaddpgReplayTest, SerialisationRoundTripsAndValidates) {
  MaddpgReplayBuffer buffer = MakeBuffer(4);
  for (int k = 0; k < 6; ++k) ASSERT_TRUE(buffer.Add(Numbered(k)).ok());
  std::string bytes;
  buffer.AppendTo(&bytes);
  bytes += "tail";

  MaddpgReplayBuffer copy = MakeBuffer(4);
  std::string_view in = bytes;
  ASSERT_TRUE(copy.ReadFrom(&in).ok());
  EXPECT_EQ(in, "tail");
  EXPECT_EQ(copy.size(), 4);
  std::string again;
  copy.AppendTo(&again);
  EXPECT_EQ(again + "tail", bytes);
  // The ring position survives: the next Add overwrites the same column in both.
  ASSERT_TRUE(buffer.Add(Numbered(7)).ok());
  ASSERT_TRUE(copy.Add(Numbered(7)).ok());
  std::string a, b;
  buffer.AppendTo(&a);
  copy.AppendTo(&b);
  EXPECT_EQ(a, b);

  MaddpgReplayBuffer other = MakeBuffer(5);  // another capacity
  std::string_view in2 = bytes;
  EXPECT_FALSE(other.ReadFrom(&in2).ok());
  EXPECT_EQ(in2.size(), bytes.size());
  std::string_view truncated = std::string_view(bytes).substr(0, bytes.size() / 2);
  MaddpgReplayBuffer fresh = MakeBuffer(4);
  EXPECT_FALSE(fresh.ReadFrom(&truncated).ok());
  EXPECT_EQ(fresh.size(), 0);
}

// AppendTo writes each stored matrix itself (no per-entry appends, no flattened copy): its bytes
// are those of the generic writer, nn::AppendVector of the flattened columns, spelled out here as
// AppendTo wrote them before; -0.0 and a subnormal float included.
TEST(MaddpgReplayTest, ColumnsAppendLikeAppendVector) {
  MaddpgReplayBuffer buffer = MakeBuffer(4);
  std::vector<MaddpgTransition> stored;  // column c holds stored[c]
  for (int k = 0; k < 3; ++k) stored.push_back(Numbered(k));
  stored[1].state(0) = -0.0;
  stored[1].state(1) = std::numeric_limits<nn::Scalar>::denorm_min();
  stored[2].next_obs(1, 0) = -std::numeric_limits<nn::Scalar>::min() / 8;
  for (const MaddpgTransition& t : stored) ASSERT_TRUE(buffer.Add(t).ok());
  std::string bytes = "head";
  buffer.AppendTo(&bytes);

  const int n = static_cast<int>(stored.size());
  Matrix states(kState, n), next_states(kState, n), obs(kObs * kAgents, n),
      next_obs(kObs * kAgents, n), actions(kAgents, n);
  Vector rewards(n), dones(n);
  for (int c = 0; c < n; ++c) {
    states.col(c) = stored[c].state;
    next_states.col(c) = stored[c].next_state;
    obs.col(c) = Eigen::Map<const Vector>(stored[c].obs.data(), kObs * kAgents);
    next_obs.col(c) = Eigen::Map<const Vector>(stored[c].next_obs.data(), kObs * kAgents);
    for (int i = 0; i < kAgents; ++i) actions(i, c) = stored[c].actions[i];
    rewards(c) = stored[c].reward;
    dones(c) = stored[c].done ? 1.0 : 0.0;
  }
  auto flat = [](const Matrix& m) { return Vector(Eigen::Map<const Vector>(m.data(), m.size())); };
  std::string expected = "head";
  nn::AppendString(&expected, "scfl.MaddpgReplay.v1");
  for (int v : {4, kAgents, kObs, kState, kActions, n, n}) nn::AppendInt(&expected, v);
  for (const Matrix* m : {&states, &next_states, &obs, &next_obs, &actions}) {
    nn::AppendVector(&expected, flat(*m));
  }
  nn::AppendVector(&expected, rewards);
  nn::AppendVector(&expected, dones);
  EXPECT_EQ(bytes, expected);
  EXPECT_LE(bytes.size() - 4, buffer.AppendedBytesBound());
}

std::string Bytes(const MaddpgReplayBuffer& b) {
  std::string out;
  b.AppendTo(&out);
  return out;
}

// The replay log: the records of every transition ever added, of which the buffer is the last
// `capacity`, rebuild the buffer bit for bit (its bytes and where each transition sits), however
// often the ring has wrapped and from whichever first record the log starts.
TEST(MaddpgReplayTest, RecordsOfEveryTransitionRebuildTheRing) {
  MaddpgReplayBuffer buffer = MakeBuffer(4);
  std::string log;
  for (int k = 0; k < 11; ++k) {
    ASSERT_TRUE(buffer.Add(Numbered(k)).ok());
    EXPECT_EQ(buffer.added(), k + 1);
    buffer.AppendRecords(buffer.added() - 1, &log);
    EXPECT_EQ(log.size(), (k + 1) * buffer.record_bytes());
    // The whole log, and just the records the ring holds.
    const size_t held = static_cast<size_t>(k + 1 - std::min(k + 1, 4)) * buffer.record_bytes();
    for (const size_t skip : {size_t{0}, held}) {
      SCOPED_TRACE(::testing::Message() << "after " << k + 1 << ", skipping " << skip << " bytes");
      MaddpgReplayBuffer rebuilt = MakeBuffer(4);
      ASSERT_TRUE(rebuilt.ReadRecords(std::string_view(log).substr(skip), buffer.added()).ok());
      EXPECT_EQ(Bytes(rebuilt), Bytes(buffer));
      EXPECT_EQ(rebuilt.added(), buffer.added());
      EXPECT_EQ(rebuilt.size(), buffer.size());
      // The same draws from the same columns.
      Rng a(3), b(3);
      EXPECT_EQ(rebuilt.Sample(8, a).reward, buffer.Sample(8, b).reward);
    }
  }
  // The same records as AppendRecords of the buffer's stored ones, oldest first.
  std::string stored;
  buffer.AppendRecords(buffer.added() - buffer.size(), &stored);
  EXPECT_EQ(stored, log.substr(log.size() - 4 * buffer.record_bytes()));
  EXPECT_EQ(buffer.record_bytes(), 8u * (2 * kState + 2 * kAgents * kObs + kAgents + 2));
}

TEST(MaddpgReplayTest, ReadFromNumbersTheRingAsIfFilledFromEmpty) {
  for (int n : {3, 4, 6, 9}) {
    MaddpgReplayBuffer buffer = MakeBuffer(4);
    for (int k = 0; k < n; ++k) ASSERT_TRUE(buffer.Add(Numbered(k)).ok());
    std::string_view in;
    const std::string bytes = Bytes(buffer);
    in = bytes;
    MaddpgReplayBuffer read = MakeBuffer(4);
    ASSERT_TRUE(read.ReadFrom(&in).ok());
    // Not the count (9 > 4 + 1), but the same column for the next transition and the same size.
    EXPECT_EQ(read.added() % 4, buffer.added() % 4);
    EXPECT_EQ(read.added(), n < 4 ? n : 4 + n % 4);
    std::string a, b;
    read.AppendRecords(read.added() - read.size(), &a);
    buffer.AppendRecords(buffer.added() - buffer.size(), &b);
    EXPECT_EQ(a, b);
  }
}

TEST(MaddpgReplayTest, ReadRecordsRefusesBadRecordsAndChangesNothing) {
  MaddpgReplayBuffer buffer = MakeBuffer(4);
  for (int k = 0; k < 6; ++k) ASSERT_TRUE(buffer.Add(Numbered(k)).ok());
  std::string log;
  buffer.AppendRecords(buffer.added() - buffer.size(), &log);
  MaddpgReplayBuffer target = MakeBuffer(4);
  ASSERT_TRUE(target.Add(Numbered(42)).ok());
  const std::string before = Bytes(target);
  auto refused = [&](std::string_view records, int64_t total, const char* why) {
    const absl::Status s = target.ReadRecords(records, total);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << why;
    EXPECT_THAT(std::string(s.message()), ::testing::HasSubstr(why));
    EXPECT_EQ(Bytes(target), before);
    EXPECT_EQ(target.added(), 1);
  };
  refused(std::string_view(log).substr(0, log.size() - 1), 6, "truncated");
  refused(std::string_view(log).substr(buffer.record_bytes()), 6, "needs its last 4");
  refused(log, -1, "negative");
  const size_t r = buffer.record_bytes();
  std::string bad = log;
  const double nan = std::numeric_limits<double>::quiet_NaN(), seven = 7, half = 0.5;
  std::memcpy(bad.data() + 2 * r, &nan, 8);  // record 2's first state entry
  refused(bad, 6, "record 2");
  bad = log;
  std::memcpy(bad.data() + r + 8 * (kState + kAgents * kObs), &seven, 8);  // record 1's action 0
  refused(bad, 6, "action 0 is 7");
  bad = log;
  std::memcpy(bad.data() + 4 * r - 8, &half, 8);  // record 3's done
  refused(bad, 6, "done is 0.5");
}

}  // namespace
}  // namespace scfl::baselines
