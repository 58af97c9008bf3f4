"""aerocharge.Env: Gymnasium's checker, spaces, seeding, the episode's end,
and bit-identical parity with the Rust core through `aerocharge trace`."""

import csv
import subprocess

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import aerocharge


def test_gymnasiums_checker_passes_for_every_observation_mode():
    for mode in ("paper", "extended", "ego", "operator"):
        env = aerocharge.Env(observation=mode)
        check_env(env, skip_render_check=True)
    check_env(aerocharge.Env(motion="copter", observation="ego").unwrapped, skip_render_check=True)
    check_env(aerocharge.Env(motion="copter", observation="operator").unwrapped, skip_render_check=True)


def test_spaces_follow_the_scenario():
    env = aerocharge.Env()
    # paper: UAV (x, y) and every BLS (x, y), normalised: 2 + 2 N = 42
    assert env.observation_space.shape == (42,)
    assert env.observation_space.dtype == np.float32
    assert np.all(env.observation_space.low == 0) and np.all(env.observation_space.high == 1)
    assert env.action_space == gym.spaces.Box(-1, 1, (3,), np.float32)
    ego = aerocharge.Env({"observation": "ego", "n_sensors": 10})
    # ego: 3 + 3 N; the offsets may be negative, backlogs and time may not
    assert ego.observation_space.shape == (33,)
    assert ego.observation_space.low[3] == -1 and ego.observation_space.low[5] == 0
    assert ego.n_sensors == 10 and ego.slots == 200
    # operator: 7 + 4 N; target offset in [-1, 1], velocity in [-2, 2], then
    # per BLS offset, backlog and delivered share (1/2 before any delivery)
    op = aerocharge.Env({"observation": "operator", "n_sensors": 10})
    assert op.observation_space.shape == (47,)
    lo, hi = op.observation_space.low, op.observation_space.high
    assert list(lo[3:11]) == [-1, -1, -2, -2, -1, -1, 0, 0]
    assert list(hi[3:11]) == [1, 1, 2, 2, 1, 1, 1, 1]
    obs, _ = op.reset(seed=3)
    assert np.all(obs[3:7] == 0) and np.all(obs[10::4] == 0.5)


def test_the_first_step_by_hand():
    # docs/model.md: the UAV starts at (100, 100) in a 400 m x 400 m area;
    # u = (0.5, -0.5, 1) moves it 10 m east and 10 m south at 10 W
    env = aerocharge.Env()
    obs, info = env.reset(seed=7)
    assert info == {"seed": 7}
    assert obs[0] == np.float32(100 / 400) and obs[1] == np.float32(100 / 400)
    obs, r, term, trunc, info = env.step(np.array([0.5, -0.5, 1.0], np.float32))
    assert info["position_m"] == pytest.approx((110.0, 90.0))
    assert info["p_u_w"] == pytest.approx(10.0)
    assert obs[0] == np.float32(110.0) * np.float32(1 / 400)
    assert not term and not trunc and np.isfinite(r)
    for k in ("data_bits", "energy_j", "jain", "fair_data_bits", "lost_bits"):
        assert np.isfinite(info[k]), k
    assert info["energy_j"] == pytest.approx(info["energy_propulsion_j"] + info["energy_charging_j"])


def test_truncated_after_t_slots_with_the_episodes_measures():
    env = aerocharge.Env(slots=20)
    env.reset(seed=3)
    for t in range(20):
        obs, r, term, trunc, info = env.step([0.1, 0.2, 1.0])
        assert not term
        assert trunc == (t == 19)
    ep = info["episode"]
    assert ep["slots"] == 20
    for k in ("f1", "f1_per_slot", "f1_cumulative", "total_data_bits", "final_jain", "f2",
              "worst_share", "unserved_bls", "border_slots"):
        assert k in ep, k
    # the bound is opt-in (milliseconds per episode)
    assert "data_bound_bits" not in ep
    with pytest.raises(RuntimeError, match="reset"):
        env.step([0, 0, 0])
    scored = aerocharge.Env(slots=20, bound=True)
    scored.reset(seed=3)
    for t in range(20):
        *_, info = scored.step([0.1, 0.2, 1.0])
    ep2 = info["episode"]
    assert ep2["data_bound_bits"] >= ep2["total_data_bits"] > 0
    assert ep2["bound_fraction"] == pytest.approx(ep2["total_data_bits"] / ep2["data_bound_bits"], rel=1e-6)
    assert {k: v for k, v in ep2.items() if "bound" not in k} == ep


def test_slot_info_off_leaves_only_the_episodes_measures():
    full, lean = aerocharge.Env(slots=20), aerocharge.Env(slots=20, slot_info=False)
    full.reset(seed=5)
    lean.reset(seed=5)
    for t in range(20):
        a = [0.3 * np.sin(t), -0.2, 1.0]
        of, rf, _, tf, inf = full.step(a)
        ol, rl, _, tl, inl = lean.step(a)
        # the same episode to the bit; only the info is thinner
        assert np.array_equal(of, ol) and rf == rl and tf == tl
        assert "data_bits" in inf
        assert inl == ({} if t < 19 else {"episode": inf["episode"]})


