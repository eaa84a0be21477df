#!/usr/bin/env python3
"""Write the HDF5 dataset files that peerrl's reader tests read, and describe files peerrl wrote.

The tests in crates/peerrl/tests/datasets_h5py.rs run this script with the project's
.venv python (h5py and numpy; see scripts/setup.sh); nothing it writes is committed.

    make_h5_fixtures.py write OUT_DIR
        Writes the files below into OUT_DIR and OUT_DIR/expected.json, which holds, for every
        valid file, the transitions a reader must produce (computed here with numpy, following
        D4RL's qlearning_dataset and Minari's episode layout) and, for every malformed file,
        the key at fault.

    make_h5_fixtures.py dump FILE
        Prints a JSON description of FILE as h5py reads it: every dataset's dtype, shape,
        chunking, compression and values (float64 ones also as bit patterns), and every
        attribute.

Files (gzip-chunked wherever the real tools chunk; h5py's defaults otherwise):

d4rl_next_obs.hdf5      D4RL layout with next_observations: float32 arrays, float64 rewards,
                        bool terminals/timeouts, gzip + shuffle in 16-row chunks (the last one
                        partial), infos/qpos, infos/qvel, and D4RL's metadata datasets
                        (metadata/algorithm, metadata/iteration, metadata/policy/...).
d4rl_no_next_obs.hdf5   D4RL layout without next_observations: float64 observations,
                        float32 [N, 1] rewards, float32 terminals, bool timeouts, gzip chunked;
                        episodes ending in a terminal, a timeout, both, a one-step timeout
                        episode, and an unfinished last episode.
d4rl_no_timeouts.hdf5   Without next_observations and timeouts, uint8 terminals, contiguous.
d4rl_next_obs_no_timeouts.hdf5
                        With next_observations but no timeouts: one-step episodes among
                        longer ones, some ending in a terminal; episodes end where
                        next_observations[t] is not observations[t + 1].
minari_flat/            A Minari dataset directory: data/main_data.hdf5 (12 episode groups,
                        created with track_order as Minari does, chunked, with infos groups)
                        and data/metadata.json (Minari >= 0.5).
minari_dict.hdf5        A Minari file with dict observations (observation, achieved_goal,
                        desired_goal) and the older metadata form: attributes of the root.
d4rl_antmaze_umaze.hdf5 D4RL's antmaze-v2 layout: float32 29-value observations (qpos, qvel),
                        8 actions, sparse rewards, bool terminals (at the goal) and timeouts,
                        infos/goal, infos/qpos, infos/qvel; no next_observations.
d4rl_pen_human.hdf5     D4RL's hand_dapg v1 layout for pen: float32 45-value observations,
                        24 actions, rewards, bool terminals and timeouts, infos/qpos,
                        infos/qvel and infos/desired_orien.
minari_antmaze/         Minari's D4RL/antmaze/umaze-v1 layout: dict observations of its sizes
                        (achieved_goal 2, observation 27, desired_goal 2), metadata.json naming
                        AntMaze_UMaze-v4.
minari_pen/             Minari's D4RL/pen/human-v2 layout: flat 45-value observations,
                        metadata.json naming AdroitHandPen-v1.
bad_*.hdf5              Malformed files, one fault each.
huge_infos.hdf5         Valid transitions, but an infos/goal that declares 10^9 values a row
                        and stores none.
"""

import json
import sys
from pathlib import Path

import h5py
import numpy as np

CHUNK_ROWS = 16


def gzip_chunked(group, name, data, shuffle=True):
    group.create_dataset(
        name,
        data=data,
        chunks=(min(CHUNK_ROWS, data.shape[0]),) + data.shape[1:],
        compression="gzip",
        compression_opts=4,
        shuffle=shuffle,
    )


def episode_flags(episodes):
    """Terminal and timeout flags per row for episodes given as (length, end)."""
    terminals, timeouts = [], []
    for length, end in episodes:
        terminal = [False] * length
        timeout = [False] * length
        terminal[-1] = end in ("terminal", "both")
        timeout[-1] = end in ("timeout", "both")
        terminals += terminal
        timeouts += timeout
    return np.array(terminals), np.array(timeouts)


