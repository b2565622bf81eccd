// Numeric types of the learning stack. Networks, gradients and the alignment stages all use these
// aliases, so the scalar type is one line to change. Double precision keeps finite-difference checks
// and the projection guarantees of Stage 3 (a . u >= -1e-9 |a||u|) exact; see docs/architecture.md.
// The environment's values, reward statistics and diagnostics are double whatever Scalar is, and
// are cast where they enter a network. With Scalar = float the tree builds and runs (paper.yaml
// ~19 s, docs/performance.md), but the finite-difference tests are written for double: the switch
// waits for their double-precision check path.
#ifndef SCFL_CORE_NN_TYPES_H_
#define SCFL_CORE_NN_TYPES_H_

#include <Eigen/Core>

namespace scfl::nn {

using Scalar = double;
// Column vectors; a flat parameter or gradient vector is a Vector.
using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
// Column-major matrices; a batch is a Matrix with one sample per column (features x batch).
using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
using RowVector = Eigen::Matrix<Scalar, 1, Eigen::Dynamic>;

}  // namespace scfl::nn

#endif  // SCFL_CORE_NN_TYPES_H_