def test_seeding_is_deterministic_and_continues_like_evaluate():
    a, b = aerocharge.Env(redraw_sensors=True), aerocharge.Env(redraw_sensors=True)
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    assert np.array_equal(oa, ob)
    # later resets without a seed: 12, 13, ... as `evaluate` numbers episodes
    _, info = a.reset()
    assert info["seed"] == 12
    oc, _ = b.reset(seed=12)
    assert np.array_equal(a._core.reset(12), oc)
    # no seed ever: drawn from np_random, reproducible through it
    c = aerocharge.Env()
    _, i1 = c.reset()
    assert 0 <= i1["seed"] < 2**63


def test_make_registers_the_env():
    env = gym.make("AeroCharge-v0", scenario={"n_sensors": 5})
    obs, _ = env.reset(seed=0)
    assert obs.shape == (12,)
    assert env.spec.id == "AeroCharge-v0"


def _trace(cli, scenario, actions, seed, out):
    cmd = [str(cli), "trace", "--actions", str(actions), "--seed", str(seed), "--out", str(out)]
    if scenario is not None:
        cmd += ["--scenario", str(scenario)]
    subprocess.run(cmd, check=True, capture_output=True)
    with open(out, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("scenario", [None, "policies/paper-metric.toml"])
def test_bit_identical_to_the_rust_core_through_trace(cli, root, data, tmp_path, scenario):
    # the committed action file, replayed by `aerocharge trace` and stepped
    # here: every reward, position, power, energy, Jain and per-BLS datum
    # equal to the bit (the CSV prints each f32 at its shortest round trip)
    path = None if scenario is None else root / scenario
    rows = _trace(cli, path, data / "actions.csv", 5, tmp_path / "t.csv")
    with open(data / "actions.csv", newline="") as f:
        actions = [[float(r["u1"]), float(r["u2"]), float(r["u3"])] for r in csv.DictReader(f)]
    env = aerocharge.Env(path)
    n = env.n_sensors
    obs, _ = env.reset(seed=5)
    inv_w = np.float32(1.0) / np.float32(400.0)
    assert len(rows) == len(actions) == 200
    for t, (row, u) in enumerate(zip(rows, actions)):
        obs, r, _, trunc, info = env.step(np.asarray(u, np.float32))
        f = np.float32
        assert f(r) == f(row["reward"]), (t, r, row["reward"])
        assert f(info["position_m"][0]) == f(row["x"]) and f(info["position_m"][1]) == f(row["y"])
        assert f(info["p_u_w"]) == f(row["p_u"])
        assert f(info["energy_propulsion_j"]) == f(row["energy_propulsion"])
        assert f(info["energy_charging_j"]) == f(row["energy_charging"])
        assert f(info["data_bits"]) == f(row["data_total"])
        assert f(info["jain"]) == f(row["jain"])
        assert [f(x) for x in info["data_bits_per_bls"]] == [f(row[f"data_{i}"]) for i in range(n)]
        # the observation's UAV position: x / w in f32, as core computes it
        assert obs[0] == f(row["x"]) * inv_w and obs[1] == f(row["y"]) * inv_w
    assert trunc


def test_bad_scenarios_name_the_field_and_range():
    with pytest.raises(ValueError, match=r"`slot_s` = -1: allowed a finite number > 0"):
        aerocharge.Env(slot_s=-1.0)
    with pytest.raises(ValueError, match="n_sensors"):
        aerocharge.Env({"n_sensors": 0})
    with pytest.raises(ValueError, match="unknown field `no_such_key`"):
        aerocharge.Env(no_such_key=1)
    with pytest.raises(ValueError, match="scenario field `observation`: unknown variant `telepathy`, expected one of"):
        aerocharge.Env(observation="telepathy")
    with pytest.raises(ValueError, match="<dict>: scenario field `motion`: unknown variant"):
        aerocharge.Env({"n_sensors": 5, "motion": "warp"})
    with pytest.raises(ValueError, match="cannot read the scenario"):
        aerocharge.Env("/no/such/file.toml")
    with pytest.raises(ValueError, match="allowed a TOML path"):
        aerocharge.Env(42)
    with pytest.raises(ValueError, match="allowed a finite number"):
        aerocharge.Env(slot_s=float("nan"))


def test_bad_actions_are_refused_and_change_nothing():
    env = aerocharge.Env()
    env.reset(seed=1)
    before = env.metrics()
    with pytest.raises(ValueError, match=r"action\[1\] = NaN: allowed a finite number"):
        env.step(np.array([0.0, np.nan, 0.0], np.float32))
    with pytest.raises(ValueError, match=r"expected shape \(3,\), got \(2,\)"):
        env.step(np.zeros(2, np.float32))
    with pytest.raises(ValueError, match="expected 3 numbers"):
        env.step("north")
    with pytest.raises(ValueError, match=r"action\[2\] = inf"):
        env.step([0.0, 0.0, float("inf")])
    assert env.metrics() == before
    # float64 and lists are read too; out-of-range values are clamped
    env.step(np.array([2.0, -3.0, 1.0]))
    assert env._core.position() == pytest.approx((120.0, 80.0))


def test_bad_seeds_and_options():
    env = aerocharge.Env()
    for bad in (-1, 2**64, 1.5, "7", True):
        with pytest.raises(ValueError, match="seed"):
            env.reset(seed=bad)
    with pytest.raises(ValueError, match="options"):
        env.reset(seed=0, options={"start": 1})
    env.reset(seed=2**64 - 1)
