#!/usr/bin/env python3
"""Drives a running scfl-env with a uniformly random policy and prints the KPIs.

    build/bin/scfl-env --listen 127.0.0.1:50051 &
    python3 clients/python/examples/random_policy.py --address 127.0.0.1:50051 \
        --config configs/smoke.yaml --episodes 2

For each episode it prints the episode's KPIs (its row of episodes.csv, as the env computed them).
Then it freezes the deployment the policy reached (the UAVs where the last episode left them, the
users of that episode's start) and evaluates it through EnvService.EvaluateDeployment, the SPEC 7
contract of `scfl evaluate`: `--scenario-out FILE` writes that scenario so that
`scfl evaluate --scenario FILE` can be compared with the printed result (tests/deploy does).
`--json` prints one JSON object instead of the table.
"""
import argparse
import json
import os
import random
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from scfl_client import EnvClient, ScflParallelEnv, ServiceError, check_health  # noqa: E402

KPIS = ("throughput_mbps", "jfi_rate", "coverage", "min_qos_mbps", "jfi_load")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--address", required=True, help="host:port of a running scfl-env")
    parser.add_argument("--config", help="run config YAML to configure the env with "
                                         "(default: the env's own, scfl-env --config)")
    parser.add_argument("--seed", type=int, default=1, help="the random policy's seed")
    parser.add_argument("--episodes", type=int, default=1, help="episodes to play")
    parser.add_argument("--scenario-out", help="write the frozen deployment's SPEC 7 scenario here")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = parser.parse_args()

    try:
        status = check_health(args.address, "scfl.v1.EnvService", timeout=10)
        if status != "SERVING":
            print(f"random_policy: scfl.v1.EnvService at {args.address}: {status}", file=sys.stderr)
            return 1
        config = None
        if args.config:
            with open(args.config) as f:
                config = f.read()
        policy = random.Random(args.seed)
        with EnvClient(args.address) as client:
            env = ScflParallelEnv(client, config_yaml=config)
            episodes = []
            for _ in range(args.episodes):
                observations, infos = env.reset()
                while env.agents:
                    actions = {a: policy.randrange(env.action_space(a).n) for a in env.agents}
                    observations, rewards, terminations, truncations, infos = env.step(actions)
                e = env.last_episode
                episodes.append({"phase": e.phase, "episode": e.episode,
                                 **{k: getattr(e.kpis, k) for k in KPIS},
                                 "total_reward": e.total_reward, "energy_j": e.energy_j,
                                 "violations": e.violations})
            environment = next(p[1] for p in env.phases if p[0] == env.phase) if env.phases \
                else "urban"
            scenario = {"environment": environment,
                        "uavs": [list(p) for p in env.uav_positions],
                        "users": [list(u) for u in env.user_positions]}
            deployment = client.evaluate_deployment(scenario)
    except (ServiceError, OSError) as e:
        print(f"random_policy: {e}", file=sys.stderr)
        return 1
    if args.scenario_out:
        with open(args.scenario_out, "w") as f:
            json.dump(scenario, f)
    if args.json:
        print(json.dumps({"episodes": episodes, "scenario": scenario, "deployment": deployment}))
        return 0
    print(f"{'phase':<10} {'ep':>3} {'thr Mbit/s':>10} {'JFI':>6} {'cov':>6} {'minQoS':>7} "
          f"{'J_load':>6} {'reward':>9}")
    for e in episodes:
        print(f"{e['phase']:<10} {e['episode']:>3} {e['throughput_mbps']:>10.2f} "
              f"{e['jfi_rate']:>6.3f} {e['coverage']:>6.3f} {e['min_qos_mbps']:>7.3f} "
              f"{e['jfi_load']:>6.3f} {e['total_reward']:>9.2f}")
    m = deployment["metrics"]
    print(f"\nfrozen deployment ({environment}, {len(scenario['uavs'])} UAVs, "
          f"{len(scenario['users'])} users), EvaluateDeployment (= scfl evaluate):")
    print("  " + "  ".join(f"{k} {m[k]:.6g}" for k in
                           ("throughput_mbps", "jfi_rate", "coverage", "min_qos_mbps", "jfi_load")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
