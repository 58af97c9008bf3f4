"""Steps per second from Python, with a constant action, resets included:

    .venv/bin/python python/bench.py [--seconds 3]

- `aerocharge.Env.step` (one env, one Rust call per step), and the same
  with `slot_info=False` (info empty but at the episode's end);
- `aerocharge.VectorEnv` with 64 envs on one thread (`copy=False`: the
  arrays it writes in place), counted in env-steps;
- the same with 64 envs on 2 threads;
- the plain-NumPy port of the same step (python/numpy_env.py).

Each figure is the best of three timed rounds of about `--seconds` s. Run
`aerocharge bench env --action 0.3,-0.2,1.0` beside it for the Rust core alone
on the same constant action.
"""

import argparse
import json
import pathlib
import sys
import time

import numpy as np

import aerocharge

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from numpy_env import NumpyEnv  # noqa: E402

ACTION = np.array([0.3, -0.2, 1.0], np.float32)


def rate(run, seconds):
    best = 0.0
    for _ in range(3):
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            n += run()
        best = max(best, n / (time.perf_counter() - t0))
    return best


def single(env, steps=2000):
    def run():
        env.reset(seed=0)
        step = env.step
        for _ in range(steps):
            _, _, _, trunc, _ = step(ACTION)
            if trunc:
                env.reset()
        return steps

    return run


def vector(v, steps=200):
    a = np.tile(ACTION, (v.num_envs, 1))

    def run():
        v.reset(seed=0)
        step = v.step
        for _ in range(steps):
            step(a)
        return steps * v.num_envs

    return run


def numpy_port(steps=2000):
    core = aerocharge.Env()
    env = NumpyEnv(core._core.sensors())

    def run():
        env.reset()
        for _ in range(steps):
            _, _, _, trunc, _ = env.step(ACTION)
            if trunc:
                env.reset()
        return steps

    return run


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--out", help="write the figures as JSON")
    a = ap.parse_args()
    r = {
        "env_step_per_s": rate(single(aerocharge.Env()), a.seconds),
        "env_step_no_slot_info_per_s": rate(single(aerocharge.Env(slot_info=False)), a.seconds),
        "vector64_1thread_env_steps_per_s": rate(vector(aerocharge.VectorEnv(64, copy=False)), a.seconds),
        "vector64_2threads_env_steps_per_s": rate(
            vector(aerocharge.VectorEnv(64, threads=2, copy=False)), a.seconds
        ),
        "numpy_port_step_per_s": rate(numpy_port(), a.seconds),
    }
    for k, x in r.items():
        print(f"{k:36s} {x:14,.0f}")
    if a.out:
        pathlib.Path(a.out).write_text(json.dumps(r, indent=2))


if __name__ == "__main__":
    main()
