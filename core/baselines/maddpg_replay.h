// The replay buffer of Fed-MADDPG (Lowe et al. 2017; SPEC 8): a ring of joint transitions
// (s, o_1..o_N, a_1..a_N, r, s', o'_1..o'_N, done) with seeded uniform sampling (with replacement).
//
// Storage is allocated once, at construction, for `capacity` transitions (column t of each matrix is
// one transition), so Add and Sample never allocate beyond the sampled batch, and SampleInto into a
// batch of the same size allocates nothing (Fed-MADDPG's per-step update reuses one).
#ifndef SCFL_CORE_BASELINES_MADDPG_REPLAY_H_
#define SCFL_CORE_BASELINES_MADDPG_REPLAY_H_

#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/random.h"
#include "core/nn/types.h"

namespace scfl::baselines {

// One joint step of the swarm, as the GBS stores it.
struct MaddpgTransition {
  nn::Vector state;          // s(t), global state
  nn::Matrix obs;            // obs_dim x N, column i = o_i(t) (the env's StepResult layout)
  std::vector<int> actions;  // a_i(t), N entries in [0, num_actions)
  nn::Scalar reward = 0.0;   // r(t): the scalarised normalised team reward
  nn::Vector next_state;     // s(t+1)
  nn::Matrix next_obs;       // obs_dim x N, o_i(t+1)
  bool done = false;         // s(t+1) is terminal: no bootstrap (pass false at a time-limit cut)
};

// A sampled minibatch, one transition per column.
struct MaddpgBatch {
  nn::Matrix state;                          // state_dim x B
  std::vector<nn::Matrix> obs;               // N of obs_dim x B
  std::vector<std::vector<int>> actions;     // N of B
  nn::Vector reward;                         // B
  nn::Matrix next_state;                     // state_dim x B
  std::vector<nn::Matrix> next_obs;          // N of obs_dim x B
  nn::Vector done;                           // B, 1 terminal / 0 not
  int size() const { return static_cast<int>(reward.size()); }
};

class MaddpgReplayBuffer {
 public:
  // Returns an empty buffer, or InvalidArgument unless capacity, num_agents, obs_dim, state_dim >= 1
  // and num_actions >= 1.
  static absl::StatusOr<MaddpgReplayBuffer> Create(int capacity, int num_agents, int obs_dim,
                                                   int state_dim, int num_actions);

  // Stores t, overwriting the oldest transition once full. Returns InvalidArgument (and stores
  // nothing) on a wrong size, an action outside [0, num_actions) or a non-finite entry.
  absl::Status Add(const MaddpgTransition& t);

  // Returns batch_size transitions drawn uniformly with replacement (batch_size UniformInt draws).
  // REQUIRES: size() >= 1, batch_size >= 1.
  MaddpgBatch Sample(int batch_size, Rng& rng) const;
  // The same draws and the same batch, written into *batch (resized as needed; nothing is allocated
  // when it already holds a batch of this size). REQUIRES: as Sample; batch != nullptr.
  void SampleInto(int batch_size, Rng& rng, MaddpgBatch* batch) const;

  // Returns the batch of the stored transitions at `indices` (each in [0, size())), in that order.
  MaddpgBatch Gather(const std::vector<int>& indices) const;
  // The same, written into *batch (resized as needed). REQUIRES: batch != nullptr.
  void GatherInto(const std::vector<int>& indices, MaddpgBatch* batch) const;

  int size() const { return size_; }
  int capacity() const { return capacity_; }
  int num_agents() const { return num_agents_; }
  int obs_dim() const { return obs_dim_; }
  int state_dim() const { return state_dim_; }

  // Appends the whole buffer (dimensions, ring position, the stored transitions) to *out.
  void AppendTo(std::string* out) const;
  // An upper bound on the bytes AppendTo appends (to reserve once: 8 bytes per stored number, plus
  // the tags and headers).
  size_t AppendedBytesBound() const;
  // Reads a buffer written by AppendTo from the front of *in, advancing it. Returns InvalidArgument
  // on truncation, a malformed item or dimensions that differ from this buffer's; nothing changes
  // then (neither *this nor *in). The transitions read are numbered as added() says.
  absl::Status ReadFrom(std::string_view* in);

  // The transitions as a tape: Add gives the transition it stores the number added() and then
  // increments it, and transition g is in column g % capacity, so the buffer holds the transitions
  // [added() - size(), added()) and size() == min(added(), capacity) always. A new buffer starts at
  // 0; one read by ReadFrom (which records only the ring: size and next column) numbers its
  // transitions as though it had been filled from empty: added() = size() when it is not full,
  // capacity + next column when it is. Not part of AppendTo's bytes (checkpoints are unchanged);
  // the replay log of a run folder (core/experiment/resume.h) counts on it.
  int64_t added() const { return added_; }

  // A transition as one record of a replay log: state, the N observations (o_1 .. o_N), the N
  // actions, reward, next state, the N next observations, done (1 or 0), each entry as the 8
  // little-endian bytes of the double it widens to (as AppendTo writes them): record_bytes() bytes.
  size_t record_bytes() const;
  // Appends the records of the transitions [from, added()) to *out, oldest first.
  // REQUIRES: added() - size() <= from <= added() (they are still stored).
  void AppendRecords(int64_t from, std::string* out) const;
  // Replaces the contents by the transitions of `records` (records of this buffer's dimensions,
  // oldest first) numbered so that the last is total - 1: the last min(total, capacity) of them are
  // stored, through Add, from the empty ring, so the buffer is the one that had those transitions
  // added in that order (and added() == total). Returns InvalidArgument, and changes nothing, when
  // total < 0, records.size() is not a whole number of records, there are fewer than
  // min(total, capacity) records, or one is malformed (Add's checks: NaN or Inf, an action out of
  // range); the message says which record.
  absl::Status ReadRecords(std::string_view records, int64_t total);

 private:
  MaddpgReplayBuffer(int capacity, int num_agents, int obs_dim, int state_dim, int num_actions);

  int capacity_, num_agents_, obs_dim_, state_dim_, num_actions_;
  int size_ = 0;  // stored transitions; they occupy columns [0, size_)
  int next_ = 0;  // column the next Add writes
  int64_t added_ = 0;  // added(): next_ == added_ % capacity_, size_ == min(added_, capacity_)
  nn::Matrix states_, next_states_;  // state_dim x capacity
  nn::Matrix obs_, next_obs_;        // (N obs_dim) x capacity, o_1 .. o_N stacked
  Eigen::MatrixXi actions_;          // N x capacity
  nn::Vector rewards_, dones_;       // capacity
  // SampleInto's index scratch (mutable: sampling is logically const), so a draw allocates nothing.
  mutable std::vector<int> indices_;
};

}  // namespace scfl::baselines

#endif  // SCFL_CORE_BASELINES_MADDPG_REPLAY_H_
