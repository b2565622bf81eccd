"""A PettingZoo ParallelEnv over a running scfl-env (EnvService over gRPC).

    env = ScflParallelEnv(EnvClient("127.0.0.1:50051"), config_yaml=open("configs/smoke.yaml").read())
    observations, infos = env.reset(seed=1)
    while env.agents:
        actions = {agent: env.action_space(agent).sample() for agent in env.agents}
        observations, rewards, terminations, truncations, infos = env.step(actions)

When PettingZoo is installed, ScflParallelEnv subclasses `pettingzoo.ParallelEnv` (so
`pettingzoo.test.parallel_api_test` / `parallel_seed_test` take it as is); without it, it is a
plain class with the same surface: `metadata` ("name", "render_modes", "is_parallelizable"),
`render_mode` (None: nothing is drawn), `unwrapped` (itself), `possible_agents` / `agents`,
`observation_space(agent)` / `action_space(agent)` (the same object at every call, one per agent;
also as the dicts `observation_spaces` / `action_spaces`), `state()` and `state_space`,
`reset(seed, options)`, `step(actions)`, `render()`, `close()`, `num_agents`, `max_num_agents`.

Agents are "uav_0" .. "uav_{N-1}". An observation is o_i(t) (SPEC 5, docs/model.md), a float64
numpy array when numpy is installed, else a list of floats; an action is an int in [0, 7) (hover,
+x, -x, +y, -y, +h, -h). The reward of an agent is w . r_i, its raw reward vector r_i (K = 5
objectives: ee, fair, load, cov, qos) weighted by env.reward.weights of the config, so the
rewards sum to the env's total_reward. No state is terminal: an episode ends at the horizon,
every agent is truncated (a time limit) and env.agents becomes empty. infos[agent] holds the raw
reward vector, the UAV's position and energy, and the network KPIs of the step; env.last_episode
the episode's row of episodes.csv when it ended.

Seeding: reset(seed=s) re-configures the env with run.seed = s and starts again at chain episode
0, so the same seed gives the same users and, for the same actions, the same observations,
rewards and infos (the env draws nothing from the actions). reset() without a seed plays the
next chain episode; options={"episode": e} plays chain episode e. Seeding needs the config text
(config_yaml). One EnvService holds one environment: two ScflParallelEnv on one scfl-env would
step the same world, so give each its own scfl-env (parallel_seed_test's two envs need two).

Spaces (feature_bounds below, from docs/model.md and core/env/swarm_env.cc's Observe):
  own position x/X, y/Y, (h - H_min)/(H_max - H_min)         [0, 1]  (C1, C2 keep the UAV in D)
  own velocity in moves per step                             [-1, 1] (one move at most, clipped)
  other UAVs' relative positions dx/X, dy/Y, dh/(H_max-H_min) [-1, 1]
  footprint grid, per cell: share of all M users             [0, 1]
                            mean log2(1 + SINR)/10          [0, se_max]
  load share M_i/M, coverage share                           [0, 1]
  global grid (obs_global_grid > 0), per cell: both shares   [0, 1]
  state: each UAV's position [0, 1]^3 and velocity [-1, 1]^3, then the S x S occupancy [0, 1]
se_max = log2(1 + SNR_max)/10 with SNR_max the free-space received power of a UAV at H_min
straight above a user over the noise, P_UAV + G_UAV - FSPL(H_min, f_c) - (N_0 + 10 log10 B + NF)
(every environment's excess loss eta is >= 0 and interference only lowers the SINR): 1.643 with
the paper's values (H_min = 80 m, 2 GHz, 23 dBm, 2 dBi, 20 MHz). It is read from the config's
env section (channel, h_min_m, obs_grid, obs_global_grid, state_grid; the paper's values for
what is not given). The observation is the env's own, clipped to these bounds only to absorb
last-bit rounding (tests/deploy/parallel_env_api_test.py checks the env's raw values against
them).

Spaces are gymnasium.spaces (Box, Discrete) when gymnasium is installed, else PlainBox /
PlainDiscrete: minimal stand-ins with the fields PettingZoo's tests and a policy use: `shape`,
`dtype`, `low` / `high` (per element), `n` / `start`, `sample()`, `contains(x)` (also `x in
space`), `seed(s)` (a private random.Random; the same seed, the same samples).
"""
from __future__ import annotations

