#!/usr/bin/env python3
"""ScflParallelEnv (clients/python) against the PettingZoo ParallelEnv contract, on real scfl-env
processes on loopback.

usage: parallel_env_api_test.py SOURCE_DIR BIN_DIR STUBS_DIR

PettingZoo is not a Debian package, so the checks of pettingzoo/test/parallel_test.py
(parallel_api_test) and pettingzoo/test/seed_test.py (parallel_seed_test) are written here for
this env, stricter where PettingZoo only warns (a live agent's missing key, a dead agent's extra
key, no agents left while some were never done are failures here). When PettingZoo is installed,
its own two tests are run too (PYTHONPATH=DIR with DIR holding the `gymnasium` and `pettingzoo`
packages of their sources runs them on Debian's python3 and numpy). On top: the observations
and states lie in bounded spaces that match docs/model.md (the env's raw values, before the
client's rounding clip), the spaces are the same objects across calls and seeded resets, and the
plain Box / Discrete stand-ins used without gymnasium keep their contract.
"""
import math
import os
import subprocess
import sys
import tempfile
import unittest
import warnings

if os.environ.get("SCFL_TEST_WITHOUT_NUMPY") == "1":  # the client's list-and-PlainBox path
    sys.modules["numpy"] = None  # import numpy raises ImportError

SOURCE, BIN, STUBS = sys.argv[1:4]
del sys.argv[1:4]
sys.path.insert(0, os.path.join(SOURCE, "clients", "python"))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
os.environ["SCFL_PYTHON_STUBS"] = STUBS

import yaml  # noqa: E402  (python3-yaml, like the client's config handling)

from procs import Service  # noqa: E402

from scfl_client import EnvClient, ScflParallelEnv  # noqa: E402
from scfl_client import parallel_env as pe  # noqa: E402

try:
    import numpy as np
except ImportError:
    np = None
try:
    import pettingzoo
except ImportError:
    pettingzoo = None

SMOKE = os.path.join(SOURCE, "configs", "smoke.yaml")
with open(SMOKE) as _f:
    SMOKE_YAML = _f.read()


def other_config() -> str:
    """Another layout: N = 3, G = 2, a 2 x 2 global grid, S = 4, UAVs allowed down to 20 m
    (a larger spectral-efficiency bound), a longer horizon."""
    config = yaml.safe_load(SMOKE_YAML)
    config["env"].update({"num_uavs": 3, "initial_xy": [[500, 500], [1500, 500], [1000, 1500]],
                          "obs_grid": 2, "obs_global_grid": 2, "state_grid": 4, "h_min_m": 20,
                          "h_init_m": 30, "horizon": 40})
    return yaml.safe_dump(config, sort_keys=False)


