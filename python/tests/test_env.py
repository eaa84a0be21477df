"""peerrl.make_env: peerrl's Rust environments as Gymnasium environments that pass Gymnasium's
own checker and give the values the command-line tool gives."""

import gymnasium
import h5py
import numpy as np
import peerrl
import pytest
from gymnasium.utils.env_checker import check_env

from conftest import run_peerrl

MUJOCO = "Hopper-v5" in peerrl.env_ids()
needs_mujoco = pytest.mark.skipif(not MUJOCO, reason="the module was built without MuJoCo")


@pytest.mark.parametrize(
    "env_id", ["lineworld", "gridworld", pytest.param("Hopper-v5", marks=needs_mujoco)]
)
def test_the_environments_pass_gymnasiums_checker(env_id):
    env = peerrl.make_env(env_id)
    assert isinstance(env, gymnasium.Env)
    check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (peerrl.Env(env_id).obs_dim,)


def replay(env, dataset, seeds):
    """Replays the dataset's actions in `env`, each episode from its seed, checking every value
    against the dataset's; returns the number of episodes replayed."""
    ends = np.flatnonzero(dataset["terminals"] | dataset["timeouts"])
    starts = np.concatenate([[0], ends[:-1] + 1])
    assert len(seeds) >= len(starts)
    for start, end, seed in zip(starts, ends, seeds):
        observation, info = env.reset(seed=int(seed))
        assert info == {}
        np.testing.assert_array_equal(observation, dataset["observations"][start])
        for row in range(start, end + 1):
            observation, reward, terminated, truncated, _ = env.step(dataset["actions"][row])
            assert observation.dtype == np.float32
            np.testing.assert_array_equal(observation, dataset["next_observations"][row])
            assert reward == float(dataset["rewards"][row])
            assert terminated == dataset["terminals"][row]
            if row < len(dataset["rewards"]) - 1:
                # The collection's last row is closed as a timeout wherever it stops.
                assert (truncated and not terminated) == dataset["timeouts"][row]
    return len(starts)


@pytest.mark.parametrize(
    "env_id, transitions",
    [("gridworld", 600), pytest.param("Hopper-v5", 1000, marks=needs_mujoco)],
)
def test_replaying_a_collected_dataset_gives_every_value_it_holds(
    peerrl_bin, tmp_path, env_id, transitions
):
    path = tmp_path / "random.hdf5"
    run_peerrl(
        peerrl_bin, "datasets", "collect", "--env", env_id, "--kind", "random",
        "--transitions", transitions, "--seed", "3", "--out", path,
    )
    with h5py.File(path, "r") as file:
        dataset = {key: file[key][:] for key in file if isinstance(file[key], h5py.Dataset)}
    episodes = replay(peerrl.make_env(env_id), dataset, peerrl.episode_seeds(3, transitions))
    assert episodes >= 2


def test_a_reset_seed_fixes_the_episode_and_an_unseeded_reset_draws_one():
    env = peerrl.make_env("Hopper-v5" if MUJOCO else "gridworld")
    first, _ = env.reset(seed=7)
    np.testing.assert_array_equal(env.reset(seed=7)[0], first)
    env.reset(seed=11)
    after_eleven = env.reset()[0]
    env.reset(seed=11)
    np.testing.assert_array_equal(env.reset()[0], after_eleven)


def test_bad_actions_and_a_step_before_reset_are_refused():
    env = peerrl.make_env("gridworld")
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(2, dtype=np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="2"):
        env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0], dtype=np.float32))
    with pytest.raises(peerrl.PeerrlError, match="unknown environment"):
        peerrl.make_env("NoSuchEnv-v0")
