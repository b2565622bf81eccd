#include "core/align/temporal_projection.h"
#include "core/nn/fast_math.h"

#include <algorithm>
#include <cmath>
#include <type_traits>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/strings/str_format.h"

namespace scfl::align {
namespace {

// kExact accepts a_j . u' >= -kExactTolerance |a_j| |u| (far inside the 1e-9 the tests demand).
constexpr Scalar kExactTolerance = 1e-12;

// kSequential / kSoft: eq. 22 for each anchor in stored order, scaled by beta (1 = the paper's).
int ProjectInOrder(const Matrix& a, const Vector& sq_norms, Scalar beta, Vector* u) {
  int applied = 0;
  for (Eigen::Index j = 0; j < a.cols(); ++j) {
    const Scalar dot = a.col(j).dot(*u);
    if (dot < 0.0 && beta > 0.0) {
      *u -= (beta * dot / sq_norms(j)) * a.col(j);  // eq. 22 (beta = 1)
      ++applied;
    }
  }
  return applied;
}

// A passive anchor whose component orthogonal to the earlier passive ones is below this fraction
// of its norm is numerically dependent on them: it gets s_j = 0 and adds no basis direction.
// Gram-Schmidt twice leaves a dependent anchor a residual of a few ulps of its norm: ~1e-15 in
// double, up to ~5e-6 in float32 (seen for P = 3..21767). In float32 1e-13 took that rounding
// noise for a new direction (huge multipliers, wrong projections, no convergence), so there the
// threshold is 1e-5: nearer-parallel anchors count as dependent.
constexpr Scalar kRankTolerance = std::is_same_v<Scalar, double> ? 1e-13 : 1e-5;

// Buffers of the active-set method.
struct Workspace {
  Matrix q;        // P x m: orthonormal basis of span(A_P) in its first `rank` columns
  Vector x;        // P: the anchor being orthogonalised
  Vector u_trial;  // P: u_proj of the passive set being tried
};

// Returns this thread's workspace, shaped for P x m. It is kept between calls because fresh
// P-sized buffers at every call were returned to the OS and faulted in again each time, which
// dominated the method (measured 2.6 ms instead of 0.17 ms per call for P = 21767, m = 2).
Workspace& ThreadWorkspace(Eigen::Index p, Eigen::Index m) {
  thread_local Workspace ws;
  if (ws.q.rows() != p || ws.q.cols() != m) ws.q.resize(p, m);
  if (ws.x.size() != p) ws.x.resize(p);
  if (ws.u_trial.size() != p) ws.u_trial.resize(p);
  return ws;
}

// The least-squares step over the passive set P: writes s minimising |u + A_P s_P| (s = 0 outside
// P) into *s, and u_proj = u + A_P s_P into *u_proj, computed as the residual of the orthogonal
// projection of u onto span(A_P), (I - Q Q^T) u, with Q from Gram-Schmidt applied twice ("twice is
// enough", Giraud et al. 2005). So a_j . u_proj = 0 holds for j in P to rounding in |a_j| |u|,
// however ill-conditioned A_P is and however large s is.
void SolvePassive(const Matrix& a, const Vector& a_norm, const Vector& u,
                  const std::vector<bool>& passive, Workspace* ws, Vector* s, Vector* u_proj) {
  const Eigen::Index m = a.cols();
  Matrix r = Matrix::Zero(m, m);   // A_kept = Q R, upper triangular
  std::vector<Eigen::Index> kept;  // passive anchors that add a direction (columns of Q)
  for (Eigen::Index j = 0; j < m; ++j) {
    if (!passive[j]) continue;
    const Eigen::Index rank = static_cast<Eigen::Index>(kept.size());
    ws->x = a.col(j);
    for (int pass = 0; pass < 2; ++pass) {
      for (Eigen::Index b = 0; b < rank; ++b) {
        const Scalar d = ws->q.col(b).dot(ws->x);
        ws->x -= d * ws->q.col(b);
        r(b, rank) += d;
      }
    }
    const Scalar norm = ws->x.norm();
    if (norm <= kRankTolerance * a_norm(j)) {
      r.col(rank).setZero();  // dependent on the kept ones
      continue;
    }
    ws->q.col(rank) = ws->x / norm;
    r(rank, rank) = norm;
    kept.push_back(j);
  }
  const Eigen::Index rank = static_cast<Eigen::Index>(kept.size());
  *u_proj = u;
  Vector qtu = Vector::Zero(rank);  // Q^T u, accumulated the same way
  for (int pass = 0; pass < 2; ++pass) {
    for (Eigen::Index b = 0; b < rank; ++b) {
      const Scalar d = ws->q.col(b).dot(*u_proj);
      *u_proj -= d * ws->q.col(b);
      qtu(b) += d;
    }
  }
  // |u + A_kept s| is least when R s = -Q^T u.
  const Vector s_kept = r.topLeftCorner(rank, rank).triangularView<Eigen::Upper>().solve(-qtu);
  s->setZero(m);
  for (Eigen::Index b = 0; b < rank; ++b) (*s)(kept[b]) = s_kept(b);
}

// kExact: Lawson-Hanson NNLS on the dual min_{v >= 0} 1/2 |u + A v|^2 of
// min 1/2 |u' - u|^2 s.t. A^T u' >= 0 (GEM). KKT: v >= 0, w = A^T u' >= 0, v . w = 0, u' = u + A v.
// Optimality is checked on w computed from the vectors, constraint by constraint relative to
// |a_j| |u| (the constraints are scale-free). A violated constraint whose least-squares multiplier
// is not positive on entry (numerically dependent on P; impossible in exact arithmetic) is set
// aside until another one enters, so the method cannot cycle. Writes v and u' (*u_out, which must
// hold u_in on entry).
absl::Status ProjectExact(const Matrix& a, const Vector& u_in, Vector* v_out, Vector* u_out) {
  const Eigen::Index m = a.cols();
  const Vector a_norm = a.colwise().norm().transpose();
  const Vector tol = kExactTolerance * u_in.norm() * a_norm;

  Workspace& ws = ThreadWorkspace(a.rows(), m);
  Vector v = Vector::Zero(m);
  Vector s(m);
  Vector& u = *u_out;  // u' of the current passive set
  std::vector<bool> passive(m, false);
  std::vector<bool> set_aside(m, false);
  Vector w = a.transpose() * u;  // a_j . u'
  bool converged = false;
  for (Eigen::Index outer = 0; outer < 10 * m + 10; ++outer) {
    Eigen::Index worst = -1;  // the most violated constraint outside P, by angle
    Scalar worst_violation = 0.0;
    for (Eigen::Index j = 0; j < m; ++j) {
      if (passive[j] || set_aside[j] || w(j) >= -tol(j)) continue;
      const Scalar violation = w(j) / a_norm(j);
      if (violation < worst_violation) {
        worst_violation = violation;
        worst = j;
      }
    }
    if (worst < 0) {
      converged = true;
      break;
    }
    passive[worst] = true;
    bool entered = false;  // the least-squares multiplier of `worst` was positive on entry
    for (Eigen::Index inner = 0; inner <= m; ++inner) {  // P shrinks at every pass: <= m + 1
      SolvePassive(a, a_norm, u_in, passive, &ws, &s, &ws.u_trial);
      if (inner == 0) entered = s(worst) > 0.0;
      Scalar alpha = 1.0;
      Eigen::Index blocking = -1;
      for (Eigen::Index j = 0; j < m; ++j) {
        if (passive[j] && s(j) <= 0.0) {
          const Scalar ratio = v(j) > 0.0 ? v(j) / (v(j) - s(j)) : 0.0;  // v_j >= 0 >= s_j
          if (blocking < 0 || ratio < alpha) {
            alpha = ratio;
            blocking = j;
          }
        }
      }
      if (blocking < 0) {
        v = s;
        u.swap(ws.u_trial);
        break;
      }
      v += alpha * (s - v);
      v(blocking) = 0.0;
      for (Eigen::Index j = 0; j < m; ++j) {
        if (passive[j] && v(j) <= 0.0) {
          passive[j] = false;
          v(j) = 0.0;
        }
      }
    }
    if (entered) {
      std::fill(set_aside.begin(), set_aside.end(), false);
    } else {
      set_aside[worst] = true;
    }
    w.noalias() = a.transpose() * u;
  }
  if (!converged) {
    return absl::InternalError(
        absl::StrFormat("ProjectUpdate(kExact): active-set method did not converge (m = %d)", m));
  }
  *v_out = std::move(v);
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<ProjectionSummary> ProjectUpdate(const AnchorMemory& memory, const Vector& u,
                                                const ProjectionOptions& options) {
  if (u.size() == 0) return absl::InvalidArgumentError("ProjectUpdate: empty update");
  if (!memory.empty() && u.size() != memory.dimension()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "ProjectUpdate: update has %d entries, anchors have %d", u.size(), memory.dimension()));
  }
  if (!nn::AllFinite(u)) {
    return absl::InvalidArgumentError("ProjectUpdate: update has a NaN or Inf entry");
  }
  if (options.mode == ProjectionMode::kSoft && !(options.beta >= 0.0 && options.beta <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("ProjectUpdate: beta = %g, must be in [0, 1]", options.beta));
  }

  ProjectionSummary s;
  s.u = u;
  if (memory.empty()) return s;
  const Matrix& a = memory.AsMatrix();
  const Vector before = a.transpose() * u;
  switch (options.mode) {
    case ProjectionMode::kSequential:
      s.num_projections = ProjectInOrder(a, memory.SquaredNorms(), 1.0, &s.u);
      break;
    case ProjectionMode::kSoft:
      s.num_projections = ProjectInOrder(a, memory.SquaredNorms(), options.beta, &s.u);
      break;
    case ProjectionMode::kExact: {
      Vector v;
      if ((before.array() < 0.0).any()) {
        absl::Status status = ProjectExact(a, u, &v, &s.u);
        if (!status.ok()) return status;
      } else {
        v = Vector::Zero(a.cols());  // nothing conflicts: u is feasible, hence optimal
      }
      s.num_projections = static_cast<int>((v.array() > 0.0).count());
      s.multipliers.assign(v.data(), v.data() + v.size());
      break;
    }
  }
  const Vector after = a.transpose() * s.u;
  s.dot_before.assign(before.data(), before.data() + before.size());
  s.dot_after.assign(after.data(), after.data() + after.size());
  return s;
}

}  // namespace scfl::align