import math
import random
import re
from typing import Any, Dict, List, Optional, Sequence, Tuple

from .client import EnvClient

NUM_ACTIONS = 7
ACTION_NAMES = ("hover", "+x", "-x", "+y", "-y", "+h", "-h")
OBJECTIVES = ("ee", "fair", "load", "cov", "qos")
DEFAULT_WEIGHTS = (0.2, 0.3, 0.8, 1.2, 0.8)  # core/env/rewards.h
# The paper's values of what the bounds depend on (core/env/channel.h, core/env/swarm_env.h).
DEFAULT_CHANNEL = {"carrier_hz": 2e9, "bandwidth_hz": 20e6, "noise_dbm_per_hz": -174.0,
                   "noise_figure_db": 0.0, "uav_tx_dbm": 23.0, "uav_gain_dbi": 2.0}
DEFAULT_H_MIN_M = 80.0
DEFAULT_OBS_GRID, DEFAULT_OBS_GLOBAL_GRID, DEFAULT_STATE_GRID = 3, 0, 8
SPEED_OF_LIGHT = 299792458.0

try:  # optional
    import numpy as _np
except ImportError:  # pragma: no cover
    _np = None
try:  # optional
    import gymnasium as _gym
except ImportError:
    _gym = None
try:  # optional: a real pettingzoo.ParallelEnv when PettingZoo is installed
    from pettingzoo import ParallelEnv as _ParallelEnvBase
except ImportError:
    _ParallelEnvBase = object


def _is_int(x: Any) -> bool:
    if isinstance(x, bool):
        return False
    if isinstance(x, int):
        return True
    return _np is not None and isinstance(x, _np.integer)


class PlainDiscrete:
    """Discrete(n) without gymnasium: {start, ..., start + n - 1}."""

    def __init__(self, n: int, names: Tuple[str, ...] = (), seed: Optional[int] = None,
                 start: int = 0):
        self.n, self.start, self.names = int(n), int(start), tuple(names)
        self.dtype = _np.dtype(_np.int64) if _np is not None else "int64"
        self.shape: Tuple[int, ...] = ()
        self._rng = random.Random(seed)

    def seed(self, seed: Optional[int] = None) -> List[Optional[int]]:
        self._rng = random.Random(seed)
        return [seed]

    def sample(self, mask: Any = None) -> int:
        if mask is not None:
            allowed = [self.start + i for i in range(self.n) if mask[i]]
            return self._rng.choice(allowed) if allowed else self.start
        return self.start + self._rng.randrange(self.n)

    def contains(self, x: Any) -> bool:
        if _np is not None and isinstance(x, _np.ndarray) and x.shape == ():
            x = x.item() if _np.issubdtype(x.dtype, _np.integer) else x
        return _is_int(x) and self.start <= int(x) < self.start + self.n

    __contains__ = contains

    def __repr__(self) -> str:
        return f"PlainDiscrete({self.n})"


