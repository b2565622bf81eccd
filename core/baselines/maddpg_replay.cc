#include "core/baselines/maddpg_replay.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>

#include "absl/strings/str_format.h"
#include "core/nn/check.h"
#include "core/nn/serialize.h"

namespace scfl::baselines {
namespace {

using nn::Matrix;
using nn::Scalar;
using nn::Vector;

constexpr std::string_view kReplayTag = "scfl.MaddpgReplay.v1";

// Appends the n entries at `data` as one core/nn/serialize.h vector item: magic 0xA5, tag 'v', the
// 8-byte little-endian count, then each entry as the 8 little-endian bytes of a double. The bytes of
// nn::AppendVector of those entries (MaddpgReplayTest.ColumnsAppendLikeAppendVector), without its
// per-entry appends and a flattened copy: a full paper.yaml buffer (9.6 million numbers) is written
// after every episode. The stored columns [0, size_) of a matrix are contiguous (column-major).
template <typename T>
void AppendEntries(std::string* out, const T* data, Eigen::Index n) {
  if constexpr (std::endian::native != std::endian::little) {
    nn::AppendVector(out, Eigen::Map<const Eigen::Matrix<T, Eigen::Dynamic, 1>>(data, n)
                              .template cast<Scalar>()
                              .eval());
  } else {
    out->push_back(static_cast<char>(0xA5));
    out->push_back('v');
    const uint64_t count = static_cast<uint64_t>(n);
    char bytes[8];
    std::memcpy(bytes, &count, 8);
    out->append(bytes, 8);
    constexpr Eigen::Index kChunk = 1024;
    double chunk[kChunk];
    for (Eigen::Index start = 0; start < n; start += kChunk) {
      const Eigen::Index k = std::min(kChunk, n - start);
      // As AppendVector: the entry as a Scalar, widened exactly to double.
      for (Eigen::Index j = 0; j < k; ++j) {
        chunk[j] = static_cast<double>(static_cast<Scalar>(data[start + j]));
      }
      out->append(reinterpret_cast<const char*>(chunk), static_cast<size_t>(k) * 8);
    }
  }
}

// A replay-log entry: the 8 little-endian bytes of the double v.
void PutDouble(double v, std::string* out) {
  const uint64_t bits = std::bit_cast<uint64_t>(v);
  char b[8];
  for (int k = 0; k < 8; ++k) b[k] = static_cast<char>((bits >> (8 * k)) & 0xFF);
  out->append(b, 8);
}

double GetDouble(const char* p) {
  uint64_t bits = 0;
  for (int k = 0; k < 8; ++k) bits |= static_cast<uint64_t>(static_cast<unsigned char>(p[k])) << (8 * k);
  return std::bit_cast<double>(bits);
}

}  // namespace

MaddpgReplayBuffer::MaddpgReplayBuffer(int capacity, int num_agents, int obs_dim, int state_dim,
                                       int num_actions)
    : capacity_(capacity),
      num_agents_(num_agents),
      obs_dim_(obs_dim),
      state_dim_(state_dim),
      num_actions_(num_actions),
      states_(Matrix::Zero(state_dim, capacity)),
      next_states_(Matrix::Zero(state_dim, capacity)),
      obs_(Matrix::Zero(static_cast<Eigen::Index>(num_agents) * obs_dim, capacity)),
      next_obs_(Matrix::Zero(static_cast<Eigen::Index>(num_agents) * obs_dim, capacity)),
      actions_(Eigen::MatrixXi::Zero(num_agents, capacity)),
      rewards_(Vector::Zero(capacity)),
      dones_(Vector::Zero(capacity)) {}

absl::StatusOr<MaddpgReplayBuffer> MaddpgReplayBuffer::Create(int capacity, int num_agents,
                                                              int obs_dim, int state_dim,
                                                              int num_actions) {
  if (capacity < 1 || num_agents < 1 || obs_dim < 1 || state_dim < 1 || num_actions < 1) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "MaddpgReplayBuffer: need capacity, num_agents, obs_dim, state_dim, num_actions >= 1, got "
        "%d, %d, %d, %d, %d",
        capacity, num_agents, obs_dim, state_dim, num_actions));
  }
  return MaddpgReplayBuffer(capacity, num_agents, obs_dim, state_dim, num_actions);
}

