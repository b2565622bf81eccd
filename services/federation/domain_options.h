// The domain options the learner and federation services build from a run config, field for field
// as experiment::Trainer::Create builds them: the embedded trainer and the services must construct
// identical objects, or the same seed would not give the same run. Header-only, so that both service
// libraries use this one definition (tests/unit/services check the result against the Trainer
// bit for bit).
#ifndef SCFL_SERVICES_FEDERATION_DOMAIN_OPTIONS_H_
#define SCFL_SERVICES_FEDERATION_DOMAIN_OPTIONS_H_

#include "core/baselines/maddpg.h"
#include "core/env/swarm_env.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/trainer.h"
#include "core/experiment/uav_learner.h"

namespace scfl::services {

// UAV i's learner options (Trainer::Create, case kMappo).
inline experiment::UavLearnerOptions LearnerOptionsOf(const experiment::TrainerOptions& o) {
  experiment::UavLearnerOptions lo;
  lo.obs_dim = env::ObservationSize(o.env);
  lo.num_actions = env::kNumActions;
  lo.num_objectives = env::kNumObjectives;
  lo.actor_hidden = o.actor_hidden;
  return lo;
}

// The GBS options (Trainer::Create, case kMappo).
inline experiment::GbsServerOptions ServerOptionsOf(const experiment::TrainerOptions& o) {
  experiment::GbsServerOptions so;
  so.num_agents = o.env.num_uavs;
  so.obs_dim = env::ObservationSize(o.env);
  so.state_dim = env::StateSize(o.env);
  so.num_actions = env::kNumActions;
  so.num_objectives = env::kNumObjectives;
  so.actor_hidden = o.actor_hidden;
  so.critic_hidden = o.critic_hidden;
  so.critic_epochs = o.critic_epochs;
  so.critic_minibatch = o.critic_minibatch;
  so.actor_lr = o.actor_lr;
  so.critic_lr = o.critic_lr;
  so.gamma = o.gamma;
  so.gae_lambda = o.gae_lambda;
  so.cosine_delta = o.cosine_delta;
  so.seed = o.seed;
  return so;
}

// The Fed-MADDPG options (Trainer::Create, case kMaddpg): the config's, with the sizes of the swarm.
inline baselines::FedMaddpgOptions MaddpgOptionsOf(const experiment::TrainerOptions& o) {
  baselines::FedMaddpgOptions mo = o.maddpg;
  mo.num_agents = o.env.num_uavs;
  mo.obs_dim = env::ObservationSize(o.env);
  mo.state_dim = env::StateSize(o.env);
  mo.num_actions = env::kNumActions;
  return mo;
}

}  // namespace scfl::services

#endif  // SCFL_SERVICES_FEDERATION_DOMAIN_OPTIONS_H_
