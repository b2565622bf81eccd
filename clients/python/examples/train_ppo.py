#!/usr/bin/env python3
"""A standard discrete PPO (CleanRL's ppo.py) on one phase of a run config, through scfl-env.

The outside reference SCFL's learner is judged against (SPEC 9, "An outside reference at the same
budget"). Written from the published CleanRL ppo.py recipe and the "37 implementation details of
PPO" catalogue (Huang et al., ICLR blog track 2022), nothing SCFL-specific in the algorithm:

- parameter sharing: each UAV's (o_i, a_i, w . r_i) is its own sample stream, so E env copies give
  4E streams (N = 4) and a batch of num_steps x 4E samples per update; `--total-steps` counts ENV
  steps (one env step = N UAV samples);
- separate tanh actor and critic MLPs (`--hidden 64,64`), orthogonal init (sqrt 2, policy head
  0.01, value head 1.0, biases 0), one Adam (eps 1e-5) over both, lr `--lr` linearly annealed to 0
  (`--anneal-lr`, on by default);
- GAE (gamma 0.99, lambda 0.95) over `--num-steps` steps per stream, `--epochs` epochs of
  `--minibatches` shuffled minibatches, per-minibatch advantage normalisation, clip 0.2 (constant),
  clipped value loss, entropy bonus `--ent-coef`, value coefficient 0.5, one global gradient-norm
  clip `--max-grad-norm` 0.5;
- an episode ends at the env's horizon (a time limit): as in CleanRL it is treated as done (no
  bootstrap) unless `--bootstrap-truncation` adds gamma V(o_T) to the last reward;
- `--norm-obs`: gym's NormalizeObservation (running per-feature mean / variance over every
  observation seen, (o - mean) / sqrt(var + 1e-8) clipped at +-10), frozen at evaluation;
  `--norm-reward`: gym's NormalizeReward (rewards divided by the std of a running discounted return
  per stream, the return reset at each episode end, then clipped at +-10).

`--table2` selects the paper's Table II values: one env, 50-step rollouts (the aggregation interval)
x 4 UAVs = 200 samples per update, 10 epochs of one minibatch, hidden 128,128, lr 1e-4 not
annealed, entropy 0.05 constant (any option given explicitly still wins).

The env. `--config` (default configs/paper.yaml) is sent to every env copy with its chain cut down
to the one phase `--phase` (default urban) and run.seed = `--seed`. EnvService has one environment
per process, so each of the `--envs` copies is its own scfl-env: started here from `--scfl-env`
(default $SCFL_ENV, else build/bin/scfl-env of this repository) on loopback, or given as
`--address A,B,...` (already running; each is re-configured). Copy k plays the chain episodes
k, k + E, k + 2E, ... of that phase: users drawn from EpisodeSeed(seed, episode), so `--seed` seeds
the training episodes as well as torch and numpy.

Evaluation (SPEC 9's frozen protocol) after training: `--eval-episodes` (10) episodes, the same for
every policy: trained greedy (argmax), trained sampled, the initial network (greedy and sampled; its
policy head is near uniform, the SPEC 9 "untrained actor") and a uniform-random policy. No learning
and frozen normalisation statistics. NOTE: EnvService.Reset can only start chain episodes (users
from EpisodeSeed(run seed, episode)); it cannot start the project's evaluation episodes
(experiment::EvaluationEpisodeSeed, the "env/eval" stream that `scfl eval` uses). The evaluation
episodes here are therefore the chain episodes 1,000,000 ... 1,000,000 + n - 1 of the same run seed
(the phase is configured with that many episodes), which training never reaches (it would need
2e8 env steps): never a training episode's users, but not the episodes `scfl eval` plays.
Sampled policies draw their actions from numpy generators seeded by (seed, policy, episode).

Output: a per-update log on stderr, a table of episode-mean KPIs per policy (the columns of
`scfl eval`'s evaluations.csv) and the paired differences trained - random and trained - initial
(mean over episodes, 95 % t-interval, episodes better) on stdout; `--out FILE` writes all of it as
JSON (per-episode rows included), `--eval-csv FILE` the rows in evaluations.csv's format.

    /usr/bin/python3 clients/python/examples/train_ppo.py --table2 --norm-obs --norm-reward \
        --total-steps 20000 --seed 1 --out ppo-seed1.json

Needs Debian's python3-torch (optional for the rest of the client), python3-numpy, python3-yaml,
python3-grpcio and python3-protobuf. Exit code 77 when torch is missing (a test's skip).
"""
import argparse
import json
import math
import os
import re
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.normpath(os.path.join(HERE, "..", "..", ".."))
sys.path.insert(0, os.path.join(HERE, ".."))

