#!/usr/bin/env python3
"""The paper's figures from the tidy CSVs of `scfl report` (the C++ side computes every number).

Usage: figures.py TIDY_DIR FIGURES_DIR [--reference scfl] [--smooth 5]

Writes PNG and SVG (matplotlib, Agg backend) into FIGURES_DIR:
  fig4_convergence[_I]   Fig. 4: the six KPIs per training episode, mean and 95 % band over seeds,
                         phase boundaries dashed (one figure per grid point I when there are several)
  fig5_scalability       Fig. 5: the last phase's terminal stabilisation against M
  fig6_self_degradation  Fig. 6: R[last][first] - R[first][first] against M, SCFL and its variants
  cl_matrix[_I]          the continual-learning matrix R[i][j] of reliability per method, with BWT and
                         forgetting in each panel's title
It only reads CSVs and draws; the intervals come from the CSVs (Student t over seeds).
"""
import argparse
import csv
import math
import os
import sys
from collections import OrderedDict, defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

KPIS = ["throughput_mbps", "jfi_rate", "coverage", "min_qos_mbps", "jfi_load", "total_reward"]
TITLES = {"throughput_mbps": "Total system throughput (Mbit/s)", "jfi_rate": "JFI of user data rates",
          "coverage": "Spatial service reliability", "min_qos_mbps": "Minimum QoS (Mbit/s)",
          "jfi_load": "JFI of UAV loads", "total_reward": "Total system reward"}
SCFL_FAMILY = ["scfl", "scfl_no_temporal", "scfl_no_local_moo", "scfl_no_spatial", "scfl_exact", "scfl_soft"]


def rows(path):
    if not os.path.exists(path):
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def num(s):
    try:
        v = float(s)
        return v if math.isfinite(v) else float("nan")
    except (TypeError, ValueError):
        return float("nan")


def smooth(values, w):
    if w <= 1:
        return values
    out = []
    for i in range(len(values)):
        win = [v for v in values[max(0, i - w + 1):i + 1] if not math.isnan(v)]
        out.append(sum(win) / len(win) if win else float("nan"))
    return out


def save(fig, out_dir, name):
    for ext in ("png", "svg"):
        fig.savefig(os.path.join(out_dir, f"{name}.{ext}"), dpi=120 if ext == "png" else None, bbox_inches="tight")
    plt.close(fig)


def order_methods(methods, reference):
    return sorted(methods, key=lambda m: (m != reference, m))


def fig4(tidy, out_dir, reference, w):
    data = rows(os.path.join(tidy, "convergence.csv"))
    points = list(OrderedDict.fromkeys(r["point"] for r in data))
    for idx, point in enumerate(points):
        series = defaultdict(list)
        for r in data:
            if r["point"] == point:
                series[r["method"]].append(r)
        fig, axes = plt.subplots(3, 2, figsize=(12, 11), constrained_layout=True)
        for ax, kpi in zip(axes.flat, KPIS):
            means = []
            for method in order_methods(series, reference):
                rs = series[method]
                x = [int(r["episode"]) for r in rs]
                m = smooth([num(r[kpi + "_mean"]) for r in rs], w)
                h = smooth([num(r[kpi + "_ci95"]) for r in rs], w)
                line, = ax.plot(x, m, label=f"{method} (n={rs[0]['n']})", lw=1.6 if method == reference else 1.0)
                lo = [a - b if not math.isnan(b) else a for a, b in zip(m, h)]
                hi = [a + b if not math.isnan(b) else a for a, b in zip(m, h)]
                ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.12, lw=0)
                means += [v for v in m if not math.isnan(v)]
            if means:  # the axis follows the means; bands of few seeds may leave it
                lo_m, hi_m = min(means), max(means)
                pad = 0.3 * (hi_m - lo_m) if hi_m > lo_m else 0.05 * max(1.0, abs(hi_m))
                ax.set_ylim(lo_m - pad, hi_m + pad)
            rs = next(iter(series.values()))
            for i in range(1, len(rs)):
                if rs[i]["phase"] != rs[i - 1]["phase"]:
                    ax.axvline(int(rs[i]["episode"]), color="k", ls="--", lw=0.8)
            ax.set_title(TITLES[kpi])
            ax.set_xlabel("episode")
            ax.grid(alpha=0.3)
        axes.flat[0].legend(fontsize=7, loc="best")
        phases = list(OrderedDict.fromkeys(r["phase"] for r in next(iter(series.values()))))
        fig.suptitle(f"Fig. 4: convergence over the chain {' → '.join(phases)}"
                     f"{' (' + point + ')' if point else ''}; mean and 95 % band over seeds, "
                     f"moving average of {w} episodes")
        save(fig, out_dir, "fig4_convergence" + (f"_{idx}" if len(points) > 1 else ""))


