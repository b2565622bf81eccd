#!/usr/bin/env python3
"""Tabulates train_ppo.py --out JSON files (one per seed) as a Markdown table.

    python3 clients/python/examples/ppo_table.py docs/learning/reference/table2-norm-20k-seed*.json

One row per file: seed, env steps, wall time, the trained greedy / sampled episode means of P_cov
(coverage) and J_load, and their paired differences to the uniform-random policy and to the
initial network (sampled) on the same evaluation episodes (mean over episodes, episodes better);
then the mean over the files and the 95 % t-interval over seeds of each difference. Standard
library only.
"""
import json
import math
import sys

sys.path.insert(0, __import__("os").path.dirname(__import__("os").path.abspath(__file__)))

_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228)


def interval(xs):
    n = len(xs)
    m = sum(xs) / n
    if n < 2:
        return m, float("nan")
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1))
    t = _T975[n - 2] if n - 1 <= len(_T975) else 1.96
    return m, t * sd / math.sqrt(n)


def main(paths):
    rows = [json.load(open(p)) for p in paths]
    cols = []  # (header, getter)
    for kpi, name in (("coverage", "P_cov"), ("jfi_load", "J_load")):
        for pol in ("trained_greedy", "trained_sampled"):
            short = pol.split("_")[1]
            cols.append((f"{name} {short}", lambda r, k=kpi, p=pol:
                         r["evaluation"]["policies"][p]["mean"][k], False))
        for key, label in (("trained_greedy-random", "greedy - random"),
                           ("trained_sampled-random", "sampled - random"),
                           ("trained_sampled-initial_sampled", "sampled - initial")):
            cols.append((f"{name} {label}", lambda r, k=kpi, d=key:
                         r["evaluation"]["differences"][d][k], True))
    cols.append(("random P_cov", lambda r: r["evaluation"]["policies"]["random"]["mean"]
                 ["coverage"], False))
    cols.append(("greedy violations", lambda r: r["evaluation"]["policies"]["trained_greedy"]
                 ["mean"]["violations"], False))
    header = ["seed", "env steps", "wall s"] + [c[0] for c in cols]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        cells = [str(r["seed"]), str(r["env_steps"]), f"{r['wall_time_s']:.0f}"]
        for _, get, diff in cols:
            v = get(r)
            if diff:
                cells.append(f"{v['mean']:+.3f} ({v['better']}/{v['n']})")
            else:
                cells.append(f"{v:.3f}" if abs(v) < 10 else f"{v:.0f}")
        print("| " + " | ".join(cells) + " |")
    cells = ["mean", "", f"{sum(r['wall_time_s'] for r in rows) / len(rows):.0f}"]
    for _, get, diff in cols:
        xs = [get(r)["mean"] if diff else get(r) for r in rows]
        m, h = interval(xs)
        if diff:
            cells.append(f"{m:+.3f}" + ("" if math.isnan(h) else f" +- {h:.3f}"))
        else:
            cells.append(f"{m:.3f}" if abs(m) < 10 else f"{m:.0f}")
    print("| " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
