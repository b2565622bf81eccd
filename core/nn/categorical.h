// The categorical policy head: pi(a | o) = softmax(logits)_a, column-wise over a logits matrix
// (actions x batch), numerically stable (max-shifted log-sum-exp).
#ifndef SCFL_CORE_NN_CATEGORICAL_H_
#define SCFL_CORE_NN_CATEGORICAL_H_

#include <vector>

#include "core/common/random.h"
#include "core/nn/types.h"

namespace scfl::nn {

// Returns log softmax of every column: z - logsumexp(z). REQUIRES: logits.rows() > 0.
Matrix LogSoftmax(const Matrix& logits);
// The same into *out, with *scratch (1 x batch) for the column reductions: no allocation once both
// have their sizes (the per-step Act). The same bits as LogSoftmax(logits).
void LogSoftmax(const Matrix& logits, Matrix* out, Matrix* scratch);

// Returns log pi(actions[b]) of column b. REQUIRES: actions.size() == logits.cols(),
// 0 <= actions[b] < logits.rows().
Vector LogProb(const Matrix& logits, const std::vector<int>& actions);

// Returns the entropy H_b = -sum_a p_a log p_a of every column (0 log 0 = 0).
Vector Entropy(const Matrix& logits);
// The same from log_p = LogSoftmax(logits), into *h (no allocation once it has the batch size).
void EntropyFromLogSoftmax(const Matrix& log_p, Vector* h);

// Returns d log pi(actions[b]) / d logits(:, b) = onehot(actions[b]) - softmax(logits(:, b)),
// actions x batch. REQUIRES: as LogProb.
Matrix DLogProbDLogits(const Matrix& logits, const std::vector<int>& actions);

// Returns d H_b / d logits(:, b) = -p .* (log p + H_b), actions x batch.
Matrix DEntropyDLogits(const Matrix& logits);
// The same from log_p = LogSoftmax(logits) and h = its entropies, into *out (no allocation once it
// has log_p's shape).
void DEntropyDLogitsFromLogSoftmax(const Matrix& log_p, const Vector& h, Matrix* out);

// Returns an action drawn from softmax(logits) with one rng.Uniform() draw (inverse CDF).
// REQUIRES: logits.size() > 0, not all -inf.
int Sample(const Eigen::Ref<const Vector>& logits, Rng& rng);
// The same with *p as scratch for the unnormalised probabilities: no allocation once it has
// logits' size. The same draw as Sample(logits, rng).
int Sample(const Eigen::Ref<const Vector>& logits, Rng& rng, Vector* p);

// Returns argmax of logits (the lowest index on ties). REQUIRES: logits.size() > 0.
int Greedy(const Eigen::Ref<const Vector>& logits);

}  // namespace scfl::nn

#endif  // SCFL_CORE_NN_CATEGORICAL_H_
