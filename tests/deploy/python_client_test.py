#!/usr/bin/env python3
"""The Python client (clients/python) against a real scfl-env on loopback.

usage: python_client_test.py SOURCE_DIR BIN_DIR STUBS_DIR

The example drives the env with a random policy and evaluates the deployment it reached through
EnvService.EvaluateDeployment; its result must equal `scfl evaluate` on the same scenario (SPEC 7).
The ParallelEnv wrapper's shape (agents, spaces, rewards summing to the env's total reward,
truncation at the horizon) and the typed client's errors are checked on the same env.
"""
import json
import os
import subprocess
import sys
import tempfile
import unittest

SOURCE, BIN, STUBS = sys.argv[1:4]
del sys.argv[1:4]
sys.path.insert(0, os.path.join(SOURCE, "clients", "python"))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
os.environ["SCFL_PYTHON_STUBS"] = STUBS

from procs import Service  # noqa: E402

import scfl_client  # noqa: E402
from scfl_client import EnvClient, ScflParallelEnv, ServiceError, check_health  # noqa: E402

SMOKE = os.path.join(SOURCE, "configs", "smoke.yaml")


class PythonClientTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp(prefix="scfl_pyclient_")
        cls.env = Service([os.path.join(BIN, "scfl-env"), "--listen", "127.0.0.1:0", "--insecure"], "env",
                          cls.tmp)

    @classmethod
    def tearDownClass(cls):
        cls.assertEqual(unittest.TestCase(), cls.env.stop(), 0)

    def test_stubs_do_not_shadow_grpcio(self):
        import grpc
        self.assertTrue(hasattr(grpc, "insecure_channel"), grpc.__file__)
        import grpc_health.v1.health_pb2 as h
        self.assertEqual(h.DESCRIPTOR.package, "grpc.health.v1")

    def test_example_kpis_equal_scfl_evaluate_on_the_same_deployment(self):
        scenario_path = os.path.join(self.tmp, "scenario.json")
        out = subprocess.run(
            [sys.executable, os.path.join(SOURCE, "clients", "python", "examples",
                                          "random_policy.py"),
             "--address", self.env.address, "--config", SMOKE, "--episodes", "3", "--json",
             "--scenario-out", scenario_path],
            capture_output=True, text=True, timeout=120, env={**os.environ})
        self.assertEqual(out.returncode, 0, out.stderr)
        report = json.loads(out.stdout)
        self.assertEqual([e["phase"] for e in report["episodes"]], ["urban", "urban", "suburban"])
        for e in report["episodes"]:
            for k in ("throughput_mbps", "jfi_rate", "coverage", "min_qos_mbps", "jfi_load"):
                self.assertIn(k, e)
        self.assertEqual(len(report["scenario"]["uavs"]), 4)
        self.assertEqual(len(report["scenario"]["users"]), 20)
        evaluate = subprocess.run([os.path.join(BIN, "scfl"), "evaluate", "--scenario",
                                   scenario_path], capture_output=True, text=True, timeout=60)
        self.assertEqual(evaluate.returncode, 0, evaluate.stderr)
        # The same doubles: the service and the CLI run the same SPEC 7 code.
        self.assertEqual(report["deployment"], json.loads(evaluate.stdout))
        # The human-readable form prints the same KPIs.
        table = subprocess.run(
            [sys.executable, os.path.join(SOURCE, "clients", "python", "examples",
                                          "random_policy.py"), "--address", self.env.address,
             "--config", SMOKE], capture_output=True, text=True, timeout=120)
        self.assertEqual(table.returncode, 0, table.stderr)
        self.assertIn("EvaluateDeployment (= scfl evaluate)", table.stdout)

    def test_parallel_env_shape(self):
        with EnvClient(self.env.address) as client:
            self.assertEqual(client.health(), "SERVING")
            with open(SMOKE) as f:
                env = ScflParallelEnv(client, config_yaml=f.read())
            self.assertEqual(env.possible_agents, ["uav_0", "uav_1", "uav_2", "uav_3"])
            obs, infos = env.reset(seed=3)
            self.assertEqual(set(obs), set(env.possible_agents))
            self.assertEqual(len(obs["uav_0"]), env.observation_space("uav_0").shape[0])
            self.assertEqual(env.action_space("uav_2").n, 7)
            self.assertEqual(infos["uav_1"]["phase"], "urban")
            steps = 0
            while env.agents:
                actions = {a: env.action_space(a).sample() for a in env.agents}
                obs, rewards, terminations, truncations, infos = env.step(actions)
                steps += 1
                total = infos["uav_0"]["total_reward"]
                self.assertAlmostEqual(sum(rewards.values()), total, delta=1e-9 * max(1, abs(total)))
                self.assertFalse(any(terminations.values()))
            self.assertEqual(steps, env.horizon)
            self.assertTrue(all(truncations.values()))
            self.assertEqual(env.agents, [])
            self.assertEqual(env.last_episode.episode, 0)
            self.assertEqual(env.last_episode.steps, env.horizon)
            # The next reset plays the next chain episode; the same seed, the same users.
            env.reset()
            first = env.user_positions
            env.reset(seed=3)
            self.assertNotEqual(first, env.user_positions)
            env.reset(seed=3, options={"episode": 1})
            self.assertEqual(first, env.user_positions)

    def test_errors_name_the_service_and_the_rpc(self):
        with EnvClient(self.env.address) as client:
            with self.assertRaises(ServiceError) as e:
                client.evaluate_deployment("{\"environment\": \"urban\"")
            self.assertEqual(e.exception.code.name, "INVALID_ARGUMENT")
            self.assertIn("EnvService at", str(e.exception))
            self.assertIn("EvaluateDeployment", str(e.exception))
        with self.assertRaises(ServiceError) as e:
            check_health(self.env.address, "scfl.v1.Nope", timeout=5)
        self.assertEqual(e.exception.code.name, "NOT_FOUND")


if __name__ == "__main__":
    unittest.main(verbosity=2)
