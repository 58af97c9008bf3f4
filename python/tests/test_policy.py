"""aerocharge.Policy (the no_std kernel) and aerocharge.evaluate against the
CLI's `evaluate --out` JSON, and every bad blob refused by name."""

import json
import subprocess

import numpy as np
import pytest

import aerocharge


def _cli_eval(cli, root, policy, episodes, scenario, tmp_path):
    out = tmp_path / "e.json"
    cmd = [str(cli), "evaluate", "--policy", policy, "--episodes", str(episodes), "--out", str(out)]
    if scenario:
        cmd += ["--scenario", str(root / scenario)]
    subprocess.run(cmd, check=True, capture_output=True, cwd=root)
    return json.loads(out.read_text())


@pytest.mark.parametrize(
    "policy,scenario",
    [
        ("policies/paper-metric.bin", "policies/paper-metric.toml"),
        ("tour", None),
        ("planner", "policies/paper-metric.toml"),
        # an `operator`-observation policy (docs/learning.md, issue 20)
        ("docs/results/operator-first/operator-perslot-s1.bin", "docs/results/operator-first/scenario-perslot.toml"),
    ],
)
def test_evaluate_equals_the_clis_json(cli, root, tmp_path, policy, scenario, monkeypatch):
    monkeypatch.chdir(root)
    want = _cli_eval(cli, root, policy, 100, scenario, tmp_path)
    p = aerocharge.Policy.load(policy) if policy.endswith(".bin") else policy
    got = aerocharge.evaluate(p, episodes=100, scenario=scenario, seed=0)
    # every episode and every summary equal (the JSON is the same serde output)
    assert got == want


def test_a_python_callable_gets_the_kernels_numbers(root):
    p = aerocharge.Policy.load(root / "policies/paper-metric.bin")
    sc = root / "policies/paper-metric.toml"
    by_kernel = aerocharge.evaluate(p, episodes=3, scenario=sc)
    by_callable = aerocharge.evaluate(lambda obs: p.act(obs), episodes=3, scenario=sc)
    assert by_callable["episodes"] == by_kernel["episodes"]
    assert by_callable["policy"] == "callable"


def test_a_callable_that_fails_raises_its_own_error():
    def broken(obs):
        raise KeyError("the agent's own bug")

    with pytest.raises(KeyError, match="the agent's own bug"):
        aerocharge.evaluate(broken, episodes=1)
    with pytest.raises(ValueError, match=r"action\[0\] = NaN"):
        aerocharge.evaluate(lambda o: [np.nan, 0, 0], episodes=1)
    with pytest.raises(ValueError, match="expected shape"):
        aerocharge.evaluate(lambda o: [0, 0], episodes=1)


def test_act_one_and_a_batch(root):
    env = aerocharge.Env(root / "policies/paper-metric.toml")
    p = aerocharge.Policy.load(root / "policies/paper-metric.bin", env=env)
    assert p.observation_mode == "ego" and p.obs_dim == 63 and not p.quantized
    obs, _ = env.reset(seed=0)
    one = p.act(obs)
    assert one.shape == (3,) and np.all(np.abs(one) <= 1)
    batch = np.stack([obs, obs * 0.5])
    two = p.act(batch)
    assert two.shape == (2, 3) and np.array_equal(two[0], one)
    assert np.array_equal(p(obs), one)


def test_the_kernel_decoded_once_acts_the_same_every_call(root):
    # Policy decodes and checks its blob once and keeps the kernel's scratch
    # between calls: a batch equals its rows one by one, a refused row names
    # itself and leaves the next call's answer unchanged
    env = aerocharge.Env(root / "policies/paper-metric.toml")
    p = aerocharge.Policy.load(root / "policies/paper-metric.bin", env=env)
    rows = [env.reset(seed=3)[0]]
    for _ in range(199):  # an episode's 200 slots
        rows.append(env.step(p.act(rows[-1]))[0])
    batch = np.stack(rows)
    want = np.stack([p.act(o) for o in rows])
    assert np.array_equal(p.act(batch), want)
    assert np.array_equal(p.act(np.asfortranarray(batch)), want)
    assert p.act(batch[:0]).shape == (0, 3)
    bad = batch.copy()
    bad[5, 2] = np.nan
    with pytest.raises(ValueError, match=r"obs\[5\]"):
        p.act(bad)
    assert np.array_equal(p.act(batch[7]), want[7])
    assert np.array_equal(p.act(batch), want)


