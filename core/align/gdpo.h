// Stage 1 of SCFL: Group-Decoupled Policy Optimization (paper Section IV-C, eqs. 17-18).
//  - RewardStats: the per-objective running mean mu_k and standard deviation nu_k of the raw
//    rewards, merged across clients at the GBS (parallel Welford, Chan et al. 1979) and used for
//    the dynamic z-score of eq. 17.
//  - ResolveConflicts: the pairwise projection of conflicting objective gradients of eq. 18, as in
//    PCGrad (Yu et al., NeurIPS 2020, Algorithm 1), with the random order really applied (the
//    official PCGrad code shuffles a copy it never uses).
#ifndef SCFL_CORE_ALIGN_GDPO_H_
#define SCFL_CORE_ALIGN_GDPO_H_

#include <cmath>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/random.h"
#include "core/nn/types.h"

namespace scfl::align {

using nn::Matrix;
using nn::Scalar;
using nn::Vector;

inline constexpr double kGdpoEpsilon = 1e-8;  // epsilon of eqs. 17 and 18 (SPEC section 8)

// Running statistics of K reward objectives: count n, mean mu (K), and M2 = sum (r - mu)^2 (K).
// The count is a sample WEIGHT: a whole number for statistics built from samples (Update, Merge of
// whole counts: exact in a double up to 2^53, so the arithmetic is that of an integer count), and
// fractional once Decay has down-weighted them (the GBS's exponentially weighted GDPO memory,
// GbsServerOptions.gdpo_memory = kEma): then n = sum_s w_s, mu = sum_s w_s r_s / n and
// M2 = sum_s w_s (r_s - mu)^2, and Merge / Std are the weighted forms of the same formulas.
// Kept in double precision whatever nn::Scalar is (the raw rewards span several orders of
// magnitude and the counts grow over a whole run). A value type; not thread-safe for concurrent
// mutation.
class RewardStats {
 public:
  // Empty statistics over K = `num_objectives` objectives (a negative value is taken as 0).
  explicit RewardStats(int num_objectives);

  // Returns statistics with the given moments. Errors (InvalidArgument): count < 0 or not finite,
  // mean and m2 of different sizes or empty, a non-finite entry, a negative m2 entry, or
  // count == 0 with a non-zero mean or m2. For restoring statistics received from another process.
  static absl::StatusOr<RewardStats> FromMoments(double count, const Eigen::VectorXd& mean,
                                                 const Eigen::VectorXd& m2);

  int num_objectives() const { return static_cast<int>(mean_.size()); }
  // Returns n, the sample weight (a whole number unless Decay was applied).
  double count() const { return count_; }
  // Returns whether count() is a whole number (always, unless Decay was applied).
  bool whole_count() const { return count_ == std::floor(count_); }
  // Returns mu (K); zeros when count() == 0.
  const Eigen::VectorXd& Mean() const { return mean_; }
  // Returns M2 = sum over samples of (r - mu)^2 (K).
  const Eigen::VectorXd& M2() const { return m2_; }
  // Returns nu, the POPULATION standard deviation sqrt(M2 / n) (K); zeros when count() <= 1.
  Eigen::VectorXd Std() const;

  // Adds a batch of raw rewards, one row per step: `batch` is T x K (T >= 0). The batch's own mean
  // and M2 are computed in two passes and merged in as by Merge. Errors: InvalidArgument when
  // batch.cols() != K or an entry is NaN/Inf (nothing is changed then).
  absl::Status Update(const Eigen::MatrixXd& batch);

  // Merges another client's statistics into these (Chan et al.'s parallel update:
  // delta = mu_b - mu_a, mu = mu_a + delta n_b / n, M2 = M2_a + M2_b + delta^2 n_a n_b / n).
  // Errors: InvalidArgument when the objective counts differ (nothing is changed then).
  absl::Status Merge(const RewardStats& other);

  // Down-weights every sample seen so far by `beta`: n <- beta n, M2 <- beta M2, mu unchanged (an
  // exponentially weighted memory when applied before each merge: a sample merged `age` decays ago
  // weighs beta^age). Decay(1) changes nothing. Errors: InvalidArgument when beta is not in (0, 1]
  // (nothing is changed then).
  absl::Status Decay(double beta);

  // Returns the z-scored rewards (r - mu_k) / (nu_k + eps) (eq. 17), eps = kGdpoEpsilon, of a T x K
  // matrix of raw rewards. Errors: InvalidArgument when raw.cols() != K; FailedPrecondition when
  // count() == 0 (no statistics to normalise with).
  absl::StatusOr<Eigen::MatrixXd> Normalize(const Eigen::MatrixXd& raw) const;