def qlearning(observations, actions, rewards, terminals, timeouts):
    """D4RL's qlearning_dataset (terminate_on_end=False), plus peerrl's boundary flag.

    For i in 0..N-1: skip i when timeouts[i]; otherwise emit (obs[i], act[i], r[i], obs[i+1],
    terminals[i]). The row before a skipped timeout row is flagged as a timeout (unless it is
    terminal), so episodes stay delimited.
    """
    n = len(rewards)
    keep = np.array([i for i in range(n - 1) if not timeouts[i]], dtype=np.int64)
    boundary = np.array([bool(timeouts[i + 1]) and not terminals[i] for i in keep])
    return {
        "observations": observations[keep],
        "actions": actions[keep],
        "rewards": rewards[keep],
        "next_observations": observations[keep + 1],
        "terminals": terminals[keep].astype(bool),
        "timeouts": boundary,
    }


def episode_returns(rewards, terminals, timeouts):
    returns, current, open_episode = [], 0.0, False
    for reward, terminal, timeout in zip(rewards, terminals, timeouts):
        current += float(reward)
        open_episode = True
        if terminal or timeout:
            returns.append(current)
            current, open_episode = 0.0, False
    if open_episode:
        returns.append(current)
    return returns


def expected_entry(transitions, env_name, **extra):
    """The JSON form of the transitions a reader must produce (float32 values, flattened)."""
    rewards = np.asarray(transitions["rewards"], dtype=np.float32).reshape(-1)
    terminals = np.asarray(transitions["terminals"], dtype=bool).reshape(-1)
    timeouts = np.asarray(transitions["timeouts"], dtype=bool).reshape(-1)
    observations = np.asarray(transitions["observations"], dtype=np.float32)
    actions = np.asarray(transitions["actions"], dtype=np.float32)
    returns = np.array(episode_returns(rewards, terminals, timeouts))
    lengths = np.diff(np.concatenate([[-1], np.flatnonzero(terminals | timeouts)]))
    if len(lengths) < len(returns):
        lengths = np.append(lengths, len(rewards) - lengths.sum())
    entry = {
        "obs_dim": observations.shape[1],
        "act_dim": actions.shape[1],
        "observations": observations.reshape(-1).tolist(),
        "actions": actions.reshape(-1).tolist(),
        "rewards": rewards.tolist(),
        "next_observations": np.asarray(transitions["next_observations"], dtype=np.float32)
        .reshape(-1)
        .tolist(),
        "terminals": terminals.tolist(),
        "timeouts": timeouts.tolist(),
        "env_name": env_name,
        "stats": {
            "episodes": len(returns),
            "terminals": int(terminals.sum()),
            "timeouts": int(timeouts.sum()),
            "return_mean": float(returns.mean()),
            "return_std": float(returns.std()),
            "return_min": float(returns.min()),
            "return_max": float(returns.max()),
            "length_mean": float(lengths.mean()),
            "reward_min": float(rewards.min()),
            "reward_max": float(rewards.max()),
            "reward_mean": float(rewards.astype(np.float64).mean()),
            "action_min": float(actions.min()),
            "action_max": float(actions.max()),
        },
    }
    entry.update(extra)
    return entry


def float64_bits(values):
    """IEEE-754 bit patterns of float64 values: exact in JSON, whatever the parser's rounding."""
    return np.ascontiguousarray(values, dtype=np.float64).view(np.uint64).reshape(-1).tolist()


def random_actions(rng, rows, columns):
    actions = rng.uniform(-1.0, 1.0, size=(rows, columns)).astype(np.float32)
    actions[0, 0], actions[1, -1] = 1.0, -1.0
    return actions


