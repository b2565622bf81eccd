#!/usr/bin/env python3
"""The learning report of SPEC 9 (the learning protocol) from run folders' evaluations.

Usage: learning_report.py OUT_DIR [--title TEXT] [--command TEXT] > report.md
       learning_report.py OUT_DIR --summary METHOD     (one compact line per candidate and phase)
       learning_report.py OUT_DIR --versus scfl:fed_mappo,scfl_no_spatial   (paired, what a stage adds)

OUT_DIR holds one folder per candidate (a "label": a config and its overrides), each holding run
folders <method>-seed<S> written by `scfl run` (evaluations.csv: greedy, the run's own end-of-phase
evaluation) and, for learning methods, sampled-<phase>.csv / sampled-untrained-<phase>.csv written
by `scfl eval --sampled`. The script only reads files and prints markdown.

For each label, mode (greedy, sampled), phase and KPI it reports, over the training seeds:
  - the method's mean after training that phase, evaluated on that phase (the diagonal R[i][i]),
  - the paired difference to its own untrained actor (same evaluation episodes),
  - the paired difference to kmeans_flying and static_kmeans of the same label and seed,
each with the 95 % t-interval over seeds (per seed, the mean over the evaluation episodes first).
A difference counts as a gain when its interval lies above 0 (below 0 for violations).
"""
import argparse
import csv
import glob
import math
import os
import re
import sys
from collections import defaultdict

KPIS = [("coverage", "reliability P_cov"), ("jfi_load", "J_load"), ("throughput_mbps", "throughput"),
        ("jfi_rate", "J_rate"), ("min_qos_mbps", "min QoS"), ("total_reward", "total reward"),
        ("violations", "violations")]
# Two-sided 95 % Student t quantiles, by degrees of freedom.
T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262,
        10: 2.228, 11: 2.201, 12: 2.179, 13: 2.160, 14: 2.145, 15: 2.131, 16: 2.120, 17: 2.110,
        18: 2.101, 19: 2.093, 20: 2.086, 25: 2.060, 30: 2.042}
NO_CONTROL = {"static_kmeans", "kmeans_flying"}


def t975(df):
    if df in T975:
        return T975[df]
    keys = sorted(k for k in T975 if k <= df)
    return T975[keys[-1]] if keys else float("nan")


def interval(values):
    """(mean, half width of the 95 % t-interval) of per-seed values."""
    n = len(values)
    if n == 0:
        return float("nan"), float("nan")
    m = sum(values) / n
    if n < 2:
        return m, float("nan")
    sd = math.sqrt(sum((v - m) ** 2 for v in values) / (n - 1))
    return m, t975(n - 1) * sd / math.sqrt(n)


def fmt(m, h, digits=3):
    if math.isnan(m):
        return "-"
    if math.isnan(h):
        return f"{m:.{digits}f}"
    return f"{m:+.{digits}f} ± {h:.{digits}f}"


def fmt_mean(m, h, digits=3):
    if math.isnan(m):
        return "-"
    return f"{m:.{digits}f}" if math.isnan(h) else f"{m:.{digits}f} ± {h:.{digits}f}"


def mark(m, h, lower_is_better=False):
    if math.isnan(m) or math.isnan(h):
        return ""
    lo, hi = m - h, m + h
    if lower_is_better:
        return " **↓**" if hi < 0 else (" ↑" if lo > 0 else "")
    return " **↑**" if lo > 0 else (" ↓" if hi < 0 else "")


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def collect(label_dir):
    """means[(mode, method, seed, policy, phase)][kpi] = mean over evaluation episodes of the rows
    evaluated after training `phase` (after_task == phase; K-means: any after_task, deduplicated)."""
    sums = defaultdict(lambda: defaultdict(float))
    counts = defaultdict(int)
    seen = set()
    for run in sorted(glob.glob(os.path.join(label_dir, "*-seed*"))):
        m = re.match(r"(.+)-seed(\d+)$", os.path.basename(run))
        if not m:
            continue
        method, seed = m.group(1), int(m.group(2))
        files = [("greedy", os.path.join(run, "evaluations.csv"))]
        files += [("sampled", p) for p in sorted(glob.glob(os.path.join(run, "sampled-*.csv")))]
        for mode, path in files:
            if not os.path.exists(path):
                continue
            for r in read_rows(path):
                phase = r["phase"]
                if method not in NO_CONTROL and r["after_task"] not in (phase, "initial"):
                    continue
                policy = "untrained" if r["after_task"] == "initial" else r["policy"]
                key = (mode, method, seed, policy, phase)
                ident = key + (r["episode"],)
                if ident in seen:  # K-means: the same episodes after every task
                    continue
                seen.add(ident)
                counts[key] += 1
                for k, _ in KPIS:
                    sums[key][k] += float(r[k])
    return {key: {k: sums[key][k] / counts[key] for k, _ in KPIS} for key in counts}