SKIP = 77
EVAL_OFFSET = 1_000_000  # first chain episode used for evaluation (training never gets there)
KPIS = ("throughput_mbps", "jfi_rate", "coverage", "min_qos_mbps", "jfi_load")
COLUMNS = KPIS + ("total_reward", "energy_j", "violations")
POLICIES = ("trained_greedy", "trained_sampled", "initial_greedy", "initial_sampled", "random")
DIFFERENCES = (("trained_greedy", "random"), ("trained_sampled", "random"),
               ("trained_greedy", "initial_greedy"), ("trained_sampled", "initial_sampled"),
               ("initial_sampled", "random"))
TABLE2 = {"envs": 1, "num_steps": 50, "epochs": 10, "minibatches": 1, "hidden": "128,128",
          "lr": 1e-4, "anneal_lr": False, "ent_coef": 0.05}


# --------------------------------------------------------------------------------------------
# Options


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=os.path.join(REPO, "configs", "paper.yaml"),
                   help="run config YAML (default configs/paper.yaml)")
    p.add_argument("--phase", default="urban", help="the chain phase to train and evaluate on")
    p.add_argument("--seed", type=int, default=1,
                   help="seeds torch, numpy and the env's training episodes (run.seed)")
    p.add_argument("--address", help="comma-separated host:port of running scfl-env copies "
                                     "(one per --envs; default: start them here)")
    p.add_argument("--scfl-env", default=os.environ.get("SCFL_ENV",
                                                        os.path.join(REPO, "build", "bin",
                                                                     "scfl-env")),
                   help="the scfl-env binary to start (default $SCFL_ENV or build/bin/scfl-env)")
    p.add_argument("--total-steps", type=int, default=20000,
                   help="training budget in env steps (one env step = N UAV samples)")
    p.add_argument("--envs", type=int, default=2, help="env copies stepped in lockstep")
    p.add_argument("--num-steps", type=int, default=128, help="rollout length per stream")
    p.add_argument("--epochs", type=int, default=4, help="PPO epochs per update")
    p.add_argument("--minibatches", type=int, default=4, help="minibatches per epoch")
    p.add_argument("--hidden", default="64,64", help="hidden sizes of actor and critic")
    p.add_argument("--lr", type=float, default=2.5e-4, help="Adam learning rate")
    p.add_argument("--anneal-lr", action=argparse.BooleanOptionalAction, default=True,
                   help="anneal the lr linearly to 0 over the run")
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--clip-coef", type=float, default=0.2)
    p.add_argument("--clip-vloss", action=argparse.BooleanOptionalAction, default=True,
                   help="clipped value loss")
    p.add_argument("--norm-adv", action=argparse.BooleanOptionalAction, default=True,
                   help="per-minibatch advantage normalisation")
    p.add_argument("--ent-coef", type=float, default=0.01)
    p.add_argument("--vf-coef", type=float, default=0.5)
    p.add_argument("--max-grad-norm", type=float, default=0.5)
    p.add_argument("--norm-obs", action="store_true", help="gym NormalizeObservation (clip 10)")
    p.add_argument("--norm-reward", action="store_true",
                   help="gym NormalizeReward (return scaling, clip 10)")
    p.add_argument("--bootstrap-truncation", action="store_true",
                   help="bootstrap gamma V(o_T) at the horizon (CleanRL does not)")
    p.add_argument("--table2", action="store_true",
                   help="the paper's Table II values: " + ", ".join(
                       f"{k.replace('_', '-')} {v}" for k, v in TABLE2.items()))
    p.add_argument("--eval-episodes", type=int, default=10, help="frozen evaluation episodes")
    p.add_argument("--out", help="write the results as JSON here")
    p.add_argument("--eval-csv", help="write the evaluation rows (evaluations.csv columns) here")
    p.add_argument("--quiet", action="store_true", help="no per-update log")
    args = p.parse_args(argv)
    if args.table2:
        given = set()
        for action in p._actions:
            for opt in action.option_strings:
                if any(a == opt or a.startswith(opt + "=") for a in argv):
                    given.add(action.dest)
            if action.dest == "anneal_lr" and any(a == "--no-anneal-lr" for a in argv):
                given.add("anneal_lr")
        for k, v in TABLE2.items():
            if k not in given:
                setattr(args, k, v)
    args.hidden_sizes = [int(h) for h in str(args.hidden).split(",") if h.strip()]
    if args.envs < 1 or args.num_steps < 1 or args.epochs < 1 or args.minibatches < 1:
        p.error("--envs, --num-steps, --epochs and --minibatches must be >= 1")
    if args.total_steps < args.num_steps * args.envs:
        p.error(f"--total-steps {args.total_steps}: less than one rollout "
                f"({args.num_steps} x {args.envs} env steps)")
    return args