def write_d4rl_next_obs(path, rng):
    episodes = [(7, "terminal"), (10, "timeout"), (5, "both"), (9, "terminal"), (8, "open")]
    terminals, timeouts = episode_flags(episodes)
    n = len(terminals)
    observations = rng.normal(0.0, 5.0, size=(n, 3)).astype(np.float32)
    next_observations = rng.normal(0.0, 5.0, size=(n, 3)).astype(np.float32)
    actions = random_actions(rng, n, 2)
    rewards = rng.normal(1.0, 2.0, size=n).astype(np.float64)
    qpos = rng.normal(size=(n, 4))
    qvel = rng.normal(size=(n, 3))
    with h5py.File(path, "w") as f:
        gzip_chunked(f, "observations", observations)
        gzip_chunked(f, "actions", actions)
        gzip_chunked(f, "rewards", rewards)
        gzip_chunked(f, "next_observations", next_observations)
        gzip_chunked(f, "terminals", terminals, shuffle=False)
        gzip_chunked(f, "timeouts", timeouts, shuffle=False)
        gzip_chunked(f, "infos/qpos", qpos)
        gzip_chunked(f, "infos/qvel", qvel)
        f["metadata/algorithm"] = np.bytes_("SAC")
        f["metadata/iteration"] = np.array([250], dtype=np.int32)[0]
        f["metadata/policy/nonlinearity"] = np.bytes_("relu")
        f["metadata/policy/output_distribution"] = np.bytes_("tanh_gaussian")
        f["metadata/policy/fc0/weight"] = rng.normal(size=(4, 3)).astype(np.float32)
        f["metadata"].attrs["env_name"] = "hopper-fixture-v0"
    transitions = {
        "observations": observations,
        "actions": actions,
        "rewards": rewards,
        "next_observations": next_observations,
        "terminals": terminals,
        "timeouts": timeouts,
    }
    metadata = {
        "algorithm": "SAC",
        "iteration": "250",
        "policy/nonlinearity": "relu",
        "policy/output_distribution": "tanh_gaussian",
    }
    states = {"nq": 4, "nv": 3, "qpos_bits": float64_bits(qpos), "qvel_bits": float64_bits(qvel)}
    return expected_entry(transitions, "hopper-fixture-v0", metadata=metadata, states=states)


def write_d4rl_no_next_obs(path, rng):
    episodes = [
        (6, "terminal"),
        (9, "timeout"),
        (1, "timeout"),
        (4, "both"),
        (8, "terminal"),
        (12, "timeout"),
        (5, "open"),
    ]
    terminals, timeouts = episode_flags(episodes)
    n = len(terminals)
    observations = rng.normal(0.0, 3.0, size=(n, 4)).astype(np.float64)
    actions = random_actions(rng, n, 3)
    rewards = rng.normal(0.0, 1.0, size=(n, 1)).astype(np.float32)
    with h5py.File(path, "w") as f:
        gzip_chunked(f, "observations", observations)
        gzip_chunked(f, "actions", actions)
        gzip_chunked(f, "rewards", rewards)
        gzip_chunked(f, "terminals", terminals.astype(np.float32), shuffle=False)
        gzip_chunked(f, "timeouts", timeouts, shuffle=False)
    transitions = qlearning(observations, actions, rewards.reshape(-1), terminals, timeouts)
    return expected_entry(transitions, None, file_rows=n)


def write_d4rl_no_timeouts(path, rng):
    terminals = np.zeros(20, dtype=np.uint8)
    terminals[[4, 11, 19]] = 1
    observations = rng.normal(size=(20, 2)).astype(np.float32)
    actions = random_actions(rng, 20, 1)
    rewards = rng.normal(size=20).astype(np.float32)
    with h5py.File(path, "w") as f:
        f.create_dataset("observations", data=observations)
        f.create_dataset("actions", data=actions)
        f.create_dataset("rewards", data=rewards)
        f.create_dataset("terminals", data=terminals)
    no_timeouts = np.zeros(20, dtype=bool)
    transitions = qlearning(observations, actions, rewards, terminals.astype(bool), no_timeouts)
    return expected_entry(transitions, None)


