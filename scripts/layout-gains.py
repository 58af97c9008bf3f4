#!/usr/bin/env python3
"""Where a policy gains over another, layout by layout (docs/learning.md,
"Learned dwell", "Where it gains less").

Reads the JSON of `aerocharge evaluate --layouts L --out E.json --policy A B`
(the first two policies: A against B), redraws each layout's BLSs through
the Python package (`aerocharge.Env` with `placement_seed`), and prints, for
the per-layout difference of cumulative f1 and of total data, its
correlation with a few layout features and B's own measures, then the mean
gain and win rate by quartile of each.

    PYTHONPATH=python python3 scripts/layout-gains.py E.json policies/any-layout-scenario.toml

Needs numpy and the extension built beside the package (scripts/test.sh
places it; or `pip install ./python`).
"""
import json
import sys

import numpy as np

import aerocharge


def mean_of(layout, metric):
    return next(m["value"] for m in layout["mean"] if m["metric"] == metric)


def features(xy, start, d_max):
    """Mean and largest nearest-neighbour distance, BLS pairs within d_max,
    spanning-tree length, spread and the nearest BLS's distance from the
    start, m."""
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    np.fill_diagonal(d, np.inf)
    nn = d.min(1)
    used = np.zeros(len(xy), bool)
    used[0] = True
    dist = d[0].copy()
    mst = 0.0
    for _ in range(len(xy) - 1):
        masked = np.where(used, np.inf, dist)
        j = int(masked.argmin())
        mst += masked[j]
        used[j] = True
        dist = np.minimum(dist, d[j])
    return {
        "nn_mean": nn.mean(),
        "nn_max": nn.max(),
        "close_pairs": float((d < d_max).sum() / 2),
        "mst": mst,
        "spread": xy.std(0).mean(),
        "start": np.linalg.norm(xy - start, axis=1).min(),
    }


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    out, scenario = sys.argv[1], sys.argv[2]
    ev = json.load(open(out))["evaluations"]
    a, b = ev[0], ev[1]
    print(f"{a['policy']} against {b['policy']}: {len(a['layouts'])} layouts, "
          f"{a['episodes_per_layout']} episodes each")
    # every key in force, as `aerocharge scenario` prints them: the same for
    # every layout
    text = aerocharge.Env(scenario).scenario
    keys = dict(line.split(" = ", 1) for line in text.splitlines() if " = " in line)
    start = np.array(json.loads(keys["uav_start_m"]))
    d_max = float(keys["d_max_m"])
    rows = []
    for la, lb in zip(a["layouts"], b["layouts"]):
        env = aerocharge.Env(scenario, redraw_sensors=False, placement_seed=la["placement_seed"])
        env.reset(seed=0)
        xy = np.array(env._core.sensors())
        row = {
            "df1": mean_of(la, "f1_cumulative") - mean_of(lb, "f1_cumulative"),
            "ddata": mean_of(la, "total_data_bits") - mean_of(lb, "total_data_bits"),
            "b_f1": mean_of(lb, "f1_cumulative"),
            "b_jain": mean_of(lb, "final_jain"),
        }
        row.update(features(xy, start, d_max))
        rows.append(row)
    names = list(rows[0])
    m = np.array([[r[k] for k in names] for r in rows])
    c = np.corrcoef(m.T)
    print(f"{'':12s} {'mean':>12s} {'std':>10s} {'r(df1)':>8s} {'r(ddata)':>9s}")
    for i, k in enumerate(names):
        print(f"{k:12s} {m[:, i].mean():12.2f} {m[:, i].std():10.2f} {c[i, 0]:+8.3f} {c[i, 1]:+9.3f}")
    print(f"layouts better on f1: {np.mean(m[:, 0] > 0):.3f}")
    for k in names[2:]:
        i = names.index(k)
        q = np.quantile(m[:, i], [0, 0.25, 0.5, 0.75, 1])
        parts = []
        for lo, hi in zip(q[:-1], q[1:]):
            s = (m[:, i] >= lo) & (m[:, i] <= hi)
            parts.append(f"{m[s, 0].mean():7.0f} ({np.mean(m[s, 0] > 0):.2f})")
        print(f"by quartile of {k:11s}: f1 gain (win rate) " + " / ".join(parts))


if __name__ == "__main__":
    main()
