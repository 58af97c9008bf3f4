"""The NumPy port of python/numpy_env.py (the speed comparison's baseline)
steps the same model: on the deterministic full-buffer traffic its rewards
follow the Rust core's to float32 rounding."""

import pathlib
import sys

import numpy as np

import aerocharge

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from numpy_env import NumpyEnv  # noqa: E402


def test_the_numpy_port_is_the_same_model():
    env = aerocharge.Env(traffic="full-buffer")
    port = NumpyEnv(env._core.sensors(), traffic="full-buffer")
    o1, _ = env.reset(seed=0)
    o2 = port.reset()
    np.testing.assert_allclose(o1, o2, rtol=1e-6)
    rng = np.random.default_rng(3)
    served = 0
    for _ in range(200):
        u = rng.uniform(-1, 1, 3).astype(np.float32)
        o1, r1, _, t1, info = env.step(u)
        o2, r2, _, t2, _ = port.step(u)
        served += info["data_bits"] > 0
        np.testing.assert_allclose(o1, o2, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(r1, r2, rtol=2e-4, atol=1e-6)
        assert t1 == t2
    # the walk served someone: the comparison covered the link model
    assert served > 5