class PlainBox:
    """Box(low, high, shape) without gymnasium: float64 vectors with per-element bounds."""

    def __init__(self, low: Sequence[float], high: Sequence[float], seed: Optional[int] = None):
        if len(low) != len(high):
            raise ValueError("PlainBox: low and high differ in length")
        if any(not (lo <= hi) for lo, hi in zip(low, high)):
            raise ValueError("PlainBox: a low bound above its high bound")
        self.shape = (len(low),)
        if _np is not None:
            self.low = _np.asarray(low, dtype=_np.float64)
            self.high = _np.asarray(high, dtype=_np.float64)
            self.dtype = _np.dtype(_np.float64)
        else:
            self.low, self.high = list(map(float, low)), list(map(float, high))
            self.dtype = "float64"
        self._rng = random.Random(seed)

    def seed(self, seed: Optional[int] = None) -> List[Optional[int]]:
        self._rng = random.Random(seed)
        return [seed]

    def is_bounded(self, manner: str = "both") -> bool:
        below = all(math.isfinite(v) for v in self.low)
        above = all(math.isfinite(v) for v in self.high)
        return {"both": below and above, "below": below, "above": above}[manner]

    def sample(self):
        values = [self._rng.uniform(lo, hi) for lo, hi in zip(self.low, self.high)]
        return _np.asarray(values, dtype=_np.float64) if _np is not None else values

    def contains(self, x: Any) -> bool:
        try:
            values = [float(v) for v in x]
        except (TypeError, ValueError):
            return False
        if _np is not None and isinstance(x, _np.ndarray) and x.shape != self.shape:
            return False
        if len(values) != self.shape[0]:
            return False
        return all(math.isfinite(v) and lo <= v <= hi
                   for v, lo, hi in zip(values, self.low, self.high))

    __contains__ = contains

    def __repr__(self) -> str:
        return f"PlainBox({min(self.low)}, {max(self.high)}, {self.shape}, float64)"


def fspl_db(distance_m: float, carrier_hz: float) -> float:
    """Free-space path loss 20 log10(4 pi f d / c), dB (core/env/channel.h's FsplDb)."""
    return 20.0 * math.log10(4.0 * math.pi * carrier_hz * distance_m / SPEED_OF_LIGHT)


def spectral_efficiency_bound(channel: Dict[str, float], h_min_m: float) -> float:
    """The largest value of the footprint grid's log2(1 + SINR)/10 feature: the SNR of a UAV at
    H_min straight above a user in free space (no excess loss, no interference)."""
    c = {**DEFAULT_CHANNEL, **(channel or {})}
    noise_dbm = c["noise_dbm_per_hz"] + 10.0 * math.log10(c["bandwidth_hz"]) + c["noise_figure_db"]
    snr_db = c["uav_tx_dbm"] + c["uav_gain_dbi"] - fspl_db(h_min_m, c["carrier_hz"]) - noise_dbm
    return math.log2(1.0 + 10.0 ** (snr_db / 10.0)) / 10.0


def feature_bounds(num_uavs: int, obs_grid: int, obs_global_grid: int, state_grid: int,
                   se_max: float) -> Tuple[List[float], List[float], List[float], List[float]]:
    """(obs_low, obs_high, state_low, state_high) of o_i and s(t) (docs/model.md)."""
    kin_low, kin_high = [0.0] * 3 + [-1.0] * 3, [1.0] * 6
    obs_low = kin_low + [-1.0] * (3 * (num_uavs - 1))
    obs_high = kin_high + [1.0] * (3 * (num_uavs - 1))
    for _ in range(obs_grid * obs_grid):
        obs_low += [0.0, 0.0]
        obs_high += [1.0, se_max]
    obs_low += [0.0, 0.0]
    obs_high += [1.0, 1.0]
    obs_low += [0.0] * (2 * obs_global_grid * obs_global_grid)
    obs_high += [1.0] * (2 * obs_global_grid * obs_global_grid)
    state_low = kin_low * num_uavs + [0.0] * (state_grid * state_grid)
    state_high = kin_high * num_uavs + [1.0] * (state_grid * state_grid)
    return obs_low, obs_high, state_low, state_high


def _env_section(config_yaml: Optional[str]) -> Dict[str, Any]:
    if not config_yaml:
        return {}
    try:
        import yaml  # python3-yaml
    except ImportError:
        return {}
    return ((yaml.safe_load(config_yaml) or {}).get("env") or {})


