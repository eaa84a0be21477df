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

import torch

import offline_common as common
from torch_reference import Td3


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    common.add_run_arguments(parser)
    args = parser.parse_args()

    torch.manual_seed(args.seed)
    generator = torch.Generator().manual_seed(args.seed)
    data, _, mean, std = common.load(args.dataset)
    obs_dim, act_dim = data["obs"].shape[1], data["act"].shape[1]
    agent = Td3(pic=False, k=0, obs_dim=obs_dim, act_dim=act_dim)
    transitions = data["obs"].shape[0]
    for step in range(1, args.steps + 1):
        rows = torch.randint(0, transitions, (256,), generator=generator)
        agent.update(data, rows, data["obs"][rows], data["act"][rows], data["rew"][rows],
                     data["next_obs"][rows], data["done"][rows], generator)
        if step % args.eval_every == 0 or step == args.steps:
            mean_return = common.evaluate(agent.actor, args.env, mean, std, args.eval_episodes, args.seed + step)
            score = common.normalised_score(args.env, mean_return)
            print(f"step {step}: return {mean_return:.2f}, normalised score {score:.1f}", flush=True)


if __name__ == "__main__":
    main()