def against_m(path, out_dir, name, title, methods_filter, reference, zero_line):
    data = rows(path)
    if not data:
        return
    series = defaultdict(dict)  # (method, variant) -> kpi -> [(M, mean, ci)]
    for r in data:
        if methods_filter and r["method"] not in methods_filter:
            continue
        key = (r["method"], r["variant"])
        series[key].setdefault(r["kpi"], []).append((int(r["M"]), num(r["mean"]), num(r["ci95"])))
    if not series:
        return
    fig, axes = plt.subplots(3, 2, figsize=(12, 11), constrained_layout=True)
    keys = sorted(series, key=lambda k: (k[0] != reference, k))
    for ax, kpi in zip(axes.flat, KPIS):
        width = 0.8 / max(1, len(keys))
        ms = sorted({p[0] for k in keys for p in series[k].get(kpi, [])})
        for i, key in enumerate(keys):
            pts = sorted(series[key].get(kpi, []))
            if not pts:
                continue
            label = key[0] + (f" [{key[1]}]" if key[1] else "")
            if len(ms) == 1 or zero_line:
                xs = [ms.index(p[0]) + (i - (len(keys) - 1) / 2) * width for p in pts]
                ax.bar(xs, [p[1] for p in pts], width, yerr=[0 if math.isnan(p[2]) else p[2] for p in pts],
                       capsize=2, label=label)
            else:
                ax.errorbar([p[0] for p in pts], [p[1] for p in pts],
                            yerr=[0 if math.isnan(p[2]) else p[2] for p in pts], marker="o", capsize=3, label=label)
        if len(ms) == 1 or zero_line:
            ax.set_xticks(range(len(ms)))
            ax.set_xticklabels([str(m) for m in ms])
        if zero_line:
            ax.axhline(0, color="k", lw=0.8)
        ax.set_title(TITLES[kpi])
        ax.set_xlabel("M (users)")
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=7, loc="best")
    fig.suptitle(title)
    save(fig, out_dir, name)


def cl_matrix(tidy, out_dir, reference):
    data = rows(os.path.join(tidy, "cl_matrix.csv"))
    summ = {(r["point"], r["method"], r["kpi"]): r for r in rows(os.path.join(tidy, "cl_summary.csv"))}
    points = list(OrderedDict.fromkeys(r["point"] for r in data))
    for idx, point in enumerate(points):
        cells = defaultdict(dict)
        phases = []
        for r in data:
            if r["point"] != point or r["kpi"] != "coverage":
                continue
            cells[r["method"]][(r["after_task"], r["phase"])] = (num(r["mean"]), num(r["ci95"]))
            for p in (r["after_task"], r["phase"]):
                if p not in phases:
                    phases.append(p)
        methods = order_methods(cells, reference)
        vals = [v[0] for c in cells.values() for v in c.values() if not math.isnan(v[0])]
        vmin, vmax = (min(vals), max(vals)) if vals else (0, 1)
        if vmax - vmin < 1e-6:
            vmin, vmax = vmin - 0.05, vmax + 0.05
        cols = min(4, len(methods))
        nrows = math.ceil(len(methods) / cols)
        fig, axes = plt.subplots(nrows, cols, figsize=(3.6 * cols, 3.4 * nrows), squeeze=False)
        for ax in axes.flat[len(methods):]:
            ax.axis("off")
        for n, (ax, method) in enumerate(zip(axes.flat, methods)):
            grid = [[cells[method].get((a, p), (float("nan"), 0))[0] for p in phases] for a in phases]
            im = ax.imshow(grid, vmin=vmin, vmax=vmax, cmap="viridis")
            for i in range(len(phases)):
                for j in range(len(phases)):
                    v = grid[i][j]
                    ax.text(j, i, "-" if math.isnan(v) else f"{v:.3f}", ha="center", va="center",
                            color="w" if (not math.isnan(v) and v < (vmin + vmax) / 2) else "k", fontsize=8)
            ax.set_xticks(range(len(phases)))
            ax.set_xticklabels(phases, fontsize=7)
            ax.set_yticks(range(len(phases)))
            ax.set_yticklabels(phases, fontsize=7)
            ax.set_xlabel("evaluated on", fontsize=7)
            if n % cols == 0:
                ax.set_ylabel("after training", fontsize=7)
            else:
                ax.set_yticklabels([])
            s = summ.get((point, method, "coverage"))
            extra = ""
            if s:
                extra = f"\nBWT {num(s['bwt_mean']):+.3f}, forgetting {num(s['forgetting_mean']):.3f}"
            ax.set_title(method + extra, fontsize=8)
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.6, label="reliability P_cov")
        fig.suptitle("Continual-learning matrix R[i][j] of reliability (frozen evaluations, mean over seeds)"
                     + (f" ({point})" if point else ""))
        save(fig, out_dir, "cl_matrix" + (f"_{idx}" if idx > 0 else ""))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("tidy")
    ap.add_argument("out")
    ap.add_argument("--reference", default="scfl")
    ap.add_argument("--smooth", type=int, default=5)
    a = ap.parse_args()
    if not os.path.isdir(a.tidy):
        print(f"figures.py: {a.tidy}: not a folder", file=sys.stderr)
        return 2
    os.makedirs(a.out, exist_ok=True)
    fig4(a.tidy, a.out, a.reference, a.smooth)
    against_m(os.path.join(a.tidy, "terminal.csv"), a.out, "fig5_scalability",
              "Fig. 5: terminal stabilisation of the last phase (mean of its last training episodes) against M; "
              "95 % t-interval over seeds", None, a.reference, False)
    against_m(os.path.join(a.tidy, "self_degradation.csv"), a.out, "fig6_self_degradation",
              "Fig. 6: self-degradation R[last][first] − R[first][first] (frozen evaluations) against M; "
              "95 % t-interval over seeds", SCFL_FAMILY, a.reference, True)
    cl_matrix(a.tidy, a.out, a.reference)
    return 0


if __name__ == "__main__":
    sys.exit(main())