def test_an_operator_policy_acts_on_its_own_observation(root):
    blob = root / "docs/results/operator-first/operator-perslot-s1.bin"
    env = aerocharge.Env(observation="operator")
    p = aerocharge.Policy.load(blob, env=env)
    # 7 + 4 N for N = 20
    assert p.observation_mode == "operator" and p.obs_dim == 87
    obs, _ = env.reset(seed=0)
    u = p.act(obs)
    assert u.shape == (3,) and np.all(np.abs(u) <= 1)
    with pytest.raises(ValueError, match="observation"):
        aerocharge.Policy.load(blob, env=aerocharge.Env(observation="ego"))


def test_the_int8_blob_runs_too(root, tmp_path, cli):
    q8 = tmp_path / "q8.bin"
    subprocess.run(
        [str(cli), "quantize", "--policy", str(root / "policies/paper-metric.bin"),
         "--scenario", str(root / "policies/paper-metric.toml"), "--out", str(q8)],
        check=True, capture_output=True,
    )
    p = aerocharge.Policy.load(q8)
    assert p.quantized
    e = aerocharge.evaluate(p, episodes=2, scenario=root / "policies/paper-metric.toml")
    assert len(e["episodes"]) == 2


def test_a_foreign_truncated_or_corrupt_blob_is_refused(root, tmp_path):
    blob = (root / "policies/paper-metric.bin").read_bytes()
    with pytest.raises(ValueError):
        aerocharge.Policy(blob[: len(blob) // 2], "half.bin")
    flipped = bytearray(blob)
    flipped[len(blob) // 2] ^= 0xFF
    with pytest.raises(ValueError, match="flipped.bin"):
        aerocharge.Policy(bytes(flipped), "flipped.bin")
    with pytest.raises(ValueError):
        aerocharge.Policy(b"", "empty.bin")
    with pytest.raises(ValueError, match="blob: allowed bytes"):
        aerocharge.Policy("policies/paper-metric.bin")
    with pytest.raises(ValueError, match="cannot read the policy"):
        aerocharge.Policy.load(tmp_path / "missing.bin")
    # trained for `ego` observations: a paper-observation env is refused by name
    p = aerocharge.Policy.load(root / "policies/paper-metric.bin")
    with pytest.raises(ValueError, match="Ego observations of 63 values; the scenario gives Paper with 42"):
        p.check(aerocharge.Env())
    with pytest.raises(ValueError, match="Ego observations of 63"):
        aerocharge.evaluate(p, episodes=1)
    with pytest.raises(ValueError, match=r"expected shape \(63,\)"):
        p.act(np.zeros(42, np.float32))
    bad = np.zeros(63, np.float32)
    bad[4] = np.nan
    with pytest.raises(ValueError):
        p.act(bad)


def test_evaluate_refuses_bad_arguments():
    with pytest.raises(ValueError, match="policy \"dqn\": allowed a baseline"):
        aerocharge.evaluate("dqn", episodes=1)
    with pytest.raises(ValueError, match="episodes"):
        aerocharge.evaluate("tour", episodes=0)
    with pytest.raises(ValueError, match="allowed a baseline name"):
        aerocharge.evaluate(42, episodes=1)
    assert "planner" in aerocharge.baselines() and "tour" in aerocharge.baselines()


@pytest.mark.parametrize(
    "d,scenario,table,seed",
    [
        ("docs/results/operator-bc", "scenario.toml", "evaluate-ideal.txt", 0),
        ("docs/results/operator-bc", "scenario-copter.toml", "evaluate-copter.txt", 0),
        # the shipped default.bin before the log-utility one (slot-ratio reward)
        ("docs/results/operator-bc", "scenario-copter.toml", "evaluate-copter-slot-ratio.txt", 0),
        # the SAC log-utility default.bin shipped before the ES residual
        ("docs/results/operator-bc", "scenario-log-utility-copter.toml", "evaluate-copter-log-utility.txt", 0),
        # the shipped operator policies, as policies/README.md gives them
        ("policies", "default.toml", "default-evaluate.txt", 0),
        # on 100 unseen layouts: the ensemble of three learned-dwell runs,
        # the softened one and the unsoftened one before it, and the SAC +
        # BC policy before them
        ("policies", "any-layout-scenario.toml", "any-layout-evaluate.txt", 5_000_000_000),
        # the softened learned dwell shipped before the ensemble (2026-12-21)
        ("docs/results/operator-any-layout/softened", "any-layout-softened-scenario.toml", "any-layout-softened-evaluate.txt", 5_000_000_000),
        # the learned dwell shipped before it was softened (2026-12-21)
        ("docs/results/operator-any-layout/dwell-k96", "any-layout-k96-scenario.toml", "any-layout-k96-evaluate.txt", 5_000_000_000),
        ("docs/results/operator-any-layout", "any-layout-sac-bc-scenario.toml", "any-layout-sac-bc-evaluate.txt", 5_000_000_000),
    ],
)
def test_the_behaviour_cloned_operator_policies_give_the_documented_numbers(root, d, scenario, table, seed):
    # docs/results/operator-bc/evaluate-{ideal,copter}.txt is what
    # docs/learning.md reports for the TD3+BC-style runs beside the planner
    # and the tour, policies/{default,any-layout}-evaluate.txt what
    # policies/README.md reports for the shipped policies: the committed blobs, scenarios and
    # baselines must still give those numbers
    d = root / d
    scenario = d / scenario
    lines = (d / table).read_text().splitlines()
    # `evaluate` now titles its table ("100 episodes, seeds S..: A vs B");
    # the tables committed before it start at the header
    lines = lines[next(i for i, line in enumerate(lines) if line.startswith("metric ")) :]
    names = lines[0].split()[1:]
    want = {}
    for line in lines[1:]:
        cols = line.split()
        # metric, then "mean +- ci95" per policy
        want[cols[0]] = [float(cols[1 + 3 * k]) for k in range(len(names))]
    assert names[1:] == ["planner", "tour"] and {"f1_cumulative", "total_data_bits", "final_jain"} <= set(want)
    got = [
        aerocharge.evaluate(aerocharge.Policy.load(d / names[0]), episodes=100, scenario=scenario, seed=seed),
        aerocharge.evaluate("planner", episodes=100, scenario=scenario, seed=seed),
        aerocharge.evaluate("tour", episodes=100, scenario=scenario, seed=seed),
    ]
    for metric, means in want.items():
        for k, w in enumerate(means):
            g = got[k]["summary"]
            g = next(s["mean"] for s in g if s["metric"] == metric)
            assert g == pytest.approx(w, rel=1e-6, abs=1e-4), (names[k], metric)


RESIDUAL = ("docs/results/residual/es-copter.bin", "docs/results/operator-bc/scenario-copter.toml")


def test_a_residual_blob_says_so_and_evaluates_as_the_cli(cli, root, tmp_path, monkeypatch):
    # weight format 2 records rho; evaluate flies the planner under it
    monkeypatch.chdir(root)
    blob, scenario = RESIDUAL
    p = aerocharge.Policy.load(blob, scenario)
    assert p.rho == pytest.approx(0.3)
    assert p.obs_dim == 87 + 3
    assert aerocharge.Policy.load("policies/paper-metric.bin").rho is None
    want = _cli_eval(cli, root, blob, 20, scenario, tmp_path)
    assert aerocharge.evaluate(p, episodes=20, scenario=scenario) == want
    # in another observation it is refused, naming both
    with pytest.raises(ValueError, match=r"residual of rho 0.3 on the planner\) takes Operator observations of 87"):
        aerocharge.Policy.load(blob, {"observation": "ego"})


def test_act_on_a_residual_input_is_the_clipped_correction(root):
    blob, scenario = RESIDUAL
    p = aerocharge.Policy.load(root / blob)
    r = np.random.default_rng(0)
    obs = r.uniform(0, 1, (16, 90)).astype(np.float32)
    obs[:, -3:] = r.uniform(-1, 1, (16, 3))
    got = p.act(obs)
    b = obs[:, -3:]
    # the correction moves each component by at most rho, inside [-1, 1]
    assert np.all(np.abs(got - b) <= 0.3 + 1e-6)
    assert np.all(np.abs(got) <= 1)
    # and it is not zero: the committed correction does something
    assert np.abs(got - b).max() > 1e-3
    # the same observation with b = 0 gives at most rho
    zero = obs.copy()
    zero[:, -3:] = 0
    assert np.all(np.abs(p.act(zero)) <= 0.3 + 1e-6)
    # each row alone: the same action
    for i in range(16):
        np.testing.assert_array_equal(p.act(obs[i]), got[i])


def _fly(env, pilot, seed):
    """One episode of `pilot` in `env` from `seed`: the episode's measures."""
    env.reset(seed=seed)
    pilot.reset()
    truncated = False
    while not truncated:
        _, _, _, truncated, info = env.step(pilot.act())
    return info["episode"]


def test_a_pilot_flies_the_residual_step_by_step_as_evaluate_does(root):
    blob, scenario = RESIDUAL
    p = aerocharge.Policy.load(root / blob)
    env = aerocharge.Env(root / scenario)
    pilot = aerocharge.Pilot(p, env)
    assert pilot.rho == pytest.approx(0.3)
    want = aerocharge.evaluate(p, episodes=3, scenario=root / scenario)["episodes"]
    for seed in range(3):
        ep = _fly(env, pilot, seed)
        w = want[seed]["metrics"] if "metrics" in want[seed] else want[seed]
        for k in ("f1_cumulative", "total_data_bits", "final_jain", "border_slots"):
            assert np.float32(ep[k]) == np.float32(w[k]), (seed, k)
    assert pilot.refused == 0
    # a plain blob in a Pilot is the kernel on the observation
    plain = aerocharge.Policy.load(root / "policies/paper-metric.bin")
    penv = aerocharge.Env(root / "policies/paper-metric.toml")
    pp = aerocharge.Pilot(plain, penv)
    obs, _ = penv.reset(seed=1)
    pp.reset()
    np.testing.assert_array_equal(pp.act(), plain.act(obs))


def test_a_pilot_refuses_misuse_by_name(root):
    blob, scenario = RESIDUAL
    p = aerocharge.Policy.load(root / blob)
    with pytest.raises(ValueError, match="takes Operator observations of 87"):
        aerocharge.Pilot(p, aerocharge.Env(observation="ego"))
    env = aerocharge.Env(root / scenario)
    pilot = aerocharge.Pilot(p, env)
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="act before reset"):
        pilot.act()
    with pytest.raises(ValueError, match="allowed an aerocharge.Env"):
        aerocharge.Pilot(p, "not an env")
    with pytest.raises(ValueError, match="allowed an aerocharge.Policy"):
        aerocharge.Pilot(blob, env)


DWELL = ("policies/any-layout.bin", "policies/any-layout.toml")


def test_a_learned_dwell_keeps_the_planners_power_and_a_pilot_flies_it_as_evaluate(cli, root, tmp_path, monkeypatch):
    # weight format 3: a residual whose third output sets the planner's
    # dwell; `act` corrects the move only, `Pilot` and `evaluate` also fly
    # the dwell, exactly as the CLI does
    monkeypatch.chdir(root)
    blob, scenario = DWELL
    p = aerocharge.Policy.load(blob, scenario)
    assert p.dwell and p.rho == pytest.approx(0.3)
    assert not aerocharge.Policy.load("policies/default.bin").dwell
    r = np.random.default_rng(1)
    obs = r.uniform(0, 1, (16, p.obs_dim)).astype(np.float32)
    obs[:, -3:] = r.uniform(-1, 1, (16, 3))
    got = p.act(obs)
    b = obs[:, -3:]
    np.testing.assert_array_equal(got[:, 2], b[:, 2])
    assert np.all(np.abs(got[:, :2] - b[:, :2]) <= 0.3 + 1e-6)
    assert np.abs(got[:, :2] - b[:, :2]).max() > 1e-3
    want = _cli_eval(cli, root, blob, 5, scenario, tmp_path)
    assert aerocharge.evaluate(p, episodes=5, scenario=scenario) == want
    env = aerocharge.Env(scenario)
    pilot = aerocharge.Pilot(p, env)
    for seed in range(2):
        ep = _fly(env, pilot, seed)
        w = want["episodes"][seed]
        for k in ("f1_cumulative", "total_data_bits", "final_jain", "border_slots"):
            assert np.float32(ep[k]) == np.float32(w[k]), (seed, k)
    assert pilot.refused == 0
