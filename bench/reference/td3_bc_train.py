#!/usr/bin/env python3
"""TD3+BC trained in plain PyTorch on a D4RL-layout HDF5 file and evaluated in Gymnasium, as a
reference learning curve for `peerrl train --algo td3-bc` on the same data: the update is
torch_reference.py's (CORL's single-file TD3+BC: α = 2.5, policy delay 2, target noise 0.2
clipped at 0.5, τ = 0.005, γ = 0.99, Adam 3e-4, batch 256), states standardised with the
dataset's mean and std (+1e-3), rewards as stored, not_done = 1 − terminal.

    .venv/bin/python bench/reference/td3_bc_train.py runs/datasets/hopper-medium.hdf5 \
        --env Hopper-v5 --steps 20000 --eval-every 5000 --seed 0

Prints one line per evaluation: step, mean return over the episodes, D4RL-normalised score.
"""

import argparse

import gymnasium as gym
import h5py
import numpy as np
import torch

from torch_reference import Td3

# D4RL's reference returns (random, expert) per environment family.
REFERENCE_RETURNS = {
    "hopper": (-20.272305, 3234.3),
    "halfcheetah": (-280.178953, 12135.0),
    "walker2d": (1.629008, 4592.3),
}


def load(path):
    with h5py.File(path, "r") as f:
        data = {key: np.asarray(f[key]) for key in ("observations", "actions", "rewards", "next_observations", "terminals")}
    mean = data["observations"].mean(axis=0)
    std = data["observations"].std(axis=0) + 1e-3
    tensors = {
        "obs": torch.from_numpy(((data["observations"] - mean) / std).astype(np.float32)),
        "act": torch.from_numpy(data["actions"].astype(np.float32)),
        "rew": torch.from_numpy(data["rewards"].astype(np.float32)),
        "next_obs": torch.from_numpy(((data["next_observations"] - mean) / std).astype(np.float32)),
        "done": torch.from_numpy(data["terminals"].astype(np.float32)),
    }
    return tensors, mean.astype(np.float32), std.astype(np.float32)


def evaluate(agent, env_name, mean, std, episodes, seed):
    env = gym.make(env_name)
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        total, finished = 0.0, False
        while not finished:
            with torch.no_grad():
                state = torch.from_numpy(((obs - mean) / std).astype(np.float32))[None]
                action = agent.actor(state)[0].numpy()
            obs, reward, terminated, truncated, _ = env.step(action)
            total += reward
            finished = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dataset")
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--eval-every", type=int, default=5000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    torch.manual_seed(args.seed)
    generator = torch.Generator().manual_seed(args.seed)
    data, mean, std = load(args.dataset)
    obs_dim, act_dim = data["obs"].shape[1], data["act"].shape[1]
    agent = Td3(pic=False, k=0, obs_dim=obs_dim, act_dim=act_dim)
    family = args.env.split("-")[0].lower()
    random_return, expert_return = REFERENCE_RETURNS.get(family, (None, None))
    transitions = data["obs"].shape[0]
    for step in range(1, args.steps + 1):
        rows = torch.randint(0, transitions, (256,), generator=generator)
        agent.update(data, rows, data["obs"][rows], data["act"][rows], data["rew"][rows],
                     data["next_obs"][rows], data["done"][rows], generator)
        if step % args.eval_every == 0 or step == args.steps:
            mean_return = evaluate(agent, args.env, mean, std, args.eval_episodes, args.seed + step)
            score = (float("nan") if random_return is None
                     else 100 * (mean_return - random_return) / (expert_return - random_return))
            print(f"step {step}: return {mean_return:.2f}, normalised score {score:.1f}", flush=True)


if __name__ == "__main__":
    main()
