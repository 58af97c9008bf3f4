"""The event files of `train`, `es` and `evaluate --out`, read back with
TensorBoard's own reader (its event accumulator): every CSV value is there
at its step, as the float32 TensorBoard stores, and a resumed run goes on
from its checkpoint without a second copy of any step.

The CLI is `AEROCHARGE_BIN` (scripts/test.sh sets it) or the debug build.
"""

import csv
import json
import pathlib
import shutil
import subprocess

import numpy as np
import pytest
from tensorboard.backend.event_processing import event_accumulator as ea

from cli_helpers import aerocharge

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def cli() -> pathlib.Path:
    return aerocharge()


def run(cli, *args):
    subprocess.run([str(cli), *map(str, args)], check=True, capture_output=True)


def scalars(tb_dir: pathlib.Path) -> dict:
    """Every scalar tag of the run in tb_dir: tag -> [(step, value)]."""
    acc = ea.EventAccumulator(str(tb_dir), size_guidance={ea.SCALARS: 0})
    acc.Reload()
    return {t: [(e.step, e.value) for e in acc.Scalars(t)] for t in acc.Tags()["scalars"]}


def read_csv(path: pathlib.Path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def assert_csv_in_tb(rows, tags, prefix, step_col, step_of=lambda s: s):
    """Every column of every row is the tag prefix/column at the row's step."""
    assert rows, "no rows"
    for col in rows[0]:
        if col == step_col:
            continue
        tag = f"{prefix}/{col}"
        assert tag in tags, f"{tag} missing: {sorted(tags)}"
        got = dict(tags[tag])
        steps = [s for s, _ in tags[tag]]
        assert len(steps) == len(set(steps)), f"{tag}: a step twice: {steps}"
        assert len(got) == len(rows), f"{tag}: {len(got)} points, {len(rows)} rows"
        for r in rows:
            step = step_of(int(r[step_col]))
            want = np.float32(float(r[col]))
            have = np.float32(got[step])
            assert (np.isnan(want) and np.isnan(have)) or want == have, (tag, step, want, have)


TRAIN = ["--algo", "sac", "--hidden", "16,16", "--learning-starts", "400",
         "--eval-every", "2", "--checkpoint-every", "2"]


def test_train_curves_equal_its_csvs(cli, tmp_path):
    d = tmp_path / "run"
    run(cli, "train", *TRAIN, "--episodes", "6", "--out", d)
    tags = scalars(d / "tb")
    assert_csv_in_tb(read_csv(d / "metrics.csv"), tags, "train", "episode")
    assert_csv_in_tb(read_csv(d / "eval.csv"), tags, "eval", "episode")
    # the intervals eval.csv has no column for
    for t in ("f1_per_slot_ci95", "f1_cumulative_ci95", "total_data_ci95"):
        assert [s for s, _ in tags[f"eval/{t}"]] == [1, 3, 5]
        assert all(v >= 0 for _, v in tags[f"eval/{t}"])


def test_a_resumed_run_continues_its_curves_without_a_second_copy(cli, tmp_path):
    d = tmp_path / "run"
    run(cli, "train", *TRAIN, "--episodes", "4", "--out", d)
    kept = d / "checkpoint-4.bin"
    shutil.copy(d / "checkpoint.bin", kept)
    # on to 6 episodes, then "killed": its checkpoint of 4 episodes put back,
    # so steps 4 and 5 were written once already when the run resumes
    run(cli, "train", "--resume", d, "--episodes", "6")
    first = scalars(d / "tb")
    assert [s for s, _ in first["train/f1"]] == list(range(6))
    shutil.copy(kept, d / "checkpoint.bin")
    run(cli, "train", "--resume", d, "--episodes", "8")
    tags = scalars(d / "tb")
    assert [s for s, _ in tags["train/f1"]] == list(range(8))
    assert len(list((d / "tb").glob("events.out.tfevents.*"))) == 1
    rows = read_csv(d / "metrics.csv")
    assert [int(r["episode"]) for r in rows] == list(range(8))
    assert_csv_in_tb(rows, tags, "train", "episode")
    assert_csv_in_tb(read_csv(d / "eval.csv"), tags, "eval", "episode")
    # training is deterministic: the steps written twice agree
    assert dict(first["train/f1"])[5] == dict(tags["train/f1"])[5]


def test_es_curves_equal_its_csvs_and_resume(cli, tmp_path):
    d = tmp_path / "es"
    es = ["--scenario", ROOT / "policies" / "default.toml", "--hidden", "4",
          "--episodes", "2", "--population", "4", "--validate-every", "2",
          "--validation-episodes", "2"]
    run(cli, "es", *es, "--iterations", "2", "--out", d)
    run(cli, "es", "--resume", d, "--iterations", "4")
    tags = scalars(d / "tb")
    assert_csv_in_tb(read_csv(d / "es.csv"), tags, "es", "iteration")
    # validation at the 0-based iteration after which it ran
    val = read_csv(d / "validation.csv")
    assert [int(r["iterations"]) for r in val] == [2, 4]
    assert_csv_in_tb(val, tags, "validation", "iterations", lambda s: s - 1)
    # the spread of the candidates and the step taken, every iteration
    for t in ("es/candidate_std", "es/step_norm"):
        assert [s for s, _ in tags[t]] == [0, 1, 2, 3]
        assert all(v > 0 for _, v in tags[t])


def test_evaluate_writes_one_run_per_policy(cli, tmp_path):
    out = tmp_path / "e.json"
    run(cli, "evaluate", "--policy", "tour", "planner", "--episodes", "3", "--seed", "5",
        "--out", out)
    evals = json.loads(out.read_text())
    for e in evals:
        tags = scalars(tmp_path / "e.tb" / e["policy"])
        f1 = tags["evaluate/f1"]
        assert [s for s, _ in f1] == [5, 6, 7]
        for ep, (_, v) in zip(e["episodes"], f1):
            assert np.float32(ep["f1"]) == np.float32(v)
