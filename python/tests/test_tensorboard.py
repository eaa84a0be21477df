"""Every run's `tb/` reads back with TensorBoard's own EventAccumulator as exactly the values of
its train.csv and eval.csv: each cell under `train/<column>` or `eval/<column>` at its row's
step, as a float32, and nothing else; also after a resume and an extension."""

import csv
import re

import numpy as np
from tensorboard.backend.event_processing import event_accumulator

from conftest import run_peerrl

SMALL = [
    "--set", "td3.hidden=[32, 32]", "--set", "batch_size=64", "--set", "eval_every=100",
    "--set", "log_every=100", "--set", "eval_episodes=2", "--checkpoint-every", "100",
]


def csv_series(run):
    """The CSVs' cells by tag: a list of (step, value) per column but the step."""
    series = {}
    for kind in ("train", "eval"):
        with open(run / f"{kind}.csv", newline="") as file:
            for row in csv.DictReader(file):
                step = int(row["step"])
                for column, cell in row.items():
                    if column != "step" and cell != "":
                        series.setdefault(f"{kind}/{column}", []).append((step, float(cell)))
    return series


def assert_tensorboard_holds_the_csvs(run):
    files = sorted((run / "tb").iterdir())
    assert len(files) == 1, files
    assert re.fullmatch(r"events\.out\.tfevents\.\d+\.\S+", files[0].name), files[0].name
    # Size guidance 0 keeps every event rather than a sample of them.
    accumulator = event_accumulator.EventAccumulator(
        str(run / "tb"), size_guidance={event_accumulator.SCALARS: 0}
    )
    accumulator.Reload()
    expected = csv_series(run)
    tags = accumulator.Tags()
    assert sorted(tags["scalars"]) == sorted(expected)
    assert not any(tags[kind] for kind in ("tensors", "histograms", "images", "audio"))
    for tag, points in expected.items():
        read = accumulator.Scalars(tag)
        assert [e.step for e in read] == [step for step, _ in points], tag
        np.testing.assert_array_equal(
            np.array([e.value for e in read], dtype=np.float32),
            np.array([value for _, value in points], dtype=np.float32),
            err_msg=tag,
        )
    assert expected["eval/mean_return"], "an evaluation is logged"


def test_a_training_run_logs_its_csvs_to_tensorboard(td3_bc_run):
    assert_tensorboard_holds_the_csvs(td3_bc_run)
    assert {"train/critic_loss", "train/actor_loss", "eval/mean_return"} <= set(
        csv_series(td3_bc_run)
    )


def test_an_online_run_logs_its_csvs_to_tensorboard(td3_online_run):
    assert_tensorboard_holds_the_csvs(td3_online_run)


def test_a_finetuning_run_logs_its_csvs_to_tensorboard(peerrl_bin, td3_bc_run, tmp_path):
    out = tmp_path / "finetune"
    run_peerrl(
        peerrl_bin, "finetune", td3_bc_run, "--steps", "200", "--eval-every", "100",
        "--eval-episodes", "1", "--out", out, "--quiet",
    )
    assert_tensorboard_holds_the_csvs(out)
    assert [step for step, _ in csv_series(out)["eval/mean_return"]] == [0, 100, 200]


def test_a_resumed_and_an_extended_run_log_each_step_once(peerrl_bin, tmp_path):
    run = tmp_path / "run"
    run_peerrl(
        peerrl_bin, "train", "--algo", "td3-bc", "--dataset", "lineworld-easy", "--steps", "300",
        *SMALL, "--out", run, "--quiet",
    )
    # A run killed before its last checkpoint: it resumes from step 200, and the logs of step
    # 300 are written again.
    (run / "summary.json").unlink()
    for path in (run / "checkpoints").glob("step_000000300.*"):
        path.unlink()
    run_peerrl(peerrl_bin, "train", "--resume", run, "--quiet")
    assert_tensorboard_holds_the_csvs(run)

    # Extended to 450 steps: the logs go on from those of step 300, and end as a 450-step run's.
    run_peerrl(peerrl_bin, "train", "--resume", run, "--steps", "450", "--quiet")
    assert_tensorboard_holds_the_csvs(run)
    assert [step for step, _ in csv_series(run)["eval/mean_return"]] == [100, 200, 300, 400, 450]

    direct = tmp_path / "direct"
    run_peerrl(
        peerrl_bin, "train", "--algo", "td3-bc", "--dataset", "lineworld-easy", "--steps", "450",
        *SMALL, "--out", direct, "--quiet",
    )
    timing = "train/steps_per_second"
    without_timing = {t: s for t, s in csv_series(run).items() if t != timing}
    assert without_timing == {t: s for t, s in csv_series(direct).items() if t != timing}
    assert_tensorboard_holds_the_csvs(direct)