def write_d4rl_next_obs_no_timeouts(path, rng):
    episodes = [(1, False), (1, False), (3, True), (1, False), (4, False), (1, True), (2, False)]
    observations, next_observations, terminals = [], [], []
    for length, terminal in episodes:
        states = rng.normal(size=(length + 1, 2)).astype(np.float32)
        observations.append(states[:-1])
        next_observations.append(states[1:])
        flags = np.zeros(length, dtype=bool)
        flags[-1] = terminal
        terminals.append(flags)
    observations = np.concatenate(observations)
    next_observations = np.concatenate(next_observations)
    terminals = np.concatenate(terminals)
    n = len(terminals)
    actions = random_actions(rng, n, 1)
    rewards = rng.normal(size=n).astype(np.float32)
    with h5py.File(path, "w") as f:
        f.create_dataset("observations", data=observations)
        f.create_dataset("next_observations", data=next_observations)
        f.create_dataset("actions", data=actions)
        f.create_dataset("rewards", data=rewards)
        f.create_dataset("terminals", data=terminals)
    leaves = np.append(np.any(next_observations[:-1] != observations[1:], axis=1), False)
    timeouts = leaves & ~terminals
    transitions = {
        "observations": observations,
        "actions": actions,
        "rewards": rewards,
        "next_observations": next_observations,
        "terminals": terminals,
        "timeouts": timeouts,
    }
    return expected_entry(transitions, None, inferred_episode_ends=int(timeouts.sum()))


def minari_episode(group, episode_id, observations, actions, rewards, terminations, truncations):
    """One episode group as Minari's HDF5 storage writes it (chunks=True, maxshape None)."""
    episode = group.create_group(f"episode_{episode_id}")
    episode.attrs["id"] = episode_id
    episode.attrs["total_steps"] = len(rewards)
    if episode_id % 2 == 0:
        episode.attrs["seed"] = 100 + episode_id

    def leaf(parent, name, data):
        parent.create_dataset(
            name, data=data, chunks=True, maxshape=(None,) + data.shape[1:]
        )

    if isinstance(observations, dict):
        obs_group = episode.create_group("observations")
        for name, data in observations.items():
            leaf(obs_group, name, data)
    else:
        leaf(episode, "observations", observations)
    leaf(episode, "actions", actions)
    leaf(episode, "rewards", rewards)
    leaf(episode, "terminations", terminations)
    leaf(episode, "truncations", truncations)
    infos = episode.create_group("infos")
    leaf(infos, "success", np.zeros(len(rewards) + 1, dtype=bool))


def minari_transitions(episodes, flatten):
    rows = {k: [] for k in ["observations", "actions", "rewards", "next_observations"]}
    rows["terminals"], rows["timeouts"] = [], []
    for observations, actions, rewards, terminations, truncations in episodes:
        flat = flatten(observations)
        steps = len(rewards)
        for t in range(steps):
            rows["observations"].append(flat[t])
            rows["actions"].append(actions[t])
            rows["rewards"].append(rewards[t])
            rows["next_observations"].append(flat[t + 1])
            terminal = bool(terminations[t])
            rows["terminals"].append(terminal)
            rows["timeouts"].append(not terminal and (bool(truncations[t]) or t == steps - 1))
    return {k: np.array(v) for k, v in rows.items()}


def make_minari_episodes(rng, count, observation):
    episodes = []
    for episode_id in range(count):
        steps = int(rng.integers(3, 10))
        terminations = np.zeros(steps, dtype=bool)
        truncations = np.zeros(steps, dtype=bool)
        if episode_id % 3 == 0:
            terminations[-1] = True
        elif episode_id % 3 == 1:
            truncations[-1] = True
        # episode_id % 3 == 2: neither flag, as a collector stopped mid-episode leaves it.
        episodes.append(
            (
                observation(steps + 1),
                random_actions(rng, steps, 2),
                rng.normal(size=steps).astype(np.float64),
                terminations,
                truncations,
            )
        )
    return episodes


def write_minari_flat(directory, rng):
    data = directory / "data"
    data.mkdir(parents=True, exist_ok=True)
    episodes = make_minari_episodes(
        rng, 12, lambda rows: rng.normal(size=(rows, 4)).astype(np.float64)
    )
    with h5py.File(data / "main_data.hdf5", "w", track_order=True) as f:
        for episode_id, episode in enumerate(episodes):
            minari_episode(f, episode_id, *episode)
    env_spec = {"id": "Hopper-v5", "entry_point": "gymnasium.envs.mujoco.hopper_v5:HopperEnv"}
    metadata = {
        "dataset_id": "fixture/flat-v0",
        "env_spec": json.dumps(env_spec),
        "total_episodes": len(episodes),
        "total_steps": int(sum(len(e[2]) for e in episodes)),
        "data_format": "hdf5",
    }
    (data / "metadata.json").write_text(json.dumps(metadata))
    transitions = minari_transitions(episodes, lambda obs: obs)
    return expected_entry(
        transitions,
        "Hopper-v5",
        dataset_id="fixture/flat-v0",
        total_steps=metadata["total_steps"],
    )


