// The network shapes of G-MAPPO (SPEC section 8), shared by the UAV learners and the GBS so that a
// broadcast actor vector always fits every copy.
#ifndef SCFL_CORE_EXPERIMENT_NETWORKS_H_
#define SCFL_CORE_EXPERIMENT_NETWORKS_H_

#include <vector>

#include "core/nn/mlp.h"

namespace scfl::experiment {

inline constexpr nn::Scalar kPolicyOutputGain = 0.01;  // small initial logits: near-uniform pi

// Returns the actor pi_theta: obs -> hidden -> num_actions logits (tanh, last layer gain 0.01).
inline nn::MlpSpec ActorSpec(int obs_dim, int num_actions,
                             const std::vector<int>& hidden = {128, 128}) {
  nn::MlpSpec spec;
  spec.input = obs_dim;
  spec.hidden = hidden;
  spec.output = num_actions;
  spec.activation = nn::Activation::kTanh;
  spec.output_gain = kPolicyOutputGain;
  return spec;
}

// Returns the critic V_phi: (s ++ one-hot UAV id) -> hidden -> K value heads (tanh, gain 1).
inline nn::MlpSpec CriticSpec(int state_dim, int num_agents, int num_objectives,
                              const std::vector<int>& hidden = {128, 128}) {
  nn::MlpSpec spec;
  spec.input = state_dim + num_agents;
  spec.hidden = hidden;
  spec.output = num_objectives;
  spec.activation = nn::Activation::kTanh;
  spec.output_gain = 1.0;
  return spec;
}

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_NETWORKS_H_