absl::Status MaddpgReplayBuffer::Add(const MaddpgTransition& t) {
  if (t.state.size() != state_dim_ || t.next_state.size() != state_dim_) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "MaddpgTransition: state/next_state have %d/%d entries, expected %d", t.state.size(),
        t.next_state.size(), state_dim_));
  }
  if (t.obs.rows() != obs_dim_ || t.obs.cols() != num_agents_ || t.next_obs.rows() != obs_dim_ ||
      t.next_obs.cols() != num_agents_) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "MaddpgTransition: obs/next_obs are %dx%d/%dx%d, expected %dx%d", t.obs.rows(),
        t.obs.cols(), t.next_obs.rows(), t.next_obs.cols(), obs_dim_, num_agents_));
  }
  if (static_cast<int>(t.actions.size()) != num_agents_) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "MaddpgTransition: %d actions, expected %d", t.actions.size(), num_agents_));
  }
  for (int i = 0; i < num_agents_; ++i) {
    if (t.actions[i] < 0 || t.actions[i] >= num_actions_) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "MaddpgTransition: actions[%d] = %d is not in [0, %d)", i, t.actions[i], num_actions_));
    }
  }
  if (!t.state.allFinite() || !t.next_state.allFinite() || !t.obs.allFinite() ||
      !t.next_obs.allFinite() || !std::isfinite(t.reward)) {
    return absl::InvalidArgumentError("MaddpgTransition: NaN or Inf in state, obs or reward");
  }
  states_.col(next_) = t.state;
  next_states_.col(next_) = t.next_state;
  obs_.col(next_) = Eigen::Map<const Vector>(t.obs.data(), t.obs.size());
  next_obs_.col(next_) = Eigen::Map<const Vector>(t.next_obs.data(), t.next_obs.size());
  for (int i = 0; i < num_agents_; ++i) actions_(i, next_) = t.actions[i];
  rewards_(next_) = t.reward;
  dones_(next_) = t.done ? 1.0 : 0.0;
  next_ = (next_ + 1) % capacity_;
  size_ = std::min(size_ + 1, capacity_);
  ++added_;
  return absl::OkStatus();
}

MaddpgBatch MaddpgReplayBuffer::Sample(int batch_size, Rng& rng) const {
  MaddpgBatch batch;
  SampleInto(batch_size, rng, &batch);
  return batch;
}

void MaddpgReplayBuffer::SampleInto(int batch_size, Rng& rng, MaddpgBatch* batch) const {
  SCFL_NN_CHECK(size_ >= 1 && batch_size >= 1, "Sample: empty buffer or batch");
  indices_.resize(batch_size);
  for (int& index : indices_) index = static_cast<int>(rng.UniformInt(size_));
  GatherInto(indices_, batch);
}

MaddpgBatch MaddpgReplayBuffer::Gather(const std::vector<int>& indices) const {
  MaddpgBatch batch;
  GatherInto(indices, &batch);
  return batch;
}

void MaddpgReplayBuffer::GatherInto(const std::vector<int>& indices, MaddpgBatch* out) const {
  SCFL_NN_CHECK(out != nullptr, "GatherInto: batch is null");
  const int b = static_cast<int>(indices.size());
  MaddpgBatch& batch = *out;
  batch.state.resize(state_dim_, b);  // Eigen's resize keeps the storage when the size is unchanged
  batch.next_state.resize(state_dim_, b);
  batch.obs.resize(num_agents_);
  batch.next_obs.resize(num_agents_);
  batch.actions.resize(num_agents_);
  for (int i = 0; i < num_agents_; ++i) {
    batch.obs[i].resize(obs_dim_, b);
    batch.next_obs[i].resize(obs_dim_, b);
    batch.actions[i].resize(b);
  }
  batch.reward.resize(b);
  batch.done.resize(b);
  for (int k = 0; k < b; ++k) {
    const int t = indices[k];
    SCFL_NN_CHECK(t >= 0 && t < size_, "Gather: index out of range");
    batch.state.col(k) = states_.col(t);
    batch.next_state.col(k) = next_states_.col(t);
    for (int i = 0; i < num_agents_; ++i) {
      batch.obs[i].col(k) = obs_.col(t).segment(i * obs_dim_, obs_dim_);
      batch.next_obs[i].col(k) = next_obs_.col(t).segment(i * obs_dim_, obs_dim_);
      batch.actions[i][k] = actions_(i, t);
    }
    batch.reward(k) = rewards_(t);
    batch.done(k) = dones_(t);
  }
}

size_t MaddpgReplayBuffer::AppendedBytesBound() const {
  const size_t per_transition = 2 * static_cast<size_t>(state_dim_) +
                                2 * static_cast<size_t>(num_agents_) * obs_dim_ + num_agents_ + 2;
  return 8 * per_transition * static_cast<size_t>(size_) + kReplayTag.size() + 1024;
}

