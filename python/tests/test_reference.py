"""The PyTorch reference trainers of bench/reference/ (installed by `make bench-reference`):
a run stopped at a checkpoint and started again writes the CSV the uninterrupted run writes."""

import pathlib
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("scipy")
h5py = pytest.importorskip("h5py")

REFERENCE = pathlib.Path(__file__).resolve().parents[2] / "bench" / "reference"


@pytest.fixture(scope="module")
def hopper_file(tmp_path_factory):
    """400 random transitions of Hopper's sizes in the D4RL layout."""
    rng = np.random.default_rng(0)
    path = tmp_path_factory.mktemp("reference") / "hopper.hdf5"
    n = 400
    with h5py.File(path, "w") as f:
        f["observations"] = rng.normal(size=(n, 11)).astype(np.float32)
        f["next_observations"] = rng.normal(size=(n, 11)).astype(np.float32)
        f["actions"] = rng.uniform(-1, 1, size=(n, 3)).astype(np.float32)
        f["rewards"] = rng.normal(size=n).astype(np.float32)
        f["terminals"] = np.zeros(n, dtype=bool)
    return path


def train(script, dataset, csv, steps, *extra):
    subprocess.run(
        [sys.executable, str(REFERENCE / script), str(dataset), "--steps", str(steps),
         "--eval-every", "10", "--eval-episodes", "1", "--log-window", "15", "--seed", "3",
         "--k", "4", "--csv", str(csv), *extra],
        check=True, capture_output=True, cwd=REFERENCE,
    )


@pytest.mark.parametrize(
    "script, extra", [("pic_td3_train.py", []), ("epic_train.py", ["--num-critics", "2"])]
)
def test_a_resumed_reference_run_writes_the_uninterrupted_runs_csv(
    hopper_file, tmp_path, script, extra
):
    pytest.importorskip("gymnasium")
    whole = tmp_path / "whole.csv"
    train(script, hopper_file, whole, 20, *extra)
    resumed = tmp_path / "resumed.csv"
    checkpoint = tmp_path / "state.pt"
    # Checkpoints at 5 and 10; the second process goes on from 10, its first row (at 20)
    # averaging a window of 15 steps that began in the first.
    keep = ["--checkpoint", str(checkpoint), "--checkpoint-every", "5", *extra]
    train(script, hopper_file, resumed, 10, *keep)
    assert len(resumed.read_text().splitlines()) == 2
    train(script, hopper_file, resumed, 20, *keep)
    assert resumed.read_bytes() == whole.read_bytes()
    assert len(whole.read_text().splitlines()) == 3
