"""A PettingZoo-ParallelEnv-shaped wrapper of a running scfl-env (EnvService over gRPC).

    env = ScflParallelEnv(EnvClient("127.0.0.1:50051"), config_yaml=open("configs/smoke.yaml").read())
    observations, infos = env.reset(seed=1)
    while env.agents:
        actions = {agent: env.action_space(agent).sample() for agent in env.agents}
        observations, rewards, terminations, truncations, infos = env.step(actions)

Agents are "uav_0" .. "uav_{N-1}". An observation is o_i(t) (SPEC 5, normalised), a list of floats
(a numpy array when numpy is installed); an action is an int in [0, 7) (hover, +x, -x, +y, -y, +h,
-h). The reward of an agent is w . r_i, its raw reward vector r_i (K = 5 objectives: ee, fair,
load, cov, qos) weighted by env.reward.weights of the config, so the rewards sum to the env's
total_reward. An episode ends at the horizon: every agent is truncated (a time limit, not a
terminal state) and env.agents becomes empty. infos[agent] holds the raw reward vector, the UAV's
position and energy, and the network KPIs of the step; env.last_episode the episode's row of
episodes.csv when it ended.

Spaces are gymnasium.spaces (Box, Discrete) when gymnasium is installed, else plain descriptions
with the same fields (PlainBox, PlainDiscrete, each with sample()).
"""
from __future__ import annotations

import random
import re
from typing import Any, Dict, List, Optional, Tuple

from .client import EnvClient

NUM_ACTIONS = 7
ACTION_NAMES = ("hover", "+x", "-x", "+y", "-y", "+h", "-h")
OBJECTIVES = ("ee", "fair", "load", "cov", "qos")
DEFAULT_WEIGHTS = (0.2, 0.3, 0.8, 1.2, 0.8)  # core/env/rewards.h

try:  # optional
    import numpy as _np
except ImportError:  # pragma: no cover
    _np = None
try:  # optional
    import gymnasium as _gym
except ImportError:
    _gym = None


class PlainDiscrete:
    """Discrete(n) without gymnasium."""

    def __init__(self, n: int, names: Tuple[str, ...] = ()):
        self.n, self.names, self.dtype = n, names, "int64"

    def sample(self) -> int:
        return random.randrange(self.n)

    def contains(self, x: Any) -> bool:
        return isinstance(x, int) and 0 <= x < self.n

    def __repr__(self) -> str:
        return f"PlainDiscrete({self.n})"


class PlainBox:
    """Box(low, high, shape) without gymnasium."""

    def __init__(self, low: float, high: float, shape: Tuple[int, ...]):
        self.low, self.high, self.shape, self.dtype = low, high, shape, "float64"

    def sample(self) -> List[float]:
        return [random.uniform(-1.0, 1.0) for _ in range(self.shape[0])]

    def __repr__(self) -> str:
        return f"PlainBox({self.low}, {self.high}, {self.shape})"


def _columns(matrix: Any) -> List[List[float]]:
    """Columns of a scfl.v1.Matrix (column-major)."""
    r = matrix.rows
    return [list(matrix.data[c * r:(c + 1) * r]) for c in range(matrix.cols)]


def _weights_of(config_yaml: Optional[str]) -> Tuple[float, ...]:
    if not config_yaml:
        return DEFAULT_WEIGHTS
    try:
        import yaml  # python3-yaml
    except ImportError:
        return DEFAULT_WEIGHTS
    config = yaml.safe_load(config_yaml) or {}
    weights = ((config.get("env") or {}).get("reward") or {}).get("weights")
    return tuple(float(w) for w in weights) if weights else DEFAULT_WEIGHTS


def _with_seed(config_yaml: str, seed: int) -> str:
    try:
        import yaml
        config = yaml.safe_load(config_yaml) or {}
        config.setdefault("run", {})["seed"] = int(seed)
        return yaml.safe_dump(config, sort_keys=False)
    except ImportError:
        if re.search(r"^run:\s*$", config_yaml, re.M):
            if re.search(r"^\s+seed:.*$", config_yaml, re.M):
                return re.sub(r"^(\s+)seed:.*$", rf"\g<1>seed: {int(seed)}", config_yaml,
                              count=1, flags=re.M)
            return re.sub(r"^run:\s*$", f"run:\n  seed: {int(seed)}", config_yaml, count=1,
                          flags=re.M)
        return config_yaml + f"\nrun:\n  seed: {int(seed)}\n"