def write_minari_dict(path, rng):
    def observation(rows):
        return {
            "observation": rng.normal(size=(rows, 3)).astype(np.float64),
            "achieved_goal": rng.normal(size=(rows, 2)).astype(np.float64),
            "desired_goal": rng.normal(size=(rows, 2)).astype(np.float64),
        }

    episodes = make_minari_episodes(rng, 3, observation)
    with h5py.File(path, "w") as f:
        for episode_id, episode in enumerate(episodes):
            minari_episode(f, episode_id, *episode)
        f.attrs["dataset_id"] = "fixture/dict-v0"
        f.attrs["env_spec"] = json.dumps({"id": "AntMaze_UMaze-v4"})
        f.attrs["total_episodes"] = len(episodes)

    def flatten(obs):
        return np.concatenate(
            [obs["achieved_goal"], obs["observation"], obs["desired_goal"]], axis=1
        )

    transitions = minari_transitions(episodes, flatten)
    return expected_entry(transitions, "AntMaze_UMaze-v4", dataset_id="fixture/dict-v0")


def write_d4rl_task(path, rng, obs_dim, act_dim, infos, episodes, sparse):
    """A D4RL file of one task's sizes, without next_observations, as D4RL's generators write
    AntMaze and Adroit datasets (every array float32 but the flags)."""
    terminals, timeouts = episode_flags(episodes)
    n = len(terminals)
    observations = rng.normal(size=(n, obs_dim)).astype(np.float32)
    actions = random_actions(rng, n, act_dim)
    if sparse:
        rewards = terminals.astype(np.float32)
    else:
        rewards = rng.normal(size=n).astype(np.float32)
    with h5py.File(path, "w") as f:
        gzip_chunked(f, "observations", observations)
        gzip_chunked(f, "actions", actions)
        gzip_chunked(f, "rewards", rewards)
        gzip_chunked(f, "terminals", terminals, shuffle=False)
        gzip_chunked(f, "timeouts", timeouts, shuffle=False)
        for key, columns in infos.items():
            gzip_chunked(f, f"infos/{key}", rng.normal(size=(n, columns)).astype(np.float32))
    transitions = qlearning(observations, actions, rewards, terminals, timeouts)
    return expected_entry(transitions, None, file_rows=n)


def write_minari_task(directory, rng, env_id, dataset_id, observation, act_dim):
    data = directory / "data"
    data.mkdir(parents=True, exist_ok=True)
    episodes = make_minari_episodes(rng, 4, observation)
    episodes = [(o, random_actions(rng, len(r), act_dim), r, te, tr) for o, _, r, te, tr in episodes]
    with h5py.File(data / "main_data.hdf5", "w", track_order=True) as f:
        for episode_id, episode in enumerate(episodes):
            minari_episode(f, episode_id, *episode)
    env_spec = {"id": env_id, "max_episode_steps": 700}
    metadata = {"dataset_id": dataset_id, "env_spec": json.dumps(env_spec), "total_episodes": 4}
    (data / "metadata.json").write_text(json.dumps(metadata))

    def flatten(obs):
        if isinstance(obs, dict):
            return np.concatenate(
                [obs["achieved_goal"], obs["observation"], obs["desired_goal"]], axis=1
            )
        return obs

    return expected_entry(minari_transitions(episodes, flatten), env_id, dataset_id=dataset_id)


def write_plain_d4rl(path, n=8, skip=(), replace=None):
    """A small valid D4RL file, minus the keys in `skip`, with `replace` overriding arrays."""
    rng = np.random.default_rng(7)
    arrays = {
        "observations": rng.normal(size=(n, 2)).astype(np.float32),
        "actions": rng.uniform(-0.5, 0.5, size=(n, 1)).astype(np.float32),
        "rewards": rng.normal(size=n).astype(np.float32),
        "next_observations": rng.normal(size=(n, 2)).astype(np.float32),
        "terminals": np.arange(n) == n - 1,
        "timeouts": np.zeros(n, dtype=bool),
    }
    arrays.update(replace or {})
    with h5py.File(path, "w") as f:
        for key, data in arrays.items():
            if key not in skip:
                gzip_chunked(f, key, data, shuffle=False)