def report_label(label, means, out):
    modes = sorted({k[0] for k in means}, key=lambda m: m != "greedy")
    methods = sorted({k[1] for k in means}, key=lambda m: (m in NO_CONTROL, m))
    phases = []
    for k in means:
        if k[4] not in phases:
            phases.append(k[4])
    order = ["urban", "suburban", "rural"]
    phases.sort(key=lambda p: order.index(p) if p in order else 99)
    for mode in modes:
        out.write(f"\n#### {label}: {mode} evaluation\n")
        for phase in phases:
            out.write(f"\n**{phase}** (after training {phase}, evaluated on {phase}; "
                      f"mean ± 95 % t-interval over seeds; ↑/↓: interval above/below 0)\n\n")
            out.write("| method | KPI | seeds | mean | − untrained | − kmeans_flying | − static_kmeans |\n")
            out.write("|---|---|---|---|---|---|---|\n")
            for method in methods:
                if method in NO_CONTROL and mode == "sampled":
                    continue
                seeds = sorted({k[2] for k in means if k[0] == mode and k[1] == method and k[4] == phase})
                if not seeds:
                    continue
                for kpi, name in KPIS:
                    lower = kpi == "violations"
                    vals = [means[(mode, method, s, "trained", phase)][kpi] for s in seeds
                            if (mode, method, s, "trained", phase) in means]
                    cells = [fmt_mean(*interval(vals))]

                    def paired(other_method, other_policy, other_mode):
                        d = []
                        for s in seeds:
                            a = (mode, method, s, "trained", phase)
                            b = (other_mode, other_method, s, other_policy, phase)
                            if a in means and b in means:
                                d.append(means[a][kpi] - means[b][kpi])
                        if not d:
                            return "-"
                        m, h = interval(d)
                        return fmt(m, h) + mark(m, h, lower) + (f" (n={len(d)})" if len(d) != len(seeds) else "")

                    cells.append("-" if method in NO_CONTROL else paired(method, "untrained", mode))
                    for km in ("kmeans_flying", "static_kmeans"):
                        cells.append("-" if method == km else paired(km, "trained", "greedy"))
                    out.write(f"| {method} | {name} | {len(seeds)} | " + " | ".join(cells) + " |\n")


def paired_diff(means, mode, method, phase, kpi, other):
    """(mean, half width, n) of trained(method) - other over the seeds that have both; other is
    ("untrained", mode) for the own control or (kmeans method, "greedy")."""
    d = []
    for (m_, meth, s, pol, ph), v in means.items():
        if m_ != mode or meth != method or pol != "trained" or ph != phase:
            continue
        b = (other[1], other[0], s, "trained", phase) if other[0] in NO_CONTROL else (mode, method, s, "untrained", phase)
        if b in means:
            d.append(v[kpi] - means[b][kpi])
    m, h = interval(d)
    return m, h, len(d)


def summary(out_dir, method, out):
    """One line per candidate and phase: the method's paired differences on P_cov and J_load."""
    out.write(f"\n| candidate | phase | P_cov | − untrained (greedy) | − untrained (sampled) | "
              f"J_load | − untrained (greedy) | − untrained (sampled) | P_cov − kmeans_flying |\n")
    out.write("|---|---|---|---|---|---|---|---|---|\n")
    for label in sorted(os.listdir(out_dir)):
        d = os.path.join(out_dir, label)
        if not os.path.isdir(d):
            continue
        means = collect(d)
        phases = [p for p in ["urban", "suburban", "rural"] if any(k[4] == p and k[1] == method for k in means)]
        for phase in phases:
            cells = []
            for kpi in ("coverage", "jfi_load"):
                vals = [v[kpi] for k, v in means.items()
                        if k[0] == "greedy" and k[1] == method and k[3] == "trained" and k[4] == phase]
                m, h = interval(vals)
                cells.append(fmt_mean(m, h))
                for mode in ("greedy", "sampled"):
                    m, h, n = paired_diff(means, mode, method, phase, kpi, ("untrained", mode))
                    cells.append((fmt(m, h) + mark(m, h)) if n else "-")
            m, h, n = paired_diff(means, "greedy", method, phase, "coverage", ("kmeans_flying", "greedy"))
            cells.append((fmt(m, h) + mark(m, h)) if n else "-")
            out.write(f"| {label} | {phase} | " + " | ".join(cells) + " |\n")


