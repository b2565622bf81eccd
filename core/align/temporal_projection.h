// Stage 3 of SCFL: temporal orthogonal gradient projection at the GBS (paper Section IV-C, eq. 22,
// and Algorithm 1). The update u about to be applied is projected so that it no longer increases
// the loss of an earlier task to first order.
//
// Sign convention: u is a loss gradient direction, the parameters move by theta <- theta - lr u,
// and an anchor a is a loss gradient of an old task, so u interferes with that task when a . u < 0
// (the step -lr u then has a positive inner product with a, i.e. raises the old loss). After
// projection a . u >= 0 for the anchors handled.
//
// The caller must pass the update that is ACTUALLY applied. With plain SGD that is the aggregated
// gradient g_agg. With Adam at the server, first compute the Adam step dtheta (theta_new - theta),
// convert it to u = -dtheta / lr, project u, and apply dtheta = -lr u; then a . dtheta = -lr a . u
// is 0 for every anchor the projection made active. (Every mode is positively homogeneous, P(c u) =
// c P(u) for c > 0, so the factor lr does not change the direction; it only keeps the logged dot
// products in gradient units.) Projecting g_agg before Adam would not protect the step taken.
#ifndef SCFL_CORE_ALIGN_TEMPORAL_PROJECTION_H_
#define SCFL_CORE_ALIGN_TEMPORAL_PROJECTION_H_

#include <vector>

#include "absl/status/statusor.h"
#include "core/align/anchor_memory.h"
#include "core/nn/types.h"

namespace scfl::align {

enum class ProjectionMode {
  // The paper's scheme (eq. 22, Algorithm 1): for each anchor in stored order, if a . u < 0 then
  // u <- u - (a . u / |a|^2) a. With several anchors a later projection can undo an earlier one.
  kSequential,
  // The multi-anchor projection as GEM does it (Lopez-Paz & Ranzato, 2017):
  // min 1/2 |u' - u|^2 s.t. a_j . u' >= 0 for all j, solved exactly in its dual
  // min_{v >= 0} 1/2 |u + A v|^2 (a non-negative least-squares problem in m = #anchors variables)
  // by the Lawson-Hanson active-set method (finite, exact up to rounding); u' = u + A v.
  kExact,
  // The soft variant (the paper's future work): for each anchor in stored order, if a . u < 0 then
  // u <- u - beta (a . u / |a|^2) a; beta = 1 is kSequential, beta = 0 switches Stage 3 off.
  kSoft,
};

struct ProjectionOptions {
  ProjectionMode mode = ProjectionMode::kSequential;
  Scalar beta = 1.0;  // kSoft only; REQUIRES 0 <= beta <= 1
};

struct ProjectionSummary {
  Vector u;                         // the projected update, to be applied as theta <- theta - lr u
  std::vector<Scalar> dot_before;   // a_j . u (input), per anchor in memory order
  std::vector<Scalar> dot_after;    // a_j . u (returned), per anchor in memory order
  int num_projections = 0;          // kSequential / kSoft: projections applied; kExact: active
                                    // constraints (multipliers v_j > 0)
  std::vector<Scalar> multipliers;  // kExact: the dual solution v >= 0, u = u_in + A v; else empty
};

// Returns the projection of the update `u` against every anchor of `memory` (unchanged when the
// memory is empty or nothing conflicts). kExact returns the minimiser to rounding, with
// a_j . u' >= -1e-12 |a_j| |u| for every j (float32 networks: to the rounding of a float dot
// product, ~sqrt(P) 6e-8; u' is formed as the residual of an orthogonal projection, so this
// holds however ill-conditioned the active anchors are; stress-tested with duplicated, opposite,
// nearly parallel and 1e+-15-scaled anchors, more anchors than dimensions).
// Thread-safe (kExact keeps its work buffers per thread, (m + 2) P doubles, between calls).
// Errors: InvalidArgument when u is empty, has a NaN/Inf entry, its size differs from
// memory.dimension() (non-empty memory) or beta is outside [0, 1]; Internal if the active-set
// method fails to converge (not expected: it terminates in finitely many steps).
absl::StatusOr<ProjectionSummary> ProjectUpdate(const AnchorMemory& memory, const Vector& u,
                                                const ProjectionOptions& options = {});

}  // namespace scfl::align

#endif  // SCFL_CORE_ALIGN_TEMPORAL_PROJECTION_H_
