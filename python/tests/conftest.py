"""Fixtures the Python tests share: the peerrl binary the suite built, and small trained runs
made with it once per test session."""

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def peerrl_bin():
    """The release binary `make test` builds (`PEERRL_BIN` names another)."""
    path = Path(os.environ.get("PEERRL_BIN", REPO / "target" / "release" / "peerrl"))
    if not path.exists():
        pytest.fail(f"{path} is missing: build it with `cargo build --release --features mujoco`")
    return path


def run_peerrl(peerrl_bin, *args):
    """Runs the binary and returns its stdout; a non-zero exit fails the test with its stderr."""
    done = subprocess.run([str(peerrl_bin), *map(str, args)], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.fail(f"peerrl {' '.join(map(str, args))} exited {done.returncode}:\n{done.stderr}")
    return done.stdout


@pytest.fixture(scope="session")
def td3_bc_run(peerrl_bin, tmp_path_factory):
    """A TD3+BC run on the built-in lineworld-easy dataset: small networks, 400 steps,
    evaluations and logs every 100 steps."""
    out = tmp_path_factory.mktemp("runs") / "td3-bc"
    run_peerrl(
        peerrl_bin, "train", "--algo", "td3-bc", "--dataset", "lineworld-easy", "--steps", "400",
        "--set", "td3.hidden=[32, 32]", "--set", "batch_size=64", "--set", "eval_every=100",
        "--set", "log_every=100", "--set", "eval_episodes=2", "--out", out, "--quiet",
    )
    return out


@pytest.fixture(scope="session")
def td3_online_run(peerrl_bin, tmp_path_factory):
    """An online TD3 run on lineworld: 500 steps, the first 100 of them warm-up, evaluations
    every 250 steps."""
    out = tmp_path_factory.mktemp("runs") / "online-td3"
    run_peerrl(
        peerrl_bin, "online", "--env", "lineworld", "--algo", "td3", "--steps", "500",
        "--set", "warmup_steps=100", "--set", "eval_every=250", "--set", "eval_episodes=1",
        "--set", "td3.hidden=[32, 32]", "--out", out, "--quiet",
    )
    return out


@pytest.fixture(scope="session")
def hopper_random(peerrl_bin, tmp_path_factory):
    """1000 transitions of Hopper-v5 by a randomly initialised policy, seed 3, as
    `peerrl datasets collect` writes them (D4RL layout)."""
    out = tmp_path_factory.mktemp("datasets") / "hopper-random.hdf5"
    run_peerrl(
        peerrl_bin, "datasets", "collect", "--env", "Hopper-v5", "--kind", "random",
        "--transitions", "1000", "--seed", "3", "--out", out,
    )
    return out


@pytest.fixture(scope="session")
def hopper_td3_bc_run(peerrl_bin, hopper_random, tmp_path_factory):
    """A TD3+BC run of 50 steps on `hopper_random`, small networks, one evaluation episode."""
    out = tmp_path_factory.mktemp("runs") / "td3-bc-hopper"
    run_peerrl(
        peerrl_bin, "train", "--algo", "td3-bc", "--dataset", hopper_random, "--steps", "50",
        "--set", "td3.hidden=[16, 16]", "--set", "batch_size=32", "--set", "eval_every=50",
        "--set", "log_every=50", "--set", "eval_episodes=1", "--out", out, "--quiet",
    )
    return out
