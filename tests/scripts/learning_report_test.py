#!/usr/bin/env python3
"""Checks scripts/learning_report.py on hand-made evaluations: the paired differences and their
95 % t-intervals against values computed by hand, K-means rows deduplicated across after_task,
and the bold mark only when an interval lies above 0. Run: learning_report_test.py SOURCE_DIR."""
import math
import os
import subprocess
import sys
import tempfile

HEADER = ("method,seed,after_task,phase,policy,episode,num_users,throughput_mbps,jfi_rate,coverage,"
          "min_qos_mbps,jfi_load,total_reward,energy_j,violations\n")


def row(method, seed, after, phase, policy, ep, cov, jl):
    return f"{method},{seed},{after},{phase},{policy},{ep},100,300,0.6,{cov},0.5,{jl},1000,1e5,0\n"


def main():
    src = sys.argv[1]
    # Per seed s: trained coverage 0.70 + d_s, untrained 0.70, kmeans_flying 0.90 (two episodes
    # each, the mean is what counts); J_load trained = untrained + 0.10 every seed.
    d = {1: 0.01, 2: 0.03, 3: 0.05}
    with tempfile.TemporaryDirectory() as out:
        label = os.path.join(out, "cand")
        for s, ds in d.items():
            run = os.path.join(label, f"scfl-seed{s}")
            os.makedirs(run)
            with open(os.path.join(run, "evaluations.csv"), "w") as f:
                f.write(HEADER)
                for ep, jitter in ((0, -0.02), (1, 0.02)):
                    f.write(row("scfl", s, "urban", "urban", "trained", ep, 0.70 + ds + jitter, 0.6))
                    f.write(row("scfl", s, "urban", "urban", "untrained", ep, 0.70 + jitter, 0.5))
                    # after another task: not on the diagonal, must be ignored
                    f.write(row("scfl", s, "rural", "urban", "trained", ep, 0.10, 0.1))
            km = os.path.join(label, f"kmeans_flying-seed{s}")
            os.makedirs(km)
            with open(os.path.join(km, "evaluations.csv"), "w") as f:
                f.write(HEADER)
                for after in ("urban", "rural"):  # the same episodes after every task
                    for ep in (0, 1):
                        f.write(row("kmeans_flying", s, after, "urban", "trained", ep, 0.90, 0.8))
        got = subprocess.run([sys.executable, os.path.join(src, "scripts/learning_report.py"), out,
                              "--summary", "scfl"], check=True, capture_output=True, text=True).stdout
    line = [l for l in got.splitlines() if l.startswith("| cand | urban |")]
    assert len(line) == 1, got
    cells = [c.strip() for c in line[0].strip("|").split("|")]
    # cells: candidate, phase, P_cov, -untrained greedy, -untrained sampled, J_load, ..., -kmeans
    diffs = list(d.values())
    mean = sum(diffs) / 3
    sd = math.sqrt(sum((x - mean) ** 2 for x in diffs) / 2)
    half = 4.303 * sd / math.sqrt(3)  # t(0.975, 2 dof)
    want = f"+{mean:.3f} ± {half:.3f}"
    assert cells[3].startswith(want), (cells[3], want)
    # mean 0.030, half width 0.050: the interval includes 0, so no mark.
    assert "↑" not in cells[3] and "↓" not in cells[3], cells[3]
    assert cells[4] == "-", cells[4]  # no sampled files
    assert cells[6].startswith("+0.100 ± 0.000") and "**↑**" in cells[6], cells[6]  # a gain
    trained = [0.70 + x for x in diffs]
    pm = sum(trained) / 3
    assert cells[2].startswith(f"{pm:.3f} ± "), cells[2]
    km = [t - 0.90 for t in trained]
    km_mean = sum(km) / 3
    assert cells[8].startswith(f"{km_mean:+.3f} ± "), cells[8]
    assert "↓" in cells[8], cells[8]
    print("ok")


if __name__ == "__main__":
    main()