def _grids(env: Dict[str, Any], num_uavs: int, obs_dim: int,
           state_dim: int) -> Tuple[int, int, int]:
    """G, G_g and S: the config's (the paper's values when not given), checked against the env's
    obs_dim and state_dim; without a config, the sizes that explain them (G_g = 0 first)."""
    g = int(env.get("obs_grid", DEFAULT_OBS_GRID))
    gg = int(env.get("obs_global_grid", DEFAULT_OBS_GLOBAL_GRID))
    s = int(env.get("state_grid", DEFAULT_STATE_GRID))
    rest = obs_dim - 6 - 3 * (num_uavs - 1) - 2
    if 2 * g * g + 2 * gg * gg != rest:
        found = [(a, b) for b in range(0, 17) for a in range(1, 16)
                 if 2 * a * a + 2 * b * b == rest]
        if not found:
            raise ValueError(f"obs_dim {obs_dim} is not 6 + 3(N-1) + 2G^2 + 2 + 2G_g^2 "
                             f"for N = {num_uavs}")
        g, gg = found[0]
    if 6 * num_uavs + s * s != state_dim:
        s = int(round(math.sqrt(max(state_dim - 6 * num_uavs, 0))))
        if 6 * num_uavs + s * s != state_dim:
            raise ValueError(f"state_dim {state_dim} is not 6N + S^2 for N = {num_uavs}")
    return g, gg, s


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


