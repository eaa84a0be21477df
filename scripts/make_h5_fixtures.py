#!/usr/bin/env python3
"""Write the small HDF5 fixtures that the D4RL reader tests in crates/peerrl read.

The files are made with h5py (any 3.x with numpy), the way D4RL's own files were made, so the
tests check that peerrl reads what the Python tools write. Every value is a simple function of
the row index, and the Rust tests recompute the same functions, so the fixtures carry no
hidden data. Re-running the script rewrites both files with the same values.

    python3 -m venv /tmp/h5venv && /tmp/h5venv/bin/pip install h5py numpy
    /tmp/h5venv/bin/python scripts/make_h5_fixtures.py

Files written to crates/peerrl/tests/data/:

d4rl_gzip_chunked.hdf5
    The full D4RL layout, every dataset gzip-compressed in chunks of 16 rows (50 rows, so the
    last chunk is partial), with the shuffle filter on the float arrays:
    observations      float32 [50, 3]  obs[i, j] = 0.5 * (3 i + j)
    actions           float32 [50, 2]  act[i, j] = ((2 i + j) % 21 - 10) / 10
    rewards           float64 [50]     rew[i] = 0.25 i
    next_observations float32 [50, 3]  obs[i, j] + 1000
    terminals         bool    [50]     i % 17 == 16
    timeouts          bool    [50]     i % 10 == 9 and not terminal
    infos/qpos        float64 [50, 2], infos/qvel float64 [50, 2]
    metadata group with attributes algorithm, env_name (strings) and iteration (int).

d4rl_no_next_obs.hdf5
    The older D4RL layout without next_observations, contiguous storage:
    observations      float64 [50, 2]  obs[i] = (0.1 i, -0.1 i)
    actions           float32 [50, 1]  act[i] = (i % 5 - 2) / 2
    rewards           float32 [50, 1]  rew[i] = i
    terminals         uint8   [50]     1 at i = 19
    timeouts          float32 [50]     1.0 at i = 9 and i = 34
"""

from pathlib import Path

import h5py
import numpy as np

ROWS = 50
OUT = Path(__file__).resolve().parent.parent / "crates" / "peerrl" / "tests" / "data"


def gzip_chunked(group, name, data, shuffle):
    chunk_rows = min(16, data.shape[0])
    group.create_dataset(
        name,
        data=data,
        chunks=(chunk_rows,) + data.shape[1:],
        compression="gzip",
        compression_opts=4,
        shuffle=shuffle,
    )


def write_gzip_chunked(path):
    i = np.arange(ROWS)
    observations = (0.5 * np.arange(ROWS * 3)).reshape(ROWS, 3).astype(np.float32)
    actions = ((np.arange(ROWS * 2) % 21 - 10) / 10).reshape(ROWS, 2).astype(np.float32)
    rewards = (0.25 * i).astype(np.float64)
    next_observations = observations + np.float32(1000.0)
    terminals = i % 17 == 16
    timeouts = (i % 10 == 9) & ~terminals
    qpos = np.stack([i * 1.0, i * 2.0], axis=1).astype(np.float64)
    qvel = np.stack([-i * 1.0, -i * 2.0], axis=1).astype(np.float64)

    with h5py.File(path, "w") as f:
        gzip_chunked(f, "observations", observations, shuffle=True)
        gzip_chunked(f, "actions", actions, shuffle=True)
        gzip_chunked(f, "rewards", rewards, shuffle=True)
        gzip_chunked(f, "next_observations", next_observations, shuffle=True)
        gzip_chunked(f, "terminals", terminals, shuffle=False)
        gzip_chunked(f, "timeouts", timeouts, shuffle=False)
        infos = f.create_group("infos")
        gzip_chunked(infos, "qpos", qpos, shuffle=True)
        gzip_chunked(infos, "qvel", qvel, shuffle=True)
        metadata = f.create_group("metadata")
        metadata.attrs["algorithm"] = "fixture"
        metadata.attrs["env_name"] = "fixture-v0"
        metadata.attrs["iteration"] = np.int64(7)


def write_no_next_obs(path):
    i = np.arange(ROWS)
    observations = np.stack([0.1 * i, -0.1 * i], axis=1).astype(np.float64)
    actions = ((i % 5 - 2) / 2).reshape(ROWS, 1).astype(np.float32)
    rewards = i.reshape(ROWS, 1).astype(np.float32)
    terminals = (i == 19).astype(np.uint8)
    timeouts = ((i == 9) | (i == 34)).astype(np.float32)

    with h5py.File(path, "w") as f:
        f.create_dataset("observations", data=observations)
        f.create_dataset("actions", data=actions)
        f.create_dataset("rewards", data=rewards)
        f.create_dataset("terminals", data=terminals)
        f.create_dataset("timeouts", data=timeouts)


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    write_gzip_chunked(OUT / "d4rl_gzip_chunked.hdf5")
    write_no_next_obs(OUT / "d4rl_no_next_obs.hdf5")


if __name__ == "__main__":
    main()
