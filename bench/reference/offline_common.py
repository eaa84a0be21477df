"""What the PyTorch reference trainers share (td3_bc_train.py, pic_td3_train.py, epic_train.py):
reading a D4RL-layout HDF5 file, standardising its states, the peer candidate sets of PIC from
SciPy's cKDTree, evaluation in Gymnasium, one CSV row per evaluation, and a checkpoint from which
a stopped run goes on exactly as if it had not stopped.

The peer search follows the paper's Eq. 7, not peerrl: for each dataset state s, the K nearest
dataset states other than s itself, in raw (unstandardised) state space, s excluded by its row
index so that an exact duplicate of s at distance 0 still counts as a peer.
"""

import csv
import os
import sys
import time
from collections import deque

import gymnasium as gym
import h5py
import numpy as np
import torch
from torch import nn
from scipy.spatial import cKDTree

# D4RL's reference returns (random, expert) per environment family.
REFERENCE_RETURNS = {
    "hopper": (-20.272305, 3234.3),
    "halfcheetah": (-280.178953, 12135.0),
    "walker2d": (1.629008, 4592.3),
}

# The standardisation's floor on a state dimension's standard deviation (TD3+BC's 1e-3).
STD_EPS = 1e-3


def load(path):
    """The dataset as float32 tensors with standardised states, and the raw states for peers."""
    with h5py.File(path, "r") as f:
        data = {key: np.asarray(f[key]) for key in ("observations", "actions", "rewards", "next_observations", "terminals")}
    mean = data["observations"].mean(axis=0)
    std = data["observations"].std(axis=0) + STD_EPS
    tensors = {
        "obs": torch.from_numpy(((data["observations"] - mean) / std).astype(np.float32)),
        "act": torch.from_numpy(data["actions"].astype(np.float32)),
        "rew": torch.from_numpy(data["rewards"].astype(np.float32)),
        "next_obs": torch.from_numpy(((data["next_observations"] - mean) / std).astype(np.float32)),
        "done": torch.from_numpy(data["terminals"].astype(np.float32)),
    }
    return tensors, data["observations"], mean.astype(np.float32), std.astype(np.float32)


def peer_candidates(raw_states, k):
    """Row indices [n, K + 1]: each state's own row, then its K nearest other rows (Eq. 7)."""
    started = time.perf_counter()
    tree = cKDTree(raw_states)
    _, neighbours = tree.query(raw_states, k=k + 1, workers=-1)
    rows = np.arange(len(raw_states))
    own = neighbours == rows[:, None]
    # Drop the state's own row where the query returned it; where it did not (k + 1 duplicates
    # at distance 0), drop the farthest of the k + 1 instead.
    drop = np.where(own.any(axis=1), own.argmax(axis=1), k)
    keep = np.ones_like(neighbours, dtype=bool)
    keep[rows, drop] = False
    peers = neighbours[keep].reshape(len(raw_states), k)
    print(f"peer search: {len(raw_states)} states, K = {k}, {time.perf_counter() - started:.1f} s", file=sys.stderr)
    return torch.from_numpy(np.concatenate([rows[:, None], peers], axis=1).astype(np.int64))


def select_a_star(data, rows, obs, candidates, q_min):
    """a* = argmax over the batch states' candidate actions of q_min(s, a), without gradient;
    with a*'s peer share and the batch mean of q_min(s, a*), both as the choice saw them."""
    with torch.no_grad():
        cand_rows = candidates[rows]  # [B, C]
        cand_actions = data["act"][cand_rows]  # [B, C, A]
        b, c, a = cand_actions.shape
        tiled = obs[:, None, :].expand(b, c, obs.shape[1]).reshape(b * c, -1)
        scores = q_min(tiled, cand_actions.reshape(b * c, a)).reshape(b, c)
        best = scores.argmax(dim=1)
        a_star = cand_actions[torch.arange(b), best]
        peer_share = (best > 0).float().mean().item()
        q_a_star = scores.max(dim=1).values.mean().item()
    return a_star, peer_share, q_a_star


def evaluate(act, env_name, mean, std, episodes, seed):
    """Mean return of the deterministic policy `act` (standardised state → action) in Gymnasium."""
    env = gym.make(env_name)
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        total, finished = 0.0, False
        while not finished:
            with torch.no_grad():
                state = torch.from_numpy(((obs - mean) / std).astype(np.float32))[None]
                action = act(state)[0].numpy()
            obs, reward, terminated, truncated, _ = env.step(action)
            total += reward
            finished = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


def normalised_score(env_name, mean_return):
    family = env_name.split("-")[0].lower()
    random_return, expert_return = REFERENCE_RETURNS.get(family, (None, None))
    if random_return is None:
        return float("nan")
    return 100 * (mean_return - random_return) / (expert_return - random_return)


