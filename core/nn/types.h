// Numeric types of the learning stack. Networks, gradients, Adam moments, anchors and Fisher use
// these aliases. Scalar is float32 by default (SPEC: neural networks may use float32; issue 13:
// a paper run's GEMMs and tanh are about twice as fast); a build with -DSCFL_SCALAR=double (the
// `double` CMake preset) makes the same code double precision, in which the finite-difference and
// identity tests run to tight tolerances (tests/unit/tolerance.h states both sets). The
// environment's values, reward statistics, diagnostics and checkpoints are double whatever
// Scalar is, and are cast where they enter a network (docs/architecture.md).
#ifndef SCFL_CORE_NN_TYPES_H_
#define SCFL_CORE_NN_TYPES_H_

#include <Eigen/Core>

namespace scfl::nn {

#ifdef SCFL_SCALAR_DOUBLE
using Scalar = double;
#else
using Scalar = float;
#endif
// Column vectors; a flat parameter or gradient vector is a Vector.
using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
// Column-major matrices; a batch is a Matrix with one sample per column (features x batch).
using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
using RowVector = Eigen::Matrix<Scalar, 1, Eigen::Dynamic>;

}  // namespace scfl::nn

#endif  // SCFL_CORE_NN_TYPES_H_