# --------------------------------------------------------------------------------------------
# Env copies


class EnvProcess:
    """One scfl-env on loopback (--listen 127.0.0.1:0), its address read from its start line."""

    START = re.compile(r"listening on (\S+) metrics on (-?\d+)")

    def __init__(self, binary, log_path):
        self.log = open(log_path, "w")
        self.proc = subprocess.Popen([binary, "--listen", "127.0.0.1:0", "--insecure",
                                      "--metrics-port", "-1"],
                                     stdout=subprocess.PIPE, stderr=self.log, text=True)
        line = self.proc.stdout.readline()
        m = self.START.search(line)
        if not m:
            self.stop()
            raise RuntimeError(f"{binary}: no start line (got {line!r}; log {log_path})")
        self.address = m.group(1)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


def phase_config(config_text, phase, seed, episodes):
    """The run config with its chain cut to `phase` (given `episodes` episodes) and run.seed."""
    import yaml
    config = yaml.safe_load(config_text) or {}
    chain = config.get("chain") or []
    names = [c.get("name") or c.get("preset") for c in chain]  # a preset entry is named by it
    if phase not in names:
        raise SystemExit(f"train_ppo: --phase {phase}: not in the config's chain ({names})")
    spec = dict(chain[names.index(phase)])
    spec["episodes"] = int(episodes)
    config["chain"] = [dict(spec)]
    config.setdefault("run", {})["seed"] = int(seed)
    spec["reward_scheme"] = ((config.get("env") or {}).get("reward") or {}).get("scheme")
    return yaml.safe_dump(config, sort_keys=False), spec


def episode_row(summary):
    return {**{k: getattr(summary.kpis, k) for k in KPIS}, "total_reward": summary.total_reward,
            "energy_j": summary.energy_j, "violations": summary.violations,
            "episode": summary.episode, "steps": summary.steps}