class ScflParallelEnv(_ParallelEnvBase):
    """The PettingZoo ParallelEnv API over EnvService (see the module's doc)."""

    metadata = {"name": "scfl_uav_swarm_v1", "render_modes": [], "is_parallelizable": True}

    def __init__(self, client: EnvClient, config_yaml: Optional[str] = None,
                 weights: Optional[Tuple[float, ...]] = None, render_mode: Optional[str] = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r}: this env draws nothing (None only)")
        self.client = client
        self.config_yaml = config_yaml
        self.weights = tuple(weights) if weights else _weights_of(config_yaml)
        self.render_mode = render_mode
        self.last_episode = None
        self._episode = -1  # the chain episode playing
        self._t = 0
        if config_yaml is not None:
            self._configure(config_yaml)
        else:  # an env configured at its start (scfl-env --config): learn its sizes
            reset = client.reset(0)
            self._learn_sizes(reset.observations.rows, len(reset.state), reset.observations.cols,
                              None)
        self.agents: List[str] = []

    # -- PettingZoo API ------------------------------------------------------------------------

    @property
    def unwrapped(self) -> "ScflParallelEnv":
        return self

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
        self._state = list(response.state)
        obs = _columns(response.observations)
        observations = {a: self._obs(obs[i]) for i, a in enumerate(self.possible_agents)}
        infos = {a: {"phase": response.phase, "episode": response.episode,
                     "episode_in_phase": response.episode_in_phase,
                     "position": self.uav_positions[i]}
                 for i, a in enumerate(self.possible_agents)}
        return observations, infos

    def step(self, actions: Dict[str, int]):
        """One env step with every live agent's action; returns observations, rewards,
        terminations, truncations, infos (dicts keyed by the live agents). Actions of agents not
        live are ignored."""
        if not self.agents:
            raise RuntimeError("step: no live agents (the episode ended); call reset() first")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"step: no action for {', '.join(missing)}")
        for a in self.agents:
            if not self._action_spaces[a].contains(actions[a]):
                raise ValueError(
                    f"step: action {actions[a]!r} of {a} is not in {self._action_spaces[a]}")
        response = self.client.step(
            self._t, {self.possible_agents.index(a): int(actions[a]) for a in self.agents})
        self._t = response.t
        self._state = list(response.state)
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
            rewards[a] = float(sum(w * r for w, r in zip(self.weights, rewards_k[i])))
            terminations[a] = False
            truncations[a] = bool(response.done)
            infos[a] = {"reward_vector": dict(zip(OBJECTIVES, rewards_k[i])),
                        "energy_j": response.energy_j[i] if i < len(response.energy_j) else 0.0,
                        "position": self.uav_positions[i], "kpis": kpis,
                        "total_reward": response.total_reward}
        if response.done:
            self.last_episode = response.episode
        self.agents = [a for a in self.agents if not (terminations[a] or truncations[a])]
        return observations, rewards, terminations, truncations, infos

    def observation_space(self, agent: str):
        return self._observation_spaces[agent]

    def action_space(self, agent: str):
        return self._action_spaces[agent]

    @property
    def observation_spaces(self) -> Dict[str, Any]:
        return dict(self._observation_spaces)

    @property
    def action_spaces(self) -> Dict[str, Any]:
        return dict(self._action_spaces)

    def state(self):
        """The global state s(t) (the GBS's critic input), in state_space."""
        if not hasattr(self, "_state"):
            self._state = list(self.client.get_state().state)
        return self._clip(self._state, self._state_bounds)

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

    def __str__(self) -> str:
        return self.metadata["name"]

    # -- internals -----------------------------------------------------------------------------

    def _configure(self, config_yaml: str) -> None:
        response = self.client.configure(config_yaml)
        self.horizon = response.horizon
        self.total_episodes = response.total_episodes
        self.phases = [(p.name, p.environment, p.num_users, p.episodes) for p in response.phases]
        self._learn_sizes(response.obs_dim, response.state_dim, response.num_uavs,
                          response.num_actions)

    def _learn_sizes(self, obs_dim: int, state_dim: int, num_uavs: int,
                     num_actions: Optional[int]) -> None:
        if not hasattr(self, "total_episodes"):
            self.total_episodes, self.horizon, self.phases = 1, 0, []
        sizes = (obs_dim, state_dim, num_uavs, num_actions)
        if getattr(self, "_sizes", None) == sizes:
            return  # the same spaces (objects, seeds) across seeded resets
        self._sizes = sizes
        self.obs_dim, self.state_dim = obs_dim, state_dim
        self.possible_agents = [f"uav_{i}" for i in range(num_uavs)]
        env = _env_section(self.config_yaml)
        g, gg, s = _grids(env, num_uavs, obs_dim, state_dim)
        self.se_max = spectral_efficiency_bound(env.get("channel") or {},
                                                float(env.get("h_min_m", DEFAULT_H_MIN_M)))
        obs_low, obs_high, state_low, state_high = feature_bounds(num_uavs, g, gg, s, self.se_max)
        self._obs_bounds = (obs_low, obs_high)
        self._state_bounds = (state_low, state_high)
        n = num_actions or NUM_ACTIONS
        self._observation_spaces = {a: self._box(obs_low, obs_high) for a in self.possible_agents}
        self._action_spaces = {a: (_gym.spaces.Discrete(n) if _gym is not None
                                   else PlainDiscrete(n, ACTION_NAMES[:n]))
                               for a in self.possible_agents}
        self.state_space = self._box(state_low, state_high)

    @staticmethod
    def _box(low: List[float], high: List[float]):
        if _gym is not None:
            return _gym.spaces.Box(_np.asarray(low, dtype=_np.float64),
                                   _np.asarray(high, dtype=_np.float64), dtype=_np.float64)
        return PlainBox(low, high)

    @staticmethod
    def _clip(values: List[float], bounds: Tuple[List[float], List[float]]):
        """The env's values inside the bounds: a no-op but for last-bit rounding."""
        low, high = bounds
        clipped = [min(max(v, lo), hi) for v, lo, hi in zip(values, low, high)]
        return _np.asarray(clipped, dtype=_np.float64) if _np is not None else clipped

    def _obs(self, values: List[float]):
        return self._clip(values, self._obs_bounds)