def write_malformed(out):
    """Each malformed file and what the reader must report: the key and a message fragment."""
    observations_with_nan = np.zeros((8, 2), dtype=np.float32)
    observations_with_nan[3, 1] = np.nan
    actions_out_of_bounds = np.zeros((8, 1), dtype=np.float32)
    actions_out_of_bounds[5, 0] = 1.5
    rewards_with_inf = np.zeros(8, dtype=np.float32)
    rewards_with_inf[2] = np.inf
    write_plain_d4rl(out / "bad_missing_terminals.hdf5", skip={"terminals"})
    write_plain_d4rl(
        out / "bad_int_rewards.hdf5", replace={"rewards": np.arange(8, dtype=np.int64)}
    )
    write_plain_d4rl(
        out / "bad_short_actions.hdf5", replace={"actions": np.zeros((7, 1), np.float32)}
    )
    write_plain_d4rl(out / "bad_nan_observations.hdf5", replace={"observations": observations_with_nan})
    write_plain_d4rl(
        out / "bad_action_bounds.hdf5", replace={"actions": actions_out_of_bounds}
    )
    write_plain_d4rl(out / "bad_inf_rewards.hdf5", replace={"rewards": rewards_with_inf})
    with h5py.File(out / "bad_empty.hdf5", "w") as f:
        # Zero rows cannot be chunked; D4RL's own files are contiguous too.
        f.create_dataset("observations", data=np.zeros((0, 2), np.float32))
        f.create_dataset("actions", data=np.zeros((0, 1), np.float32))
        f.create_dataset("rewards", data=np.zeros(0, np.float32))
        f.create_dataset("terminals", data=np.zeros(0, bool))
        f.create_dataset("timeouts", data=np.zeros(0, bool))
    with h5py.File(out / "bad_minari_short_observations.hdf5", "w") as f:
        minari_episode(
            f,
            0,
            np.zeros((5, 2)),
            np.zeros((4, 1), np.float32),
            np.zeros(4),
            np.zeros(4, bool),
            np.ones(4, bool),
        )
        minari_episode(
            f,
            1,
            np.zeros((4, 2)),
            np.zeros((4, 1), np.float32),
            np.zeros(4),
            np.zeros(4, bool),
            np.ones(4, bool),
        )
    with h5py.File(out / "bad_minari_int_actions.hdf5", "w") as f:
        minari_episode(
            f,
            0,
            np.zeros((3, 2)),
            np.zeros((2, 1), np.int32),
            np.zeros(2),
            np.zeros(2, bool),
            np.ones(2, bool),
        )
    with h5py.File(out / "bad_layout.hdf5", "w") as f:
        f.create_dataset("states", data=np.zeros((3, 2)))
    return {
        "bad_missing_terminals.hdf5": {"key": "terminals", "message": "required key 'terminals' is missing"},
        "bad_int_rewards.hdf5": {"key": "rewards", "message": "expected float32 or float64"},
        "bad_short_actions.hdf5": {
            "key": "actions",
            "message": "key 'actions' has 7 rows, but 'observations' has 8",
        },
        "bad_nan_observations.hdf5": {
            "key": "observations",
            "message": "observations[3][1] is NaN, not a finite number",
        },
        "bad_action_bounds.hdf5": {
            "key": "actions",
            "message": "actions[5][0] is 1.5, outside the action bounds [-1, 1]",
        },
        "bad_inf_rewards.hdf5": {"key": "rewards", "message": "is inf, not a finite number"},
        "bad_empty.hdf5": {"key": None, "message": "holds no transitions"},
        "bad_minari_short_observations.hdf5": {
            "key": "episode_1/observations",
            "message": "key 'episode_1/observations' has 4 rows, expected 5",
        },
        "bad_minari_int_actions.hdf5": {
            "key": "episode_0/actions",
            "message": "key 'episode_0/actions' has datatype",
        },
        "bad_layout.hdf5": {"key": None, "message": "not a dataset this reader knows"},
    }


