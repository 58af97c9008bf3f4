#!/usr/bin/env python3
"""The diagnosis table from run.sh's OUT: per change, the mean over its
seeds of each measure (policy.bin through the kernel on the 100 evaluation
episodes, seeds 0..99) and whether its policies park.

    docs/results/paper-diagnosis/summary.py OUT > table.md

A policy parks when more than half of the BLSs deliver nothing in the mean
episode (the paper-setup policies of docs/results.md leave 16-18 of 20
unserved); the column `parks` counts such seeds.
"""

import json
import pathlib
import re
import statistics
import sys

ORDER = ["paper", "ego", "slot-ratio", "tour-warmup", "reward-x10", "lr-batch", "entropy-0",
         "ego+slot-ratio", "ego+tour-warmup", "slot-ratio+tour-warmup", "ego+slot-ratio+tour-warmup"]
MEASURES = [("f1", "f1 (per-slot)"), ("f1_cumulative", "f1 cumulative"),
            ("total_data_bits", "data (bit)"), ("unserved_bls", "unserved BLSs"),
            ("final_jain", "final Jain")]


def main(out: pathlib.Path):
    runs = {}
    for d in sorted(out.iterdir()):
        m = re.fullmatch(r"(.+)-s(\d+)", d.name)
        ev = d / "evaluate.json"
        if not (m and d.is_dir() and ev.is_file()):
            continue
        e = json.loads(ev.read_text())
        means = {s["metric"]: s["mean"] for s in e["summary"]}
        runs.setdefault(m.group(1), []).append((int(m.group(2)), means))
    changes = [c for c in ORDER if c in runs] + sorted(set(runs) - set(ORDER))
    head = "| change from `paper` | seeds | " + " | ".join(n for _, n in MEASURES) + " | parks |"
    print(head)
    print("|" + "---|" * (len(MEASURES) + 3))
    for c in changes:
        rs = sorted(runs[c])
        n_bls = 20
        row = [f"`{c}`", str(len(rs))]
        for key, _ in MEASURES:
            xs = [r[key] for _, r in rs]
            mean = statistics.mean(xs)
            each = " / ".join(f"{x:.0f}" if abs(x) >= 10 else f"{x:.2f}" for x in xs)
            row.append(f"{mean:.0f} ({each})" if abs(mean) >= 10 else f"{mean:.3f} ({each})")
        parks = sum(r["unserved_bls"] > n_bls / 2 for _, r in rs)
        row.append(f"{parks} of {len(rs)}")
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main(pathlib.Path(sys.argv[1]))
