"""peerrl.load_dataset: built-in datasets, D4RL files and Minari datasets as NumPy arrays in the
D4RL layout, read by the library's loader."""

import json

import h5py
import numpy as np
import peerrl
import pytest

from conftest import run_peerrl

D4RL_KEYS = ["observations", "actions", "rewards", "next_observations", "terminals", "timeouts"]


def check_layout(dataset, obs_dim, act_dim):
    assert sorted(dataset) == sorted(D4RL_KEYS)
    rows = len(dataset["rewards"])
    for key, shape, dtype in [
        ("observations", (rows, obs_dim), np.float32),
        ("actions", (rows, act_dim), np.float32),
        ("rewards", (rows,), np.float32),
        ("next_observations", (rows, obs_dim), np.float32),
        ("terminals", (rows,), np.bool_),
        ("timeouts", (rows,), np.bool_),
    ]:
        assert dataset[key].shape == shape, key
        assert dataset[key].dtype == dtype, key


def test_a_builtin_dataset_has_the_size_and_returns_the_cli_reports(peerrl_bin):
    dataset = peerrl.load_dataset("lineworld-hard")
    check_layout(dataset, obs_dim=1, act_dim=1)
    info = json.loads(run_peerrl(peerrl_bin, "datasets", "info", "lineworld-hard", "--json"))
    stats = info["stats"]
    assert len(dataset["rewards"]) == stats["transitions"]
    assert int(dataset["terminals"].sum()) == stats["terminals"]
    assert int(dataset["timeouts"].sum()) == stats["timeouts"]
    assert float(dataset["rewards"].max()) == stats["rewards"]["max"]
    assert float(dataset["rewards"].mean()) == pytest.approx(stats["rewards"]["mean"])
    # Lineworld's successors are one cell along the action's sign, held at cell 0.
    moved = np.where(dataset["actions"] >= 0, 1.0, -1.0)
    np.testing.assert_array_equal(
        dataset["next_observations"], np.maximum(dataset["observations"] + moved, 0.0)
    )


def test_the_gridworld_dataset_is_made_with_the_seed_asked_for():
    first = peerrl.load_dataset("gridworld", seed=1)
    check_layout(first, obs_dim=2, act_dim=2)
    np.testing.assert_array_equal(first["actions"], peerrl.load_dataset("gridworld", seed=1)["actions"])
    assert not np.array_equal(first["actions"], peerrl.load_dataset("gridworld")["actions"])


def test_a_d4rl_file_reads_as_h5py_reads_it(hopper_random):
    dataset = peerrl.load_dataset(hopper_random)
    check_layout(dataset, obs_dim=11, act_dim=3)
    with h5py.File(hopper_random, "r") as file:
        for key in D4RL_KEYS:
            np.testing.assert_array_equal(dataset[key], file[key][:], err_msg=key)
    assert peerrl.load_dataset(str(hopper_random))["rewards"].tobytes() == dataset["rewards"].tobytes()


def write_minari(directory, episodes):
    """A Minari dataset directory with one `episode_<i>` group per (observations, actions,
    rewards, terminations, truncations)."""
    (directory / "data").mkdir(parents=True)
    with h5py.File(directory / "data" / "main_data.hdf5", "w") as file:
        for i, (observations, actions, rewards, terminations, truncations) in enumerate(episodes):
            group = file.create_group(f"episode_{i}")
            group.attrs["id"] = i
            group.attrs["total_steps"] = len(actions)
            group["observations"] = np.asarray(observations, dtype=np.float32)
            group["actions"] = np.asarray(actions, dtype=np.float32)
            group["rewards"] = np.asarray(rewards, dtype=np.float64)
            group["terminations"] = np.asarray(terminations, dtype=bool)
            group["truncations"] = np.asarray(truncations, dtype=bool)


def test_a_minari_dataset_gives_each_steps_successor_and_where_its_episodes_end(tmp_path):
    write_minari(
        tmp_path / "toy",
        [
            ([[0.0, 1.0], [1.0, 1.5], [2.0, 2.5]], [[0.5], [-0.5]], [1.0, 2.0], [False, True], [False, False]),
            ([[5.0, 5.0], [6.0, 6.5]], [[0.25]], [3.0], [False], [True]),
        ],
    )
    dataset = peerrl.load_dataset(tmp_path / "toy")
    check_layout(dataset, obs_dim=2, act_dim=1)
    np.testing.assert_array_equal(dataset["observations"], [[0, 1], [1, 1.5], [5, 5]])
    np.testing.assert_array_equal(dataset["next_observations"], [[1, 1.5], [2, 2.5], [6, 6.5]])
    np.testing.assert_array_equal(dataset["actions"], [[0.5], [-0.5], [0.25]])
    np.testing.assert_array_equal(dataset["rewards"], [1, 2, 3])
    np.testing.assert_array_equal(dataset["terminals"], [False, True, False])
    np.testing.assert_array_equal(dataset["timeouts"], [False, False, True])


def test_a_dataset_that_is_neither_a_file_nor_built_in_is_refused_naming_the_nearest(tmp_path):
    with pytest.raises(peerrl.PeerrlError, match="lineworld-hard"):
        peerrl.load_dataset("lineworld-hrad")
    with pytest.raises(peerrl.PeerrlError, match="missing.hdf5"):
        peerrl.load_dataset(tmp_path / "missing.hdf5")
    with pytest.raises(ValueError, match="episode"):
        peerrl.load_dataset("lineworld-hard", episode_ends="sometimes")