class ScflParallelEnv:
    """The PettingZoo ParallelEnv API over EnvService (see the module's doc)."""

    metadata = {"name": "scfl_uav_swarm_v1", "render_modes": []}

    def __init__(self, client: EnvClient, config_yaml: Optional[str] = None,
                 weights: Optional[Tuple[float, ...]] = None):
        self.client = client
        self.config_yaml = config_yaml
        self.weights = tuple(weights) if weights else _weights_of(config_yaml)
        self.render_mode = None
        self.last_episode = None
        self._episode = -1  # the chain episode playing
        self._t = 0
        if config_yaml is not None:
            self._configure(config_yaml)
        else:  # an env configured at its start (scfl-env --config): learn its sizes
            reset = client.reset(0)
            self._learn_sizes(reset.observations.rows, reset.observations.cols, None)
        self.agents: List[str] = []

    # -- PettingZoo API ------------------------------------------------------------------------

    def reset(self, seed: Optional[int] = None,
              options: Optional[Dict[str, Any]] = None) -> Tuple[Dict[str, Any], Dict[str, dict]]:
        """Starts the next chain episode (or options["episode"]); a seed re-configures the env
        with run.seed = seed and starts again at episode 0."""
        if seed is not None:
            if self.config_yaml is None:
                raise ValueError("reset(seed=...) needs the config_yaml the env was built with")
            self.config_yaml = _with_seed(self.config_yaml, seed)
            self._configure(self.config_yaml)
            self._episode = -1
        if options and "episode" in options:
            self._episode = int(options["episode"])
        else:
            self._episode = (self._episode + 1) % max(self.total_episodes, 1)
        response = self.client.reset(self._episode)
        self._t = 0
        self.agents = list(self.possible_agents)
        self.last_episode = None
        self.phase = response.phase
        self.user_positions = [c[:2] for c in _columns(response.user_positions)]
        self.uav_positions = _columns(response.uav_positions)
        obs = _columns(response.observations)
        observations = {a: self._obs(obs[i]) for i, a in enumerate(self.possible_agents)}
        infos = {a: {"phase": response.phase, "episode": response.episode,
                     "episode_in_phase": response.episode_in_phase,
                     "position": self.uav_positions[i]}
                 for i, a in enumerate(self.possible_agents)}
        return observations, infos

    def step(self, actions: Dict[str, int]):
        """One env step with every live agent's action; returns observations, rewards,
        terminations, truncations, infos (dicts by agent)."""
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"step: no action for {', '.join(missing)}")
        response = self.client.step(
            self._t, {self.possible_agents.index(a): int(actions[a]) for a in self.agents})
        self._t = response.t
        obs = _columns(response.observations)
        rewards_k = _columns(response.rewards)  # K x N: column i = r_i
        self.uav_positions = _columns(response.uav_positions)
        kpis = {f.name: getattr(response.kpis, f.name)
                for f in response.kpis.DESCRIPTOR.fields}
        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for i, a in enumerate(self.possible_agents):
            if a not in self.agents:
                continue
            observations[a] = self._obs(obs[i])
            rewards[a] = sum(w * r for w, r in zip(self.weights, rewards_k[i]))
            terminations[a] = False
            truncations[a] = bool(response.done)
            infos[a] = {"reward_vector": dict(zip(OBJECTIVES, rewards_k[i])),
                        "energy_j": response.energy_j[i] if i < len(response.energy_j) else 0.0,
                        "position": self.uav_positions[i], "kpis": kpis,
                        "total_reward": response.total_reward}
        if response.done:
            self.last_episode = response.episode
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def observation_space(self, agent: str):
        return self._observation_space

    def action_space(self, agent: str):
        return self._action_space

    def state(self):
        """The global state s(t) (the GBS's critic input)."""
        return self._obs(list(self.client.get_state().state))

    def render(self) -> None:
        return None

    def close(self) -> None:
        self.client.close()

    @property
    def num_agents(self) -> int:
        return len(self.agents)

    @property
    def max_num_agents(self) -> int:
        return len(self.possible_agents)

    # -- internals -----------------------------------------------------------------------------

    def _configure(self, config_yaml: str) -> None:
        response = self.client.configure(config_yaml)
        self.horizon = response.horizon
        self.total_episodes = response.total_episodes
        self.phases = [(p.name, p.environment, p.num_users, p.episodes) for p in response.phases]
        self._learn_sizes(response.obs_dim, response.num_uavs, response.num_actions)

    def _learn_sizes(self, obs_dim: int, num_uavs: int, num_actions: Optional[int]) -> None:
        if not hasattr(self, "total_episodes"):
            self.total_episodes, self.horizon, self.phases = 1, 0, []
        self.obs_dim = obs_dim
        self.possible_agents = [f"uav_{i}" for i in range(num_uavs)]
        n = num_actions or NUM_ACTIONS
        if _gym is not None:
            self._observation_space = _gym.spaces.Box(-float("inf"), float("inf"), (obs_dim,),
                                                      dtype=_np.float64)
            self._action_space = _gym.spaces.Discrete(n)
        else:
            self._observation_space = PlainBox(-float("inf"), float("inf"), (obs_dim,))
            self._action_space = PlainDiscrete(n, ACTION_NAMES[:n])

    def _obs(self, values: List[float]):
        return _np.asarray(values, dtype=_np.float64) if _np is not None else values