class VecEnv:
    """E ScflParallelEnv copies in lockstep; each UAV of each copy is one stream (4E streams).
    Copy k plays chain episodes k, k + E, ...; an ended episode is reset at once (auto-reset)."""

    def __init__(self, envs, np):
        self.envs, self.np = envs, np
        self.agents = envs[0].possible_agents
        self.n = len(self.agents)
        self.num_streams = self.n * len(envs)
        self.next_episode = list(range(len(envs)))
        self.pool = ThreadPoolExecutor(len(envs)) if len(envs) > 1 else None

    def _map(self, fn, items):
        return list(self.pool.map(fn, items)) if self.pool else [fn(i) for i in items]

    def _reset_one(self, k):
        e = self.next_episode[k]
        self.next_episode[k] += len(self.envs)
        if e >= EVAL_OFFSET:
            raise RuntimeError("training reached the evaluation episodes")
        obs, _ = self.envs[k].reset(options={"episode": e})
        return self.np.stack([obs[a] for a in self.agents])

    def reset(self):
        return self.np.concatenate(self._map(self._reset_one, range(len(self.envs))))

    def step(self, actions):
        """actions: 4E ints. Returns obs (after auto-reset), rewards, dones, final obs (the
        observation at the horizon, for streams whose episode ended, else None), episode rows."""
        def one(k):
            env = self.envs[k]
            acts = {a: int(actions[k * self.n + i]) for i, a in enumerate(self.agents)}
            obs, rew, _, trunc, _ = env.step(acts)
            o = self.np.stack([obs[a] for a in self.agents])
            r = self.np.array([rew[a] for a in self.agents])
            done = bool(trunc[self.agents[0]])
            row = None
            final = None
            if done:
                row = episode_row(env.last_episode)
                final = o
                o = self._reset_one(k)
            return o, r, done, final, row
        results = self._map(one, range(len(self.envs)))
        obs = self.np.concatenate([r[0] for r in results])
        rew = self.np.concatenate([r[1] for r in results])
        dones = self.np.repeat(self.np.array([r[2] for r in results], dtype=float), self.n)
        finals = [r[3] for r in results]
        rows = [r[4] for r in results if r[4] is not None]
        return obs, rew, dones, finals, rows


# --------------------------------------------------------------------------------------------
# Normalisation (gym's RunningMeanStd, NormalizeObservation, NormalizeReward)


class RunningMeanStd:
    def __init__(self, np, shape=()):
        self.np = np
        self.mean = np.zeros(shape, dtype=np.float64)
        self.var = np.ones(shape, dtype=np.float64)
        self.count = 1e-4

    def update(self, x):
        batch_mean, batch_var, batch_count = x.mean(axis=0), x.var(axis=0), x.shape[0]
        delta = batch_mean - self.mean
        total = self.count + batch_count
        new_mean = self.mean + delta * batch_count / total
        m2 = self.var * self.count + batch_var * batch_count + \
            delta ** 2 * self.count * batch_count / total
        self.mean, self.var, self.count = new_mean, m2 / total, total


class ObsNorm:
    def __init__(self, np, dim, enabled, clip=10.0, eps=1e-8):
        self.np, self.enabled, self.clip, self.eps = np, enabled, clip, eps
        self.rms = RunningMeanStd(np, (dim,))

    def __call__(self, obs, update=True):
        if not self.enabled:
            return obs
        if update:
            self.rms.update(obs)
        return self.np.clip((obs - self.rms.mean) / self.np.sqrt(self.rms.var + self.eps),
                            -self.clip, self.clip)


class RewardNorm:
    def __init__(self, np, streams, gamma, enabled, clip=10.0, eps=1e-8):
        self.np, self.enabled, self.gamma, self.clip, self.eps = np, enabled, gamma, clip, eps
        self.rms = RunningMeanStd(np, ())
        self.returns = np.zeros(streams)

    def __call__(self, rewards, dones):
        if not self.enabled:
            return rewards
        self.returns = self.returns * self.gamma + rewards
        self.rms.update(self.returns)
        self.returns[dones > 0] = 0.0
        return self.np.clip(rewards / self.np.sqrt(self.rms.var + self.eps), -self.clip,
                            self.clip)


# --------------------------------------------------------------------------------------------
# Statistics


_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
         2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060,
         2.056, 2.052, 2.048, 2.045, 2.042)


def t975(df):
    """The 97.5 % quantile of Student's t with df degrees of freedom."""
    if df <= 0:
        return float("nan")
    if df <= len(_T975):
        return _T975[df - 1]
    z = 1.959964  # Cornish-Fisher expansion, good to 1e-3 beyond df 30
    return z + (z ** 3 + z) / (4 * df) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * df ** 2)


