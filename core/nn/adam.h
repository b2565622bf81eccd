// Adam (Kingma & Ba 2015) with bias correction. Step returns the parameter change instead of applying
// it, because the federation projects the step before it is taken (SPEC section 8, Stage 3: with Adam
// at the server, a . dtheta = 0 must hold for the step actually applied).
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
};

}  // namespace scfl::nn

#endif  // SCFL_CORE_NN_ADAM_H_