void MaddpgReplayBuffer::AppendTo(std::string* out) const {
  // One allocation for the whole buffer (each AppendVector reserves just its own size, which
  // reallocated and copied everything appended so far, seven times per checkpoint).
  out->reserve(out->size() + AppendedBytesBound());
  nn::AppendString(out, kReplayTag);
  for (int v : {capacity_, num_agents_, obs_dim_, state_dim_, num_actions_, size_, next_}) {
    nn::AppendInt(out, v);
  }
  for (const Matrix* m : {&states_, &next_states_, &obs_, &next_obs_}) {
    AppendEntries(out, m->data(), m->rows() * size_);
  }
  AppendEntries(out, actions_.data(), actions_.rows() * size_);
  AppendEntries(out, rewards_.data(), size_);
  AppendEntries(out, dones_.data(), size_);
}

size_t MaddpgReplayBuffer::record_bytes() const {
  return 8 * (2 * static_cast<size_t>(state_dim_) + 2 * static_cast<size_t>(num_agents_) * obs_dim_ +
              num_agents_ + 2);
}

void MaddpgReplayBuffer::AppendRecords(int64_t from, std::string* out) const {
  SCFL_NN_CHECK(from >= added_ - size_ && from <= added_,
                "AppendRecords: the transitions asked for are no longer (or not yet) stored");
  out->reserve(out->size() + static_cast<size_t>(added_ - from) * record_bytes());
  const Eigen::Index nobs = static_cast<Eigen::Index>(num_agents_) * obs_dim_;
  for (int64_t g = from; g < added_; ++g) {
    const Eigen::Index c = static_cast<Eigen::Index>(g % capacity_);
    // As AppendTo: each entry as a Scalar, widened exactly to double.
    for (Eigen::Index k = 0; k < state_dim_; ++k) PutDouble(static_cast<double>(states_(k, c)), out);
    for (Eigen::Index k = 0; k < nobs; ++k) PutDouble(static_cast<double>(obs_(k, c)), out);
    for (int i = 0; i < num_agents_; ++i) {
      PutDouble(static_cast<double>(static_cast<Scalar>(actions_(i, c))), out);
    }
    PutDouble(static_cast<double>(rewards_(c)), out);
    for (Eigen::Index k = 0; k < state_dim_; ++k) {
      PutDouble(static_cast<double>(next_states_(k, c)), out);
    }
    for (Eigen::Index k = 0; k < nobs; ++k) PutDouble(static_cast<double>(next_obs_(k, c)), out);
    PutDouble(static_cast<double>(dones_(c)), out);
  }
}

absl::Status MaddpgReplayBuffer::ReadRecords(std::string_view records, int64_t total) {
  const size_t r = record_bytes();
  if (total < 0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("MaddpgReplayBuffer: a negative transition count (%d)", total));
  }
  if (records.size() % r != 0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "MaddpgReplayBuffer: %d bytes of records are not a whole number of %d-byte records "
        "(a truncated record)",
        records.size(), r));
  }
  const int64_t available = static_cast<int64_t>(records.size() / r);
  const int64_t keep = std::min<int64_t>(total, capacity_);
  if (available < keep) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "MaddpgReplayBuffer: %d records, the buffer of %d transitions (capacity %d) needs its last %d",
        available, total, capacity_, keep));
  }
  MaddpgReplayBuffer b(capacity_, num_agents_, obs_dim_, state_dim_, num_actions_);
  b.next_ = static_cast<int>((total - keep) % capacity_);
  MaddpgTransition t;
  t.state.resize(state_dim_);
  t.next_state.resize(state_dim_);
  t.obs.resize(obs_dim_, num_agents_);
  t.next_obs.resize(obs_dim_, num_agents_);
  t.actions.resize(num_agents_);
  const Eigen::Index nobs = static_cast<Eigen::Index>(num_agents_) * obs_dim_;
  for (int64_t j = available - keep; j < available; ++j) {
    const char* p = records.data() + static_cast<size_t>(j) * r;
    auto next = [&p]() {
      const double v = GetDouble(p);
      p += 8;
      return v;
    };
    for (Eigen::Index k = 0; k < state_dim_; ++k) t.state(k) = static_cast<Scalar>(next());
    for (Eigen::Index k = 0; k < nobs; ++k) t.obs.data()[k] = static_cast<Scalar>(next());
    for (int i = 0; i < num_agents_; ++i) {
      const double a = next();
      if (!(a >= 0 && a < num_actions_ && a == std::floor(a))) {
        return absl::InvalidArgumentError(absl::StrFormat(
            "MaddpgReplayBuffer: record %d: action %d is %g, not in [0, %d)", j, i, a, num_actions_));
      }
      t.actions[i] = static_cast<int>(a);
    }
    t.reward = static_cast<Scalar>(next());
    for (Eigen::Index k = 0; k < state_dim_; ++k) t.next_state(k) = static_cast<Scalar>(next());
    for (Eigen::Index k = 0; k < nobs; ++k) t.next_obs.data()[k] = static_cast<Scalar>(next());
    const double done = next();
    if (done != 0.0 && done != 1.0) {
      return absl::InvalidArgumentError(
          absl::StrFormat("MaddpgReplayBuffer: record %d: done is %g, not 0 or 1", j, done));
    }
    t.done = done == 1.0;
    if (absl::Status s = b.Add(t); !s.ok()) {
      return absl::InvalidArgumentError(absl::StrFormat("record %d: %s", j, s.message()));
    }
  }
  b.added_ = total;
  *this = std::move(b);
  return absl::OkStatus();
}

