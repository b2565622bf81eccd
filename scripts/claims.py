#!/usr/bin/env python3
"""The numbers of docs/results.md, from the tidy CSVs of `scfl report` (docs/experiments.md).

Usage: claims.py CONVERGENCE_TIDY [--m140 TIDY] [--kmeans TIDY]

Prints one markdown line per number. Intervals: mean ± 95 % Student t over seeds (the
t-interval of scripts/learning_report.py), per seed first.
"""
import argparse
import csv
import gzip
import os
import sys
from collections import defaultdict

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from learning_report import interval, fmt_mean  # noqa: E402  (one t-interval for the project)


def rows(tidy, name):
    path = os.path.join(tidy, name)
    if os.path.exists(path + ".gz"):  # docs/results keeps the large episodes.csv gzipped
        with gzip.open(path + ".gz", "rt", newline="") as f:
            return list(csv.DictReader(f))
    if not os.path.exists(path):
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def pick(rs, **kw):
    return [r for r in rs if all(r[k] == v for k, v in kw.items())]


def one(rs, col="mean", **kw):
    p = pick(rs, **kw)
    if not p:
        return "-"
    r = p[0]
    h = r.get(col.replace("mean", "ci95"), "")
    return f"{float(r[col]):.3f}" + (f" ± {float(h):.3f}" if h else "") + f" (n={r['n']})"


def episodes(tidy):
    """per (method, seed): list of episode dicts."""
    out = defaultdict(list)
    for r in rows(tidy, "episodes.csv"):
        out[(r["method"], int(r["seed"]))].append(r)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("conv")
    ap.add_argument("--m140")
    ap.add_argument("--kmeans")
    a = ap.parse_args()
    ep = episodes(a.conv)
    methods = sorted({m for m, _ in ep})
    cl = rows(a.conv, "cl_matrix.csv")
    print("## Convergence (M = 100), per method")
    for m in methods:
        seeds = sorted(s for mm, s in ep if mm == m)
        line = [f"- **{m}** (n={len(seeds)})"]
        for phase in ("urban", "suburban", "rural"):
            for kpi, name in (("coverage", "P_cov"), ("jfi_load", "J_load"), ("min_qos_mbps", "min QoS")):
                last10 = []
                share95 = []
                for s in seeds:
                    v = [float(r[kpi]) for r in ep[(m, s)] if r["phase"] == phase]
                    last10.append(sum(v[-10:]) / len(v[-10:]))
                    share95.append(sum(x >= 0.95 for x in v) / len(v))
                cell = f"{phase} {name}: last-10 {fmt_mean(*interval(last10))}"
                if kpi != "min_qos_mbps":
                    cell += f", share of episodes >= 0.95 {fmt_mean(*interval(share95))}"
                cell += f", frozen R[{phase}][{phase}] " + one(cl, method=m, kpi=kpi, after_task=phase, phase=phase)
                line.append(cell)
        print("\n  ".join(line))
    print("\n## Trenches: training episodes of Suburban + Rural (200) below 0.90, per seed")
    for m in methods:
        seeds = sorted(s for mm, s in ep if mm == m)
        for kpi in ("coverage", "jfi_load"):
            counts = [sum(float(r[kpi]) < 0.90 for r in ep[(m, s)] if r["phase"] in ("suburban", "rural")) for s in seeds]
            lows = [min(float(r[kpi]) for r in ep[(m, s)] if r["phase"] in ("suburban", "rural")) for s in seeds]
            print(f"- {m} {kpi}: episodes < 0.90 {fmt_mean(*interval(counts), digits=1)}, "
                  f"lowest {fmt_mean(*interval(lows))}")
    print("\n## Phase switch Urban -> Suburban: mean of the first 10 Suburban episodes minus the last 10 Urban")
    for m in methods:
        seeds = sorted(s for mm, s in ep if mm == m)
        cells = []
        for kpi in ("total_reward", "min_qos_mbps", "coverage"):
            d = []
            for s in seeds:
                u = [float(r[kpi]) for r in ep[(m, s)] if r["phase"] == "urban"][-10:]
                b = [float(r[kpi]) for r in ep[(m, s)] if r["phase"] == "suburban"][:10]
                d.append(sum(b) / len(b) - sum(u) / len(u))
            cells.append(f"{kpi} {fmt_mean(*interval(d))}")
        print(f"- {m}: " + ", ".join(cells))
    for label, tidy in (("M = 100 (convergence sweep)", a.conv), ("M = 140", a.m140)):
        if not tidy:
            continue
        sd = rows(tidy, "self_degradation.csv")
        cs = rows(tidy, "cl_summary.csv")
        te = rows(tidy, "terminal.csv")
        print(f"\n## Self-degradation R[rural][urban] - R[urban][urban], BWT, terminal: {label}")
        for m in sorted({r["method"] for r in sd}):
            cells = [f"{k} {one(sd, method=m, kpi=k)}" for k in ("throughput_mbps", "jfi_rate", "coverage", "jfi_load", "total_reward")]
            cells.append("BWT P_cov " + one(cs, "bwt_mean", method=m, kpi="coverage"))
            cells.append("forgetting P_cov " + one(cs, "forgetting_mean", method=m, kpi="coverage"))
            cells.append("BWT J_load " + one(cs, "bwt_mean", method=m, kpi="jfi_load"))
            cells.append("terminal J_load " + one(te, method=m, kpi="jfi_load"))
            cells.append("terminal P_cov " + one(te, method=m, kpi="coverage"))
            print(f"- {m}: " + "; ".join(cells))
    if a.kmeans:
        te = rows(a.kmeans, "terminal.csv")
        print("\n## static_kmeans, terminal stabilisation of Rural against M")
        for mm in sorted({int(r["M"]) for r in te}):
            cells = [f"{k} {one(te, M=str(mm), kpi=k)}" for k in ("coverage", "throughput_mbps", "jfi_load", "jfi_rate")]
            print(f"- M = {mm}: " + "; ".join(cells))
        cl = rows(a.kmeans, "cl_matrix.csv")
        print("\n## static_kmeans, frozen evaluation on each phase (M = 140)")
        pts = sorted({r["point"] for r in cl})
        for p in pts:
            if p.endswith("=140"):
                for ph in ("urban", "suburban", "rural"):
                    print(f"- {ph}: P_cov " + one(cl, point=p, kpi="coverage", after_task=ph, phase=ph))


if __name__ == "__main__":
    main()