def paired_cell(ma, method_a, mb, method_b, mode, phase, kpi):
    """The table cell of trained(method_a in ma) - trained(method_b in mb), paired by seed."""
    diffs = []
    for (m_, meth, s, pol, ph), v in ma.items():
        if (m_, meth, pol, ph) != (mode, method_a, "trained", phase):
            continue
        k = (mode, method_b, s, "trained", phase)
        if k in mb:
            diffs.append(v[kpi] - mb[k][kpi])
    m, h = interval(diffs)
    return (fmt(m, h) + mark(m, h) + f" (n={len(diffs)})") if diffs else "-"


def versus(out_dir, method, others, out):
    """What the stages add: trained(method) - trained(other), paired by seed (the same evaluation
    episodes), per candidate, phase and mode, on P_cov and J_load."""
    out.write(f"\n| candidate | phase | {method} minus | P_cov (greedy) | P_cov (sampled) | "
              f"J_load (greedy) | J_load (sampled) |\n")
    out.write("|---|---|---|---|---|---|---|\n")
    for label in sorted(os.listdir(out_dir)):
        d = os.path.join(out_dir, label)
        if not os.path.isdir(d):
            continue
        means = collect(d)
        for phase in ["urban", "suburban", "rural"]:
            for other in others:
                cells = []
                for kpi in ("coverage", "jfi_load"):
                    for mode in ("greedy", "sampled"):
                        cells.append(paired_cell(means, method, means, other, mode, phase, kpi))
                if any(c != "-" for c in cells):
                    out.write(f"| {label} | {phase} | {other} | " + " | ".join(cells[i] for i in (0, 1, 2, 3)) + " |\n")


def candidates(out_dir, method, pairs, out):
    """What a learning choice adds: trained(method) in candidate A - trained(method) in candidate
    B, paired by seed (the same evaluation episodes), and the same for the gain over the untrained
    actor, per phase and mode, on P_cov and J_load. pairs: [(A, B), ...] of candidate labels."""
    out.write(f"\n| {method}: candidate minus candidate | phase | P_cov (greedy) | P_cov (sampled) | "
              f"J_load (greedy) | J_load (sampled) |\n")
    out.write("|---|---|---|---|---|---|\n")
    for a, b in pairs:
        ma, mb = collect(os.path.join(out_dir, a)), collect(os.path.join(out_dir, b))
        for phase in ["urban", "suburban", "rural"]:
            cells = []
            for kpi in ("coverage", "jfi_load"):
                for mode in ("greedy", "sampled"):
                    cells.append(paired_cell(ma, method, mb, method, mode, phase, kpi))
            if any(c != "-" for c in cells):
                out.write(f"| {a} − {b} | {phase} | " + " | ".join(cells) + " |\n")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out_dir")
    ap.add_argument("--summary", metavar="METHOD", help="only the compact table of METHOD per candidate")
    ap.add_argument("--versus", metavar="METHOD:OTHER,OTHER",
                    help="only the paired differences METHOD - OTHER per candidate (what a stage adds)")
    ap.add_argument("--candidates", metavar="METHOD:A~B,C~D",
                    help="only the paired differences of METHOD between candidates A and B (what a "
                         "learning choice adds), each pair written A~B")
    ap.add_argument("--title", default="Learning report")
    ap.add_argument("--command", default="")
    a = ap.parse_args()
    out = sys.stdout
    if a.summary:
        summary(a.out_dir, a.summary, out)
        return
    if a.candidates:
        method, _, spec = a.candidates.partition(":")
        pairs = [tuple(p.split("~")) for p in spec.split(",")]
        candidates(a.out_dir, method, pairs, out)
        return
    if a.versus:
        method, _, others = a.versus.partition(":")
        versus(a.out_dir, method, others.split(","), out)
        return
    out.write(f"### {a.title}\n")
    if a.command:
        out.write(f"\nCommand: `{a.command}`\n")
    labels = sorted(d for d in os.listdir(a.out_dir) if os.path.isdir(os.path.join(a.out_dir, d)))
    for label in labels:
        label_dir = os.path.join(a.out_dir, label)
        means = collect(label_dir)
        if not means:
            continue
        cfg = os.path.join(label_dir, "overrides.txt")
        if os.path.exists(cfg):
            with open(cfg) as f:
                out.write(f"\n`{label}`: {f.read().strip()}\n")
        report_label(label, means, out)


if __name__ == "__main__":
    main()