class EvalLog:
    """One CSV row per evaluation (step, return, normalised score, then the trainer's columns),
    echoed to stdout."""

    def __init__(self, path, extra_columns, rows=()):
        """Starts the file anew, with `rows` (a resumed run's rows so far) under the header."""
        self.file = open(path, "w", newline="") if path else None
        self.columns = ["step", "mean_return", "normalized_score", *extra_columns]
        self.rows = list(rows)
        if self.file:
            self.writer = csv.writer(self.file)
            self.writer.writerow(self.columns)
            self.writer.writerows(self.rows)
            self.file.flush()

    def write(self, step, mean_return, score, **extra):
        row = [step, mean_return, score, *(extra[c] for c in self.columns[3:])]
        self.rows.append(row)
        if self.file:
            self.writer.writerow(row)
            self.file.flush()
        print(", ".join(f"{c} {v:.4g}" if isinstance(v, float) else f"{c} {v}" for c, v in zip(self.columns, row)), flush=True)


def add_run_arguments(parser):
    """The dataset, the environment and the schedule of training and evaluation."""
    parser.add_argument("dataset")
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--eval-every", type=int, default=5000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)


def add_common_arguments(parser):
    """add_run_arguments's, then the settings PIC-TD3 and EPIC share (Table 4)."""
    add_run_arguments(parser)
    parser.add_argument("--csv", help="write one row per evaluation to this file")
    parser.add_argument("--k", type=int, default=10, help="peer states per state")
    parser.add_argument("--delta", type=float, default=1.0, help="PIC strength")
    parser.add_argument("--alpha", type=float, default=2.5, help="the alpha of beta = alpha / mean|Q|")
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--discount", type=float, default=0.99)
    parser.add_argument("--tau", type=float, default=5e-3)
    parser.add_argument(
        "--log-window",
        type=int,
        default=1000,
        help="steps each logged metric is averaged over (peerrl's log_every, so both average the same steps)",
    )
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--checkpoint",
        help="keep the whole training state in this file, and go on from it if it exists",
    )
    parser.add_argument("--checkpoint-every", type=int, default=1000)


def agent_state(agent):
    """Every network, optimiser and free tensor (a temperature) the agent holds, by name."""
    state = {}
    for name, value in vars(agent).items():
        if isinstance(value, (nn.Module, torch.optim.Optimizer)):
            state[name] = value.state_dict()
        elif isinstance(value, torch.Tensor):
            state[name] = value.detach().clone()
    return state


def load_agent_state(agent, state):
    for name, value in state.items():
        held = getattr(agent, name)
        if isinstance(held, torch.Tensor):
            with torch.no_grad():
                held.copy_(value)
        else:
            held.load_state_dict(value)


def save_checkpoint(path, step, agent, generator, window, log):
    """Written beside the file and renamed over it, so a stop mid-write keeps the last one."""
    state = {
        "step": step,
        "agent": agent_state(agent),
        "generator": generator.get_state(),
        "torch_rng": torch.get_rng_state(),
        "window": {name: list(values) for name, values in window.items()},
        "rows": log.rows,
    }
    torch.save(state, path + ".tmp")
    os.replace(path + ".tmp", path)


def train(args, make_agent, columns):
    """Seeds, reads the data, searches the peers, then runs make_agent(obs_dim, act_dim)'s
    `update(step, data, candidates, rows, generator)` (a dict of `columns`) for args.steps steps,
    evaluating its `act` every args.eval_every steps. With args.checkpoint, the state is kept there
    every args.checkpoint_every steps, and a run that finds the file goes on from its step."""
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    generator = torch.Generator().manual_seed(args.seed)
    data, raw_states, mean, std = load(args.dataset)
    candidates = peer_candidates(raw_states, args.k)
    agent = make_agent(data["obs"].shape[1], data["act"].shape[1])
    window = {c: deque(maxlen=args.log_window) for c in columns}
    first_step, rows_so_far = 1, []
    if args.checkpoint and os.path.exists(args.checkpoint):
        state = torch.load(args.checkpoint, weights_only=False)
        load_agent_state(agent, state["agent"])
        generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        for name, values in state["window"].items():
            window[name].extend(values)
        first_step, rows_so_far = state["step"] + 1, state["rows"]
        print(f"resumed from {args.checkpoint} at step {state['step']}", file=sys.stderr)
    log = EvalLog(args.csv, columns, rows_so_far)
    transitions = data["obs"].shape[0]
    for step in range(first_step, args.steps + 1):
        rows = torch.randint(0, transitions, (args.batch_size,), generator=generator)
        for name, value in agent.update(step, data, candidates, rows, generator).items():
            window[name].append(value)
        if step % args.eval_every == 0 or step == args.steps:
            mean_return = evaluate(agent.act, args.env, mean, std, args.eval_episodes, args.seed + step)
            extra = {c: sum(v) / len(v) if v else float("nan") for c, v in window.items()}
            log.write(step, mean_return, normalised_score(args.env, mean_return), **extra)
        if args.checkpoint and (step % args.checkpoint_every == 0 or step == args.steps):
            save_checkpoint(args.checkpoint, step, agent, generator, window, log)
