#!/usr/bin/env python3
"""The outside PPO reference (clients/python/examples/train_ppo.py) against a real scfl-env.

usage: train_ppo_test.py SOURCE_DIR BIN_DIR STUBS_DIR

A few seconds of training on configs/smoke.yaml's Urban phase (400 env steps, one env copy), then
the frozen evaluation; the JSON must hold every policy and difference with finite numbers. Skipped
(exit 77) where python3-torch is not installed: torch is an optional dependency of the client.
"""
import json
import math
import os
import subprocess
import sys
import tempfile

SOURCE, BIN, STUBS = sys.argv[1:4]
SKIP = 77
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

try:
    import torch  # noqa: F401
except ImportError:
    print("skipped: python3-torch not installed")
    sys.exit(SKIP)

from procs import Service  # noqa: E402

POLICIES = ("trained_greedy", "trained_sampled", "initial_greedy", "initial_sampled", "random")
COLUMNS = ("throughput_mbps", "jfi_rate", "coverage", "min_qos_mbps", "jfi_load", "total_reward",
           "energy_j", "violations")


def finite(x):
    return isinstance(x, (int, float)) and math.isfinite(x)


def main():
    tmp = tempfile.mkdtemp(prefix="scfl_train_ppo_")
    env = Service([os.path.join(BIN, "scfl-env"), "--listen", "127.0.0.1:0", "--insecure"], "env",
                  tmp)
    out = os.path.join(tmp, "ppo.json")
    csv = os.path.join(tmp, "evaluations.csv")
    try:
        run = subprocess.run(
            [sys.executable, os.path.join(SOURCE, "clients", "python", "examples", "train_ppo.py"),
             "--address", env.address, "--envs", "1", "--config",
             os.path.join(SOURCE, "configs", "smoke.yaml"), "--phase", "urban",
             "--total-steps", "400", "--num-steps", "50", "--epochs", "2", "--minibatches", "2",
             "--norm-obs", "--norm-reward", "--eval-episodes", "3", "--seed", "2",
             "--out", out, "--eval-csv", csv],
            capture_output=True, text=True, timeout=240,
            env={**os.environ, "SCFL_PYTHON_STUBS": STUBS})
    finally:
        rc = env.stop()
    failures = []

    def check(cond, what):
        if not cond:
            failures.append(what)

    check(run.returncode == 0, f"train_ppo.py exited {run.returncode}: {run.stderr[-2000:]}")
    if run.returncode == 0:
        r = json.load(open(out))
        check(r["env_steps"] == 400, f"env_steps {r['env_steps']} != 400")
        check(r["updates"] == 8, f"updates {r['updates']} != 8")
        check(r["env"]["num_uavs"] == 4 and r["env"]["num_users"] == 20, f"env {r['env']}")
        check(len(r["training"]["episodes"]["coverage"]) == 20, "20 training episodes of 20 steps")
        check(all(finite(u[k]) for u in r["training"]["updates"]
                  for k in ("value_loss", "policy_loss", "entropy", "approx_kl")),
              "non-finite training diagnostics")
        ev = r["evaluation"]
        check(len(ev["chain_episodes"]) == 3, "3 evaluation episodes")
        check(min(ev["chain_episodes"]) > max(r["training"]["episodes"]["episode"]),
              "evaluation episodes are not training episodes")
        for name in POLICIES:
            pol = ev["policies"].get(name)
            check(pol is not None, f"policy {name} missing")
            if pol is None:
                continue
            check(len(pol["episodes"]) == 3, f"{name}: 3 episodes")
            check(all(finite(pol["mean"][c]) for c in COLUMNS), f"{name}: non-finite means")
            check(all(0.0 <= e["coverage"] <= 1.0 for e in pol["episodes"]), f"{name}: coverage")
            check([e["episode"] for e in pol["episodes"]] == ev["chain_episodes"],
                  f"{name}: not the same episodes")
        for key in ("trained_greedy-random", "trained_sampled-random",
                    "trained_sampled-initial_sampled"):
            d = ev["differences"].get(key)
            check(d is not None, f"difference {key} missing")
            if d is not None:
                for c in ("coverage", "jfi_load"):
                    check(finite(d[c]["mean"]) and all(finite(x) for x in d[c]["ci95"]) and
                          d[c]["n"] == 3, f"{key} {c}: {d[c]}")
        check(finite(r["wall_time_s"]), "wall_time_s")
        lines = open(csv).read().splitlines()
        check(lines[0].startswith("method,seed,after_task,phase,policy,episode,num_users,"
                                  "throughput_mbps"), f"csv header {lines[0]}")
        check(len(lines) == 1 + 3 * len(POLICIES), f"csv rows {len(lines)}")
        check("paired differences" in run.stdout, "no table on stdout")
    check(rc == 0, f"scfl-env exited {rc}")
    for f in failures:
        print("FAIL:", f)
    print("ok" if not failures else f"{len(failures)} failure(s)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