def paired(a, b):
    d = [x - y for x, y in zip(a, b)]
    n = len(d)
    mean = sum(d) / n if n else float("nan")
    sd = math.sqrt(sum((x - mean) ** 2 for x in d) / (n - 1)) if n > 1 else float("nan")
    half = t975(n - 1) * sd / math.sqrt(n) if n > 1 else float("nan")
    return {"mean": mean, "ci95": [mean - half, mean + half], "sd": sd, "n": n,
            "better": sum(1 for x in d if x > 0)}


# --------------------------------------------------------------------------------------------


def main(argv):
    args = parse_args(argv)
    try:
        import torch
        import torch.nn as nn
        from torch.distributions.categorical import Categorical
    except ImportError:
        print("skipped: python3-torch not installed (train_ppo.py needs `import torch`)")
        return SKIP
    import numpy as np
    from scfl_client import EnvClient, ScflParallelEnv

    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    t_start = time.time()

    with open(args.config) as f:
        config_text, phase_spec = phase_config(f.read(), args.phase, args.seed,
                                               EVAL_OFFSET + args.eval_episodes)

    procs = []
    if args.address:
        addresses = [a.strip() for a in args.address.split(",") if a.strip()]
        if len(addresses) != args.envs:
            raise SystemExit(f"train_ppo: --address names {len(addresses)} envs, --envs is "
                             f"{args.envs}")
    else:
        if not os.access(args.scfl_env, os.X_OK):
            raise SystemExit(f"train_ppo: --scfl-env {args.scfl_env}: not an executable "
                             "(build it, or pass --address)")
        import tempfile
        log_dir = tempfile.mkdtemp(prefix="train_ppo_")
        for k in range(args.envs):
            procs.append(EnvProcess(args.scfl_env, os.path.join(log_dir, f"env{k}.stderr")))
        addresses = [p.address for p in procs]
    clients = [EnvClient(a) for a in addresses]
    try:
        for c in clients:
            c.wait_ready(timeout=30)
        envs = [ScflParallelEnv(c, config_yaml=config_text) for c in clients]
        result = train_and_evaluate(args, envs, torch, nn, Categorical, np, phase_spec, t_start)
    finally:
        for c in clients:
            c.close()
        for p in procs:
            p.stop()
    result["wall_time_s"] = time.time() - t_start
    report(result)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f)
    if args.eval_csv:
        with open(args.eval_csv, "w") as f:
            f.write("method,seed,after_task,phase,policy,episode,num_users," +
                    ",".join(COLUMNS) + "\n")
            for name, pol in result["evaluation"]["policies"].items():
                for r in pol["episodes"]:
                    f.write(f"ppo_reference,{args.seed},{args.phase},{args.phase},{name},"
                            f"{r['episode']},{result['env']['num_users']}," +
                            ",".join(f"{r[c]:.17g}" for c in COLUMNS) + "\n")
    return 0