def write_sparse_huge_infos(path):
    """A valid D4RL file whose infos/goal declares 8 rows of 10^9 values but stores none (an
    unwritten chunked dataset): a few kilobytes that would make a reader allocate 64 GB."""
    write_plain_d4rl(path)
    with h5py.File(path, "a") as f:
        f.create_dataset("infos/qpos", data=np.zeros((8, 2)))
        f.create_dataset("infos/qvel", data=np.zeros((8, 1)))
        f.create_dataset("infos/goal", shape=(8, 10**9), chunks=(1, 4096), dtype="f8")


def write_all(out):
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(2024)
    write_sparse_huge_infos(out / "huge_infos.hdf5")
    expected = {
        "valid": {
            "d4rl_next_obs.hdf5": write_d4rl_next_obs(out / "d4rl_next_obs.hdf5", rng),
            "d4rl_no_next_obs.hdf5": write_d4rl_no_next_obs(out / "d4rl_no_next_obs.hdf5", rng),
            "d4rl_no_timeouts.hdf5": write_d4rl_no_timeouts(out / "d4rl_no_timeouts.hdf5", rng),
            "minari_flat": write_minari_flat(out / "minari_flat", rng),
            "minari_dict.hdf5": write_minari_dict(out / "minari_dict.hdf5", rng),
            "d4rl_antmaze_umaze.hdf5": write_d4rl_task(
                out / "d4rl_antmaze_umaze.hdf5",
                rng,
                29,
                8,
                {"goal": 2, "qpos": 15, "qvel": 14},
                [(30, "terminal"), (40, "timeout"), (12, "terminal"), (20, "open")],
                sparse=True,
            ),
            "d4rl_pen_human.hdf5": write_d4rl_task(
                out / "d4rl_pen_human.hdf5",
                rng,
                45,
                24,
                {"qpos": 30, "qvel": 30, "desired_orien": 4},
                [(20, "timeout"), (25, "timeout"), (18, "timeout")],
                sparse=False,
            ),
            "minari_antmaze": write_minari_task(
                out / "minari_antmaze",
                rng,
                "AntMaze_UMaze-v4",
                "D4RL/antmaze/umaze-v1",
                lambda rows: {
                    "achieved_goal": rng.normal(size=(rows, 2)),
                    "desired_goal": rng.normal(size=(rows, 2)),
                    "observation": rng.normal(size=(rows, 27)),
                },
                8,
            ),
            "minari_pen": write_minari_task(
                out / "minari_pen",
                rng,
                "AdroitHandPen-v1",
                "D4RL/pen/human-v2",
                lambda rows: rng.normal(size=(rows, 45)),
                24,
            ),
            "d4rl_next_obs_no_timeouts.hdf5": write_d4rl_next_obs_no_timeouts(
                out / "d4rl_next_obs_no_timeouts.hdf5", rng
            ),
        },
        "malformed": write_malformed(out),
    }
    (out / "expected.json").write_text(json.dumps(expected))


def describe(node):
    """h5py's view of a group: datasets with dtype, shape, storage and values; attributes."""
    result = {"attrs": {k: to_json(v) for k, v in node.attrs.items()}, "datasets": {}, "groups": {}}
    for name, child in node.items():
        if isinstance(child, h5py.Group):
            result["groups"][name] = describe(child)
        else:
            value = child[()]
            result["datasets"][name] = {
                "dtype": str(child.dtype),
                "shape": list(child.shape),
                "chunks": list(child.chunks) if child.chunks else None,
                "compression": child.compression,
                "value": to_json(value),
            }
            if child.dtype == np.float64:
                result["datasets"][name]["bits"] = float64_bits(value)
    return result


def to_json(value):
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def main():
    if len(sys.argv) == 3 and sys.argv[1] == "write":
        write_all(Path(sys.argv[2]))
    elif len(sys.argv) == 3 and sys.argv[1] == "dump":
        with h5py.File(sys.argv[2], "r") as f:
            print(json.dumps(describe(f)))
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main()