absl::Status MaddpgReplayBuffer::ReadFrom(std::string_view* in) {
  std::string_view rest = *in;
  absl::StatusOr<std::string> tag = nn::ReadString(&rest);
  if (!tag.ok()) return tag.status();
  if (*tag != kReplayTag) {
    return absl::InvalidArgumentError(
        absl::StrFormat("MaddpgReplayBuffer: tag '%s', expected '%s'", *tag, kReplayTag));
  }
  int64_t header[7];
  for (int64_t& h : header) {
    absl::StatusOr<int64_t> v = nn::ReadInt(&rest);
    if (!v.ok()) return v.status();
    h = *v;
  }
  if (header[0] != capacity_ || header[1] != num_agents_ || header[2] != obs_dim_ ||
      header[3] != state_dim_ || header[4] != num_actions_) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "MaddpgReplayBuffer: saved (capacity, N, obs_dim, state_dim, actions) = (%d, %d, %d, %d, "
        "%d), this buffer has (%d, %d, %d, %d, %d)",
        header[0], header[1], header[2], header[3], header[4], capacity_, num_agents_, obs_dim_,
        state_dim_, num_actions_));
  }
  const int64_t size = header[5], next = header[6];
  if (size < 0 || size > capacity_ || next < 0 || next >= capacity_ ||
      (size < capacity_ && next != size)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "MaddpgReplayBuffer: inconsistent ring (size %d, next %d, capacity %d)", size, next,
        capacity_));
  }
  const Eigen::Index nobs = static_cast<Eigen::Index>(num_agents_) * obs_dim_;
  absl::StatusOr<Vector> states =
      nn::ReadVectorOfSize(&rest, state_dim_ * size, "MaddpgReplayBuffer: states");
  if (!states.ok()) return states.status();
  absl::StatusOr<Vector> next_states =
      nn::ReadVectorOfSize(&rest, state_dim_ * size, "MaddpgReplayBuffer: next_states");
  if (!next_states.ok()) return next_states.status();
  absl::StatusOr<Vector> obs = nn::ReadVectorOfSize(&rest, nobs * size, "MaddpgReplayBuffer: obs");
  if (!obs.ok()) return obs.status();
  absl::StatusOr<Vector> next_obs =
      nn::ReadVectorOfSize(&rest, nobs * size, "MaddpgReplayBuffer: next_obs");
  if (!next_obs.ok()) return next_obs.status();
  absl::StatusOr<Vector> actions =
      nn::ReadVectorOfSize(&rest, num_agents_ * size, "MaddpgReplayBuffer: actions");
  if (!actions.ok()) return actions.status();
  absl::StatusOr<Vector> rewards = nn::ReadVectorOfSize(&rest, size, "MaddpgReplayBuffer: rewards");
  if (!rewards.ok()) return rewards.status();
  absl::StatusOr<Vector> dones = nn::ReadVectorOfSize(&rest, size, "MaddpgReplayBuffer: dones");
  if (!dones.ok()) return dones.status();
  for (Eigen::Index k = 0; k < actions->size(); ++k) {
    const Scalar a = (*actions)(k);
    if (!(a >= 0 && a < num_actions_ && a == std::floor(a))) {
      return absl::InvalidArgumentError(
          absl::StrFormat("MaddpgReplayBuffer: stored action %g is not in [0, %d)", a, num_actions_));
    }
  }

  const int n = static_cast<int>(size);
  states_.leftCols(n) = Eigen::Map<const Matrix>(states->data(), state_dim_, n);
  next_states_.leftCols(n) = Eigen::Map<const Matrix>(next_states->data(), state_dim_, n);
  obs_.leftCols(n) = Eigen::Map<const Matrix>(obs->data(), nobs, n);
  next_obs_.leftCols(n) = Eigen::Map<const Matrix>(next_obs->data(), nobs, n);
  actions_.leftCols(n) = Eigen::Map<const Matrix>(actions->data(), num_agents_, n).cast<int>();
  rewards_.head(n) = *rewards;
  dones_.head(n) = *dones;
  size_ = n;
  next_ = static_cast<int>(next);
  added_ = size_ < capacity_ ? size_ : int64_t{capacity_} + next_;
  *in = rest;
  return absl::OkStatus();
}

}  // namespace scfl::baselines