def data_equivalence(a, b) -> bool:
    """gymnasium.utils.env_checker.data_equivalence: same types, same keys, same values (arrays:
    same dtype, shape and values)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(data_equivalence(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(data_equivalence(x, y) for x, y in zip(a, b))
    if np is not None and isinstance(a, np.ndarray):
        return a.shape == b.shape and a.dtype == b.dtype and bool(np.array_equal(a, b))
    return a == b


def within(values, low, high, tol=0.0):
    return [(k, v, lo, hi) for k, (v, lo, hi) in enumerate(zip(values, low, high))
            if not (lo - tol <= v <= hi + tol)]


def sample_action(env, obs, agent):  # parallel_test.py's sample_action
    agent_obs = obs[agent]
    if isinstance(agent_obs, dict) and "action_mask" in agent_obs:
        return env.action_space(agent).sample(mask=agent_obs["action_mask"])
    return env.action_space(agent).sample()


class ParallelEnvApiTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp(prefix="scfl_pzapi_")
        argv = [os.path.join(BIN, "scfl-env"), "--listen", "127.0.0.1:0", "--insecure"]
        cls.services = [Service(argv, f"env{k}", cls.tmp) for k in range(2)]

    @classmethod
    def tearDownClass(cls):
        codes = [s.stop() for s in cls.services]
        assert codes == [0, 0], codes

    def make_env(self, k=0, config=SMOKE_YAML):
        env = ScflParallelEnv(EnvClient(self.services[k].address), config_yaml=config)
        self.addCleanup(env.close)
        return env

    # -- the first failure and the class's surface --------------------------------------

    def test_unwrapped_metadata_render_mode(self):
        env = self.make_env()
        self.assertIs(env.unwrapped, env)  # issue 21: "object has no attribute 'unwrapped'"
        self.assertIs(env.unwrapped.unwrapped, env)
        if pettingzoo is not None:
            self.assertIsInstance(env, pettingzoo.ParallelEnv)
            from pettingzoo.utils.wrappers import BaseWrapper
            self.assertNotIsInstance(env.unwrapped, BaseWrapper)
        self.assertEqual(env.metadata["name"], "scfl_uav_swarm_v1")
        self.assertEqual(env.metadata["render_modes"], [])
        self.assertTrue(env.metadata["is_parallelizable"])
        self.assertIsNone(env.render_mode)
        self.assertIsNone(env.render())
        self.assertEqual(str(env), "scfl_uav_swarm_v1")
        with self.assertRaises(ValueError):
            ScflParallelEnv(EnvClient(self.services[0].address), config_yaml=SMOKE_YAML,
                            render_mode="human")
        self.assertEqual(env.possible_agents, ["uav_0", "uav_1", "uav_2", "uav_3"])
        self.assertEqual(env.agents, [])  # no episode before reset
        self.assertEqual(env.max_num_agents, 4)
        env.reset(seed=1)
        self.assertEqual(env.agents, env.possible_agents)
        self.assertIsNot(env.agents, env.possible_agents)
        self.assertEqual(env.num_agents, 4)

    # -- parallel_api_test ----------------------------------------------------------------------

    def run_parallel_api_checks(self, env, num_cycles):
        env.max_cycles = num_cycles
        self.assertTrue(hasattr(env, "possible_agents"))
        # reset takes seed and options
        env.reset(seed=0, options={"options": 1})
        episodes = 0
        for _ in range(2):  # MAX_RESETS
            obs, infos = env.reset()
            self.assertIsInstance(obs, dict)
            self.assertIsInstance(infos, dict)
            self.assertLessEqual(set(env.agents), set(obs))
            self.assertLessEqual(set(env.agents), set(infos))
            self.assertEqual(set(obs), set(env.agents))
            terminated = dict.fromkeys(env.agents, False)
            truncated = dict.fromkeys(env.agents, False)
            live_agents = set(env.agents)
            has_finished = set()
            cycles = 0
            for _ in range(num_cycles):
                actions = {agent: sample_action(env, obs, agent) for agent in env.agents
                           if (agent in terminated and not terminated[agent])
                           or (agent in truncated and not truncated[agent])}
                obs, rew, terminated, truncated, info = env.step(actions)
                cycles += 1
                for agent in env.agents:
                    self.assertNotIn(agent, has_finished, "agent cannot be revived once dead")
                    live_agents.add(agent)
                for name, value in (("observation", obs), ("reward", rew),
                                    ("terminated", terminated), ("truncated", truncated),
                                    ("info", info)):
                    self.assertIsInstance(value, dict, name)
                    # PettingZoo warns; here a live agent without a key, or a dead one with
                    # one, is a failure.
                    self.assertEqual(set(value), live_agents, name)
                for agent in live_agents:
                    self.assertIsInstance(rew[agent], float)
                    self.assertTrue(math.isfinite(rew[agent]))
                    self.assertIsInstance(terminated[agent], bool)
                    self.assertIsInstance(truncated[agent], bool)
                    self.assertIsInstance(info[agent], dict)
                    self.assertTrue(env.observation_space(agent).contains(obs[agent]))
                self.assertLessEqual(set(env.agents), set(env.possible_agents),
                                     "possible_agents defined but does not contain all agents")
                has_finished |= {a for a in live_agents if terminated[a] or truncated[a]}
                if not env.agents:
                    self.assertEqual(has_finished, set(env.possible_agents),
                                     "no agents present but not all are terminated or truncated")
                for agent in env.agents:
                    self.assertIs(env.observation_space(agent), env.observation_space(agent))
                    self.assertIs(env.action_space(agent), env.action_space(agent))
                live_agents -= {a for a in live_agents if terminated[a] or truncated[a]}
                self.assertEqual(set(env.agents), live_agents)
                if not live_agents:
                    break
            if num_cycles >= env.horizon:
                self.assertEqual(cycles, env.horizon)  # ended by truncation at the horizon
                self.assertEqual(env.agents, [])
                episodes += 1
        return episodes

    def test_parallel_api_checks_at_10_50_and_1000_cycles(self):
        env = self.make_env()
        self.assertEqual(env.horizon, 20)
        self.assertEqual(self.run_parallel_api_checks(env, 10), 0)  # cut before the horizon
        self.assertEqual(self.run_parallel_api_checks(env, 50), 2)
        self.assertEqual(self.run_parallel_api_checks(env, 1000), 2)

    def test_parallel_api_checks_on_another_layout(self):
        env = self.make_env(config=other_config())
        self.assertEqual(env.possible_agents, ["uav_0", "uav_1", "uav_2"])
        self.assertEqual(env.observation_space("uav_0").shape, (6 + 6 + 8 + 2 + 8,))
        self.assertEqual(env.state_space.shape, (18 + 16,))
        self.assertEqual(self.run_parallel_api_checks(env, 1000), 2)

    def test_pettingzoo_own_tests_when_installed(self):
        if pettingzoo is None:
            self.skipTest("PettingZoo not installed (the checks above are its tests' checks)")
        from pettingzoo.test import parallel_api_test, parallel_seed_test
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a PettingZoo warning fails the test
            for cycles in (10, 50, 1000):
                parallel_api_test(self.make_env(), num_cycles=cycles)
            envs = iter([self.make_env(0), self.make_env(1)])
            parallel_seed_test(lambda: next(envs))

    def test_step_after_the_episode_and_bad_actions_are_refused(self):
        env = self.make_env()
        env.reset(seed=2)
        with self.assertRaises(ValueError):
            env.step({a: 0 for a in env.agents[1:]})  # a live agent without an action
        with self.assertRaises(ValueError):
            env.step({a: 7 for a in env.agents})  # not in Discrete(7)
        while env.agents:
            _, _, terminations, truncations, _ = env.step({a: 0 for a in env.agents})
        self.assertFalse(any(terminations.values()))  # no terminal state: a time limit
        self.assertTrue(all(truncations.values()))
        with self.assertRaises(RuntimeError):
            env.step({a: 0 for a in env.possible_agents})

    # -- spaces ---------------------------------------------------------------------------------

    def test_spaces_are_bounded_stable_and_per_agent(self):
        env = self.make_env()
        obs_spaces = {a: env.observation_space(a) for a in env.possible_agents}
        act_spaces = {a: env.action_space(a) for a in env.possible_agents}
        state_space = env.state_space
        for a in env.possible_agents:
            o, s = obs_spaces[a], act_spaces[a]
            self.assertEqual(o.shape, (35,))  # docs/model.md: 6 + 3(N-1) + 2 G^2 + 2 = 35
            self.assertEqual(str(o.dtype), "float64")
            self.assertTrue(o.is_bounded("both"))
            self.assertTrue(all(math.isfinite(v) for v in list(o.low) + list(o.high)))
            self.assertEqual(s.n, 7)
            self.assertIs(env.observation_spaces[a], o)
            self.assertIs(env.action_spaces[a], s)
        self.assertEqual(len({id(s) for s in act_spaces.values()}), 4)  # one per agent (seeding)
        self.assertEqual(state_space.shape, (88,))  # 6N + S^2
        self.assertTrue(state_space.is_bounded("both"))
        for seed in (5, None, 6):
            env.reset(seed=seed)
            while env.agents:
                env.step({a: act_spaces[a].sample() for a in env.agents})
            for a in env.possible_agents:
                self.assertIs(env.observation_space(a), obs_spaces[a])
                self.assertIs(env.action_space(a), act_spaces[a])
            self.assertIs(env.state_space, state_space)
        # The bounds of docs/model.md, feature by feature.
        low, high = list(obs_spaces["uav_0"].low), list(obs_spaces["uav_0"].high)
        self.assertEqual(low[:6] + high[:6], [0, 0, 0, -1, -1, -1] + [1] * 6)
        self.assertEqual(low[6:15] + high[6:15], [-1] * 9 + [1] * 9)
        se_max = pe.spectral_efficiency_bound({}, 80.0)
        self.assertAlmostEqual(se_max, 1.643, places=3)
        self.assertEqual(high[15:33], [1.0, se_max] * 9)
        self.assertEqual(low[15:35], [0.0] * 20)
        self.assertEqual(high[33:35], [1.0, 1.0])
        self.assertEqual(list(state_space.low), ([0.0] * 3 + [-1.0] * 3) * 4 + [0.0] * 64)
        self.assertEqual(list(state_space.high), [1.0] * 88)
        # contains refuses what is outside.
        space = obs_spaces["uav_0"]
        inside = list(low)
        self.assertTrue(space.contains(self.vector(inside)))
        self.assertFalse(space.contains(self.vector(inside[:-1])))
        self.assertFalse(space.contains(self.vector([low[0] - 0.1] + inside[1:])))
        self.assertFalse(space.contains(self.vector(inside[:16] + [se_max * 1.01] + inside[17:])))
        self.assertFalse(act_spaces["uav_0"].contains(-1))
        self.assertFalse(act_spaces["uav_0"].contains(7))
        self.assertTrue(act_spaces["uav_0"].contains(6))

    @staticmethod
    def vector(values):
        return np.asarray(values, dtype=np.float64) if np is not None else list(values)

    def check_raw_values_in_bounds(self, config, policy):
        """Every o_i and s(t) the env sends (before the client's clip) is inside the spaces,
        over the whole chain of the config; returns the largest footprint SE seen."""
        env = self.make_env(config=config)
        obs_low, obs_high = env._obs_bounds
        state_low, state_high = env._state_bounds
        g = int(yaml.safe_load(config)["env"].get("obs_grid", 3))
        first_se = 6 + 3 * (len(env.possible_agents) - 1) + 1
        se_seen = 0.0
        client = env.client
        for episode in range(env.total_episodes):
            response = client.reset(episode)
            raw = pe._columns(response.observations)
            states = [list(response.state)]
            t = 0
            while True:
                for o in raw:
                    self.assertEqual(within(o, obs_low, obs_high, 1e-12), [], f"episode {episode}")
                    se_seen = max([se_seen] + o[first_se:first_se + 2 * g * g:2])
                for s in states:
                    self.assertEqual(within(s, state_low, state_high, 1e-12), [])
                if t == env.horizon:
                    break
                step = client.step(t, {i: policy(t, i) for i in range(len(env.possible_agents))})
                t = step.t
                raw, states = pe._columns(step.observations), [list(step.state)]
        # And through the env: every observation and state contained (strictly).
        env.reset(seed=4)
        self.assertTrue(env.state_space.contains(env.state()))
        while env.agents:
            obs, *_ = env.step({a: policy(env._t, i) for i, a in enumerate(env.agents)})
            for a, o in obs.items():
                self.assertTrue(env.observation_space(a).contains(o), a)
            self.assertTrue(env.state_space.contains(env.state()))
        return se_seen, env.se_max

    def test_observations_and_states_lie_in_the_spaces(self):
        import random
        rng = random.Random(11)
        se_seen, se_max = self.check_raw_values_in_bounds(SMOKE_YAML,
                                                          lambda t, i: rng.randrange(7))
        self.assertGreater(se_seen, 0.0)
        self.assertLess(se_seen, se_max)
        # Down to H_min = 20 m (6 = -h), then wandering: the largest SE the bound has to hold.
        descend = lambda t, i: 6 if t < 4 else rng.choice((0, 1, 2, 3, 4))  # noqa: E731
        se_seen, se_max = self.check_raw_values_in_bounds(other_config(), descend)
        self.assertAlmostEqual(se_max, pe.spectral_efficiency_bound({}, 20.0))
        self.assertGreater(se_seen, 0.0)
        self.assertLess(se_seen, se_max)
        print(f"largest footprint SE at H_min = 20 m: {se_seen:.3f} (bound {se_max:.3f})")

    # -- parallel_seed_test and reproduction ----------------------------------------------------

    def test_parallel_seed_checks(self):
        env1, env2 = self.make_env(0), self.make_env(1)  # one environment per EnvService

        def seed_spaces(env):
            for i, agent in enumerate(env.agents):
                env.action_space(agent).seed(42 + i)
                env.observation_space(agent).seed(42 + i)

        env1.reset(seed=42)
        env2.reset(seed=42)
        seed_spaces(env1)
        seed_spaces(env2)
        for agent in env1.agents:
            self.assertTrue(data_equivalence(env1.observation_space(agent).sample(),
                                             env2.observation_space(agent).sample()))
        obs1, infos1 = env1.reset(seed=42)
        obs2, infos2 = env2.reset(seed=42)
        self.assertTrue(data_equivalence(obs1, obs2))
        self.assertTrue(data_equivalence(infos1, infos2))
        for i, agent in enumerate(env1.agents):
            env1.action_space(agent).seed(42 + i)
            env2.action_space(agent).seed(42 + i)
        steps = 0
        while env1.agents:  # the whole episode (PettingZoo's test stops after one step)
            actions1 = {a: env1.action_space(a).sample() for a in env1.agents}
            actions2 = {a: env2.action_space(a).sample() for a in env2.agents}
            self.assertTrue(data_equivalence(actions1, actions2), "Incorrect action seeding")
            out1, out2 = env1.step(actions1), env2.step(actions2)
            steps += 1
            for name, a, b in zip(("observations", "rewards", "terminations", "truncations",
                                   "infos"), out1, out2):
                self.assertTrue(data_equivalence(a, b), f"step {steps}: incorrect {name}")
            self.assertTrue(data_equivalence(env1.state(), env2.state()))
        self.assertEqual(steps, env1.horizon)
        self.assertEqual(env2.agents, [])

    def test_a_seed_reproduces_an_episode_and_another_seed_does_not(self):
        env = self.make_env()
        import random
        rng = random.Random(3)
        plan = [[rng.randrange(7) for _ in env.possible_agents] for _ in range(env.horizon)]

        def play(seed):
            record = [env.reset(seed=seed)]
            for actions in plan:
                record.append(env.step(dict(zip(env.possible_agents, actions))))
            self.assertEqual(env.agents, [])
            return record

        first, other, again = play(7), play(8), play(7)
        self.assertTrue(data_equivalence(first, again))
        self.assertFalse(data_equivalence(first[0][0], other[0][0]))  # other users, other obs
        # reset() without a seed moves on through the chain, and options pick an episode.
        env.reset(seed=7)
        obs_next, _ = env.reset()
        self.assertFalse(data_equivalence(obs_next, first[0][0]))
        obs_back, _ = env.reset(options={"episode": 0})
        self.assertTrue(data_equivalence(obs_back, first[0][0]))

    # -- the stand-ins used without gymnasium ---------------------------------------------------

    def test_every_check_again_without_numpy(self):
        if np is None:
            self.skipTest("this run is the one without numpy")
        out = subprocess.run([sys.executable, os.path.abspath(__file__), SOURCE, BIN, STUBS],
                             env={**os.environ, "SCFL_TEST_WITHOUT_NUMPY": "1"},
                             capture_output=True, text=True, timeout=240)
        self.assertEqual(out.returncode, 0, out.stderr[-4000:])
        self.assertIn("OK", out.stderr)

    def test_plain_spaces(self):
        box = pe.PlainBox([0.0, -1.0, 0.0], [1.0, 1.0, 2.5])
        self.assertEqual(box.shape, (3,))
        self.assertEqual(str(box.dtype), "float64")
        self.assertEqual(list(box.low), [0.0, -1.0, 0.0])
        self.assertEqual(list(box.high), [1.0, 1.0, 2.5])
        self.assertTrue(box.is_bounded())
        box.seed(9)
        a = [box.sample() for _ in range(50)]
        box.seed(9)
        b = [box.sample() for _ in range(50)]
        self.assertTrue(data_equivalence(a, b))
        self.assertTrue(all(box.contains(x) and x in box for x in a))
        self.assertFalse(box.contains([0.5, 0.0]))
        self.assertFalse(box.contains([0.5, 0.0, 2.6]))
        self.assertFalse(box.contains([float("nan"), 0.0, 0.0]))
        self.assertFalse(box.contains("abc"))
        with self.assertRaises(ValueError):
            pe.PlainBox([1.0], [0.0])
        d = pe.PlainDiscrete(7, pe.ACTION_NAMES)
        self.assertEqual(d.n, 7)
        self.assertEqual(d.seed(4), [4])
        xs = [d.sample() for _ in range(200)]
        d.seed(4)
        self.assertEqual(xs, [d.sample() for _ in range(200)])
        self.assertEqual(set(xs), set(range(7)))
        self.assertTrue(all(d.contains(x) for x in xs))
        self.assertFalse(d.contains(7) or d.contains(-1) or d.contains(1.0) or d.contains(True))
        self.assertEqual(d.sample(mask=[0, 0, 1, 0, 0, 0, 0]), 2)
        if np is not None:
            self.assertTrue(d.contains(np.int64(3)))
            self.assertTrue(box.contains(np.zeros(3)))
            self.assertFalse(box.contains(np.zeros((3, 1))))


if __name__ == "__main__":
    unittest.main(verbosity=2)