  // Appends the statistics to *out in the core/nn/serialize.h format (bit-exact round trip): record
  // "scfl.align.RewardStats.v1" (an int64 count) for a whole count, as always, and
  // "scfl.align.RewardStats.v2" (the count as a double) for a fractional one.
  void AppendTo(std::string* out) const;
  // Reads statistics written by AppendTo (either record) from the front of *in, consuming them. Errors:
  // InvalidArgument on truncation, a wrong record tag or inconsistent moments.
  static absl::StatusOr<RewardStats> Parse(std::string_view* in);

 private:
  double count_ = 0;  // n, the sample weight
  Eigen::VectorXd mean_;        // mu
  Eigen::VectorXd m2_;          // M2
};

struct ConflictOptions {
  Scalar epsilon = kGdpoEpsilon;  // stabiliser in the denominator of eq. 18; REQUIRES >= 0
  // false: the "SCFL without local MOO" ablation; g_i is the plain sum of the objective gradients,
  // no projection and no random draw (the conflict diagnostics are still filled in).
  bool resolve_conflicts = true;
};

struct ConflictSummary {
  // g_i = sum_k coefficients(k) g_k over the ORIGINAL objective gradients g_k: PCGrad's projections
  // only ever subtract multiples of original gradients, so the whole of Stage 1 is K numbers.
  Vector coefficients;                 // K
  // K x K: column k = the coefficients over the original g_j of the projected copy of g_k
  // (projected g_{i,k} = g * projection.col(k)); the identity when nothing was projected.
  Matrix projection;
  Vector g;                            // g_i (P); filled by ResolveConflicts(g, ...) only
  std::vector<int> order;              // the random order of the objectives used at this call (K)
  std::vector<int> last_projected_on;  // per k: the j it was last projected against, -1 if none
  int num_conflicting_pairs = 0;       // pairs {k, j}, k < j, with original g_k . g_j < 0
  int num_projections = 0;             // applications of eq. 18 (ordered pairs (k, j))
  Matrix cosine_before;                // K x K cosines of the original gradients (0 for a zero one)
};

// Stage 1 in the Gram space of the K objective gradients of one client: `gram` (K x K) holds
// gram(k, j) = g_k . g_j. One random permutation `order` of the K objectives is drawn from `rng`
// at every call; for each k, a copy starts at g_k and is projected, against every OTHER objective's
// ORIGINAL gradient g_j taken in `order`, whenever the current copy conflicts with it:
//   if g_k . g_j < 0:  g_k <- g_k - (g_k . g_j) / (|g_j|^2 + eps) g_j        (eq. 18)
// and g_i = sum_k g_k. Every copy stays a combination sum_m C(m, k) g_m of the original gradients,
// whose dot product with g_j is sum_m C(m, k) gram(m, j): the projections run on K x K
// coefficients (O(K^3)) and never touch a P-vector. Returns coefficients = C 1 (g_i = g c), the
// projection C, the order and the diagnostics; g is left empty. When no pair conflicts (or
// resolve_conflicts = false: the "SCFL without local MOO" ablation, no projection and no random
// draw), C is the identity and every coefficient is exactly 1.
// Errors: InvalidArgument when gram is empty or not square, has a NaN/Inf entry (a gradient with a
// NaN/Inf entry, or one so large that its squared norm overflows), or epsilon < 0.
absl::StatusOr<ConflictSummary> ResolveConflictsInGramSpace(const Matrix& gram, Rng& rng,
                                                            const ConflictOptions& options = {});
// The same into *out, reusing its buffers (no allocation once they have K's sizes; out->g is left
// as it is). The same draws and the same values. On an error *out is unspecified.
absl::Status ResolveConflictsInGramSpace(const Matrix& gram, Rng& rng,
                                         const ConflictOptions& options, ConflictSummary* out);

// Returns g = sum_k c(k) g.col(k), accumulated in index order k = 0..K-1 (so unit coefficients
// give exactly the plain sum g_0 + g_1 + ... ). REQUIRES: c.size() == g.cols(), out != nullptr.
void CombineColumns(const Matrix& g, const Vector& c, Vector* out);

// Stage 1 on explicit objective gradients, g = P x K (column k = g_{i,k}): the Gram matrix
// (K(K+1)/2 dot products), ResolveConflictsInGramSpace, and g_i = CombineColumns(g, c) in one pass
// over g. Errors: InvalidArgument when g is empty, has a NaN/Inf entry, or epsilon < 0.
absl::StatusOr<ConflictSummary> ResolveConflicts(const Matrix& g, Rng& rng,
                                                 const ConflictOptions& options = {});

}  // namespace scfl::align

#endif  // SCFL_CORE_ALIGN_GDPO_H_
