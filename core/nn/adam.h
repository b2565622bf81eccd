// Adam (Kingma & Ba 2015) with bias correction. Step returns the parameter change instead of applying
// it, because the federation projects the step before it is taken (SPEC section 8, Stage 3: with Adam
// at the server, a . dtheta = 0 must hold for the step actually applied).
//
// Subnormals are flushed to zero inside a step (nn::ScopedFlushSubnormals). A parameter whose
// gradient is 0 (an input feature that is always 0, a dead unit) has v decaying by beta2 per step:
// in float32 it reaches the subnormal range after ~80,000 steps and stays there for ~16,000 more,
// and tiny gradients square to subnormals. Each operation on one takes a microcode assist (~100
// cycles): in paper.yaml the critic's 29,061-parameter steps took ~85 us instead of ~12 us, ~10 % of
// the run's CPU. Flushed, a moment below FLT_MIN is 0, which changes the step by less than
// lr * FLT_MIN / eps ~ 1e-34, and paper.yaml's outputs are byte-identical (docs/performance.md).
#ifndef SCFL_CORE_NN_ADAM_H_
#define SCFL_CORE_NN_ADAM_H_

#include <cstdint>

#include "absl/status/status.h"
#include "core/nn/types.h"

namespace scfl::nn {

struct AdamOptions {
  // Hyperparameters in double whatever Scalar is: in float32, 0.999f is 0.99900001 and 1 - beta2
  // would be off by 1.3e-5 relative.
  double lr = 1e-3;     // step size alpha
  double beta1 = 0.9;   // decay of the first moment m
  double beta2 = 0.999; // decay of the second moment v
  double eps = 1e-8;    // added to sqrt(v_hat)
};

class Adam {
 public:
  // An optimiser for n parameters with zero moments and t = 0. REQUIRES: n >= 0.
  Adam(Eigen::Index n, AdamOptions options);

  // Advances the moments with the gradient of the loss (to be minimised) and returns the step
  // dtheta = theta_new - theta = -lr * m_hat / (sqrt(v_hat) + eps), NOT applied.
  // REQUIRES: grad.size() == size().
  Vector Step(const Vector& grad);
  // The same into *dtheta (resized; no allocation when it already has size() entries).
  void Step(const Vector& grad, Vector* dtheta);

  // The same step applied in place, theta += dtheta, in one pass with nothing allocated: the
  // optimisers that take every step (the critic fit, MADDPG). theta gets exactly the bits of
  // theta + Step(grad). REQUIRES: grad.size() == theta.size() == size().
  void StepInPlace(const Vector& grad, Eigen::Ref<Vector> theta);

  Eigen::Index size() const { return m_.size(); }
  const AdamOptions& options() const { return options_; }
  const Vector& m() const { return m_; }  // first moment
  const Vector& v() const { return v_; }  // second moment
  int64_t t() const { return t_; }        // steps taken

  // Restores a checkpointed state. Returns InvalidArgument (and changes nothing) unless
  // m.size() == v.size() == size(), t >= 0 and every v_i >= 0.
  absl::Status Restore(const Vector& m, const Vector& v, int64_t t);

 private:
  AdamOptions options_;
  Vector m_;
  Vector v_;
  int64_t t_ = 0;

  // The step's scalars for step t_ (after it is incremented): -lr / c1, 1 / sqrt(c2), eps.
  struct StepScalars {
    Scalar scale, inv_sqrt_c2, eps;
  };
  // Advances t and the moments with grad and returns the scalars of the step.
  StepScalars AdvanceMoments(const Vector& grad);
};

}  // namespace scfl::nn

#endif  // SCFL_CORE_NN_ADAM_H_
