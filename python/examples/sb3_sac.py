"""Stable-Baselines3 SAC on AeroCharge-v0, the recipe's scenario, 64-64.

    pip install ./python stable-baselines3 torch
    python python/examples/sb3_sac.py --episodes 300 --out runs/sb3

Trains SB3's SAC (its defaults but for the network width, the paper's
lr 3e-4, batch 256, gamma 0.99, tau 0.005) for `--episodes` episodes of 200
slots on `policies/recipe-scenario.toml`, then scores the trained actor's
deterministic action on 100 episodes (seeds 0..99) with
`aerocharge.evaluate`, the same episodes as `aerocharge evaluate`. Compare
with `aerocharge train --algo sac --hidden 64,64 --episodes N` on the same
machine (docs/python.md).
"""

import argparse
import json
import pathlib
import time

import gymnasium as gym
import numpy as np

import aerocharge

ROOT = pathlib.Path(__file__).resolve().parents[2]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenario", default=str(ROOT / "policies/recipe-scenario.toml"))
    ap.add_argument("--out", default="runs/sb3")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (on a 2-core machine 1 thread ran 49 steps/s, 2 threads 25)")
    a = ap.parse_args()

    import torch  # large: imported only here
    from stable_baselines3 import SAC

    torch.set_num_threads(a.threads)

    env = gym.make("AeroCharge-v0", scenario=a.scenario)
    model = SAC(
        "MlpPolicy",
        env,
        learning_rate=3e-4,
        batch_size=256,
        gamma=0.99,
        tau=0.005,
        policy_kwargs={"net_arch": [64, 64]},
        seed=a.seed,
        verbose=0,
    )
    slots = env.unwrapped.slots
    t0 = time.perf_counter()
    model.learn(total_timesteps=a.episodes * slots, progress_bar=False)
    wall = time.perf_counter() - t0

    def act(obs):
        u, _ = model.predict(np.asarray(obs, np.float32), deterministic=True)
        return u

    e = aerocharge.evaluate(act, episodes=100, scenario=a.scenario, seed=0)
    summary = {s["metric"]: s["mean"] for s in e["summary"]}
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    report = {"episodes": a.episodes, "train_wall_s": wall, "summary": summary}
    (out / "sb3-sac.json").write_text(json.dumps(report, indent=2))
    print(f"SB3 SAC 64-64, {a.episodes} episodes in {wall:.0f} s: "
          f"f1 {summary['f1']:.0f} bit (cumulative {summary['f1_cumulative']:.0f}), "
          f"data {summary['total_data_bits']:.0f} bit, f2 {summary['f2']:.0f} J")


if __name__ == "__main__":
    main()