def train_and_evaluate(args, envs, torch, nn, Categorical, np, phase_spec, t_start):
    vec = VecEnv(envs, np)
    obs_dim, n_act = envs[0].obs_dim, envs[0].action_space(envs[0].possible_agents[0]).n
    S = vec.num_streams

    def layer(i, o, std=math.sqrt(2), bias=0.0):
        lin = nn.Linear(i, o)
        nn.init.orthogonal_(lin.weight, std)
        nn.init.constant_(lin.bias, bias)
        return lin

    def mlp(out, head_std):
        layers, last = [], obs_dim
        for h in args.hidden_sizes:
            layers += [layer(last, h), nn.Tanh()]
            last = h
        return nn.Sequential(*layers, layer(last, out, std=head_std))

    class Agent(nn.Module):
        def __init__(self):
            super().__init__()
            self.critic = mlp(1, 1.0)
            self.actor = mlp(n_act, 0.01)

        def value(self, x):
            return self.critic(x).squeeze(-1)

        def act(self, x, action=None):
            logits = self.actor(x)
            dist = Categorical(logits=logits)
            if action is None:
                action = dist.sample()
            return action, dist.log_prob(action), dist.entropy(), self.critic(x).squeeze(-1)

    agent = Agent()
    initial = Agent()
    initial.load_state_dict(agent.state_dict())
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.lr, eps=1e-5)

    obs_norm = ObsNorm(np, obs_dim, args.norm_obs)
    rew_norm = RewardNorm(np, S, args.gamma, args.norm_reward)

    T = args.num_steps
    iterations = args.total_steps // (T * args.envs)
    batch = T * S
    mb_size = batch // args.minibatches
    obs_b = torch.zeros((T, S, obs_dim))
    act_b = torch.zeros((T, S), dtype=torch.long)
    logp_b = torch.zeros((T, S))
    rew_b = torch.zeros((T, S))
    done_b = torch.zeros((T, S))
    val_b = torch.zeros((T, S))

    log = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr, flush=True))
    log(f"train_ppo: phase {args.phase}, {len(envs)} env(s) x {vec.n} UAVs = {S} streams, "
        f"obs {obs_dim}, {iterations} updates of {batch} samples ({T} steps), "
        f"{args.epochs} epochs x {args.minibatches} minibatches, hidden {args.hidden_sizes}, "
        f"lr {args.lr}{' annealed' if args.anneal_lr else ''}, ent {args.ent_coef}, "
        f"norm obs {args.norm_obs} reward {args.norm_reward}")

    raw = vec.reset()
    next_obs = torch.tensor(obs_norm(raw), dtype=torch.float32)
    next_done = torch.zeros(S)
    env_steps = 0
    train_episodes, updates = [], []
    t_train = time.time()
    for it in range(1, iterations + 1):
        if args.anneal_lr:
            optimizer.param_groups[0]["lr"] = (1.0 - (it - 1.0) / iterations) * args.lr
        for step in range(T):
            obs_b[step] = next_obs
            done_b[step] = next_done
            with torch.no_grad():
                action, logp, _, value = agent.act(next_obs)
            val_b[step] = value
            act_b[step] = action
            logp_b[step] = logp
            raw, reward, dones, finals, rows = vec.step(action.numpy())
            env_steps += len(envs)
            train_episodes += rows
            r = rew_norm(reward, dones)
            if args.bootstrap_truncation and any(f is not None for f in finals):
                final = np.concatenate([f if f is not None else np.zeros((vec.n, obs_dim))
                                        for f in finals])
                with torch.no_grad():
                    v = agent.value(torch.tensor(obs_norm(final, update=False),
                                                 dtype=torch.float32)).numpy()
                r = r + args.gamma * v * dones
            rew_b[step] = torch.tensor(r, dtype=torch.float32)
            next_obs = torch.tensor(obs_norm(raw), dtype=torch.float32)
            next_done = torch.tensor(dones, dtype=torch.float32)

        with torch.no_grad():
            next_value = agent.value(next_obs)
            adv_b = torch.zeros_like(rew_b)
            lastgaelam = 0
            for t in reversed(range(T)):
                if t == T - 1:
                    nonterminal, nextvalues = 1.0 - next_done, next_value
                else:
                    nonterminal, nextvalues = 1.0 - done_b[t + 1], val_b[t + 1]
                delta = rew_b[t] + args.gamma * nextvalues * nonterminal - val_b[t]
                adv_b[t] = lastgaelam = delta + args.gamma * args.gae_lambda * nonterminal * \
                    lastgaelam
            ret_b = adv_b + val_b

        b_obs, b_act, b_logp = obs_b.reshape(-1, obs_dim), act_b.reshape(-1), logp_b.reshape(-1)
        b_adv, b_ret, b_val = adv_b.reshape(-1), ret_b.reshape(-1), val_b.reshape(-1)
        clipfracs, approx_kl = [], torch.tensor(0.0)
        for _ in range(args.epochs):
            perm = torch.randperm(batch)
            for start in range(0, batch, mb_size):
                mb = perm[start:start + mb_size]
                _, newlogp, entropy, newvalue = agent.act(b_obs[mb], b_act[mb])
                logratio = newlogp - b_logp[mb]
                ratio = logratio.exp()
                with torch.no_grad():
                    approx_kl = ((ratio - 1) - logratio).mean()
                    clipfracs.append(((ratio - 1.0).abs() > args.clip_coef).float().mean().item())
                mb_adv = b_adv[mb]
                if args.norm_adv and len(mb) > 1:
                    mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                pg_loss = torch.max(-mb_adv * ratio, -mb_adv * torch.clamp(
                    ratio, 1 - args.clip_coef, 1 + args.clip_coef)).mean()
                if args.clip_vloss:
                    v_unclipped = (newvalue - b_ret[mb]) ** 2
                    v_clipped = b_val[mb] + torch.clamp(newvalue - b_val[mb], -args.clip_coef,
                                                        args.clip_coef)
                    v_loss = 0.5 * torch.max(v_unclipped, (v_clipped - b_ret[mb]) ** 2).mean()
                else:
                    v_loss = 0.5 * ((newvalue - b_ret[mb]) ** 2).mean()
                ent = entropy.mean()
                loss = pg_loss - args.ent_coef * ent + args.vf_coef * v_loss
                optimizer.zero_grad()
                loss.backward()
                grad_norm = nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()
        y_pred, y_true = b_val.numpy(), b_ret.numpy()
        var_y = np.var(y_true)
        recent = train_episodes[-max(1, len(envs)):]
        u = {"update": it, "env_steps": env_steps, "episodes": len(train_episodes),
             "lr": optimizer.param_groups[0]["lr"], "value_loss": v_loss.item(),
             "policy_loss": pg_loss.item(), "entropy": ent.item(), "approx_kl": approx_kl.item(),
             "clipfrac": float(np.mean(clipfracs)), "grad_norm": float(grad_norm),
             "explained_variance": float("nan") if var_y == 0 else
             float(1 - np.var(y_true - y_pred) / var_y),
             "sps": env_steps / (time.time() - t_train)}
        updates.append(u)
        if recent and (it == iterations or it % max(1, iterations // 20) == 0 or it == 1):
            log(f"update {it}/{iterations} env steps {env_steps} episodes {len(train_episodes)} "
                f"cov {np.mean([e['coverage'] for e in recent]):.3f} "
                f"J_load {np.mean([e['jfi_load'] for e in recent]):.3f} "
                f"return {np.mean([e['total_reward'] for e in recent]):.1f} "
                f"v_loss {u['value_loss']:.3f} entropy {u['entropy']:.3f} "
                f"kl {u['approx_kl']:.4f} clipfrac {u['clipfrac']:.3f} "
                f"EV {u['explained_variance']:.2f} {u['sps']:.0f} env steps/s")
        elif not recent and it == 1:
            log(f"update 1/{iterations} env steps {env_steps} v_loss {u['value_loss']:.3f} "
                f"entropy {u['entropy']:.3f} {u['sps']:.0f} env steps/s")
    train_time = time.time() - t_train

    # ---- frozen evaluation -------------------------------------------------------------------
    t_eval = time.time()
    eval_eps = [EVAL_OFFSET + j for j in range(args.eval_episodes)]

    def policy_fn(name):
        net = agent if name.startswith("trained") else initial
        greedy = name.endswith("greedy")

        def act(obs, rng):
            if name == "random":
                return rng.integers(0, n_act, size=obs.shape[0])
            with torch.no_grad():
                logits = net.actor(torch.tensor(obs_norm(obs, update=False),
                                                dtype=torch.float32))
            if greedy:
                return logits.argmax(-1).numpy()
            p = torch.softmax(logits.double(), -1).numpy()
            c = p.cumsum(-1)
            u = rng.random((obs.shape[0], 1)) * c[:, -1:]
            return np.minimum((u > c).sum(-1), n_act - 1)
        return act

    def run_episode(env, name, j, e):
        rng = np.random.default_rng([args.seed, POLICIES.index(name), j])
        act = policy_fn(name)
        obs, _ = env.reset(options={"episode": e})
        while env.agents:
            o = np.stack([obs[a] for a in env.possible_agents])
            a = act(o, rng)
            obs, _, _, _, _ = env.step({ag: int(a[i]) for i, ag in enumerate(env.possible_agents)})
        return episode_row(env.last_episode)

    policies = {name: {"episodes": [None] * len(eval_eps)} for name in POLICIES}
    lock = threading.Lock()

    def worker(k):
        for j in range(k, len(eval_eps), len(envs)):
            for name in POLICIES:
                row = run_episode(envs[k], name, j, eval_eps[j])
                with lock:
                    policies[name]["episodes"][j] = row

    with ThreadPoolExecutor(len(envs)) as pool:
        list(pool.map(worker, range(len(envs))))
    for name, pol in policies.items():
        pol["mean"] = {c: float(np.mean([r[c] for r in pol["episodes"]])) for c in COLUMNS}
    differences = {}
    for a, b in DIFFERENCES:
        differences[f"{a}-{b}"] = {
            c: paired([r[c] for r in policies[a]["episodes"]],
                      [r[c] for r in policies[b]["episodes"]])
            for c in ("coverage", "jfi_load", "total_reward", "violations")}
    eval_time = time.time() - t_eval

    last = train_episodes[-10:]
    return {
        "script": "clients/python/examples/train_ppo.py",
        "args": {k: v for k, v in vars(args).items() if k not in ("address",)},
        "seed": args.seed, "phase": args.phase,
        "env": {"obs_dim": obs_dim, "num_uavs": vec.n, "num_actions": n_act,
                "horizon": envs[0].horizon, "num_users": phase_spec.get("users", {}).get(
                    "num_users"), "environment": phase_spec.get("environment"),
                "reward_scheme": phase_spec.get("reward_scheme"), "env_copies": len(envs)},
        "env_steps": env_steps, "updates": iterations, "batch_samples": batch,
        "train_time_s": train_time, "eval_time_s": eval_time,
        # Compact: the training episodes column-wise, at most about 100 of the updates.
        "training": {"episodes": {c: [round(r[c], 6) for r in train_episodes]
                                  for c in ("episode", "coverage", "jfi_load", "total_reward",
                                            "violations")},
                     "updates": [u for u in updates
                                 if u["update"] % max(1, iterations // 100) == 0 or
                                 u["update"] in (1, iterations)],
                     "last10_mean": {c: float(np.mean([r[c] for r in last])) if last else None
                                     for c in COLUMNS}},
        "evaluation": {"chain_episodes": eval_eps, "episode_seed": "EpisodeSeed(seed, episode)",
                       "policies": policies, "differences": differences},
    }


def report(result):
    ev = result["evaluation"]
    print(f"\nfrozen evaluation: phase {result['phase']}, seed {result['seed']}, "
          f"{len(ev['chain_episodes'])} episodes (chain episodes {ev['chain_episodes'][0]}..), "
          f"after {result['env_steps']} env steps ({result['train_time_s']:.0f} s training, "
          f"{result['wall_time_s']:.0f} s in all)")
    print(f"{'policy':<16} " + " ".join(f"{c:>15}" for c in COLUMNS))
    for name, pol in ev["policies"].items():
        print(f"{name:<16} " + " ".join(f"{pol['mean'][c]:>15.4f}" for c in COLUMNS))
    print("\npaired differences (mean over episodes [95 % t-interval], episodes better)")
    for key, d in ev["differences"].items():
        print(f"{key:<34} " + "  ".join(
            f"{c} {d[c]['mean']:+.4f} [{d[c]['ci95'][0]:+.4f}, {d[c]['ci95'][1]:+.4f}] "
            f"{d[c]['better']}/{d[c]['n']}" for c in ("coverage", "jfi_load")))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
