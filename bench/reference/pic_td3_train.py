#!/usr/bin/env python3
"""PIC-TD3 in plain PyTorch, written from the paper (Eq. 5–7 and 9, Algorithm 2 of Appendix C,
Table 4), as an independent reference for `peerrl train --algo pic-td3` on the same dataset file.

Per step: sample a batch; on actor steps, pick a* among each state's own action and its K peers'
actions (cKDTree over the raw dataset states, offline_common.py) by the minimum of the two
critics as they are before this step's critic update (the order of Algorithm 2); update both
critics towards TD3's smoothed target; every d = 2 steps update the actor by
−β·Q1(s, π(s)) + δ·‖π(s) − a*‖ with β = α / mean|Q1(s, π(s))| (TD3+BC's normalisation, which the
paper says β follows), then move the target networks. Networks 256-256 ReLU with PyTorch's
default initialisation, Adam 3e-4, batch 256, γ 0.99, τ 0.005, target noise 0.2 clipped at 0.5,
α = 2.5; K = 10 and δ = 1 unless set.

    .venv/bin/python bench/reference/pic_td3_train.py runs/datasets/hopper-medium.hdf5 \
        --env Hopper-v5 --steps 50000 --seed 0 --csv runs/reference/pic-td3-s0.csv

One CSV row per evaluation: the return and normalised score of the deterministic policy, the
mean over the last `--log-window` steps of Q on the batch's dataset actions (both critics, before
their update), of min(Q1, Q2)(s, a*) (the value that chose a*), of a*'s peer share (chance:
K/(K+1)) and of β. (CSVs written before 2026-12-18 hold Q1(s, a*) after the critics' update in
that column.)
"""

import argparse
import copy

import torch
from torch import nn
from torch.nn import functional as F

import offline_common as common


def mlp(inputs, outputs, hidden=256):
    return nn.Sequential(nn.Linear(inputs, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, outputs))


class Critic(nn.Module):
    def __init__(self, obs_dim, act_dim):
        super().__init__()
        self.q1 = mlp(obs_dim + act_dim, 1)
        self.q2 = mlp(obs_dim + act_dim, 1)

    def forward(self, obs, act):
        pair = torch.cat([obs, act], dim=1)
        return self.q1(pair).squeeze(1), self.q2(pair).squeeze(1)

    def q_min(self, obs, act):
        q1, q2 = self(obs, act)
        return torch.minimum(q1, q2)


class PicTd3:
    def __init__(self, obs_dim, act_dim, args):
        self.actor = nn.Sequential(mlp(obs_dim, act_dim), nn.Tanh())
        self.critic = Critic(obs_dim, act_dim)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_target = copy.deepcopy(self.critic)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=args.lr)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=args.lr)
        self.args = args

    def act(self, obs):
        return self.actor(obs)

    def update(self, step, data, candidates, rows, generator):
        args = self.args
        obs, act, rew = data["obs"][rows], data["act"][rows], data["rew"][rows]
        next_obs, done = data["next_obs"][rows], data["done"][rows]
        actor_step = step % args.policy_delay == 0
        metrics = {}
        if actor_step:
            a_star, metrics["peer_share"], metrics["q_a_star"] = common.select_a_star(
                data, rows, obs, candidates, self.critic.q_min
            )

        with torch.no_grad():
            noise = (torch.randn(act.shape, generator=generator) * args.target_noise).clamp(-args.noise_clip, args.noise_clip)
            next_act = (self.actor_target(next_obs) + noise).clamp(-1.0, 1.0)
            target = rew + args.discount * (1.0 - done) * self.critic_target.q_min(next_obs, next_act)
        q1, q2 = self.critic(obs, act)
        critic_loss = F.mse_loss(q1, target) + F.mse_loss(q2, target)
        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        self.critic_optimizer.step()
        metrics["q_data"] = 0.5 * (q1.mean() + q2.mean()).item()

        if actor_step:
            pi = self.actor(obs)
            q = self.critic(obs, pi)[0]
            beta = args.alpha / q.abs().mean().detach()
            distance = (pi - a_star).norm(dim=1).mean()
            actor_loss = -beta * q.mean() + args.delta * distance
            self.actor_optimizer.zero_grad()
            actor_loss.backward()
            self.actor_optimizer.step()
            metrics["beta"] = beta.item()
            soft_update(self.critic_target, self.critic, args.tau)
            soft_update(self.actor_target, self.actor, args.tau)
        return metrics


def soft_update(target, source, tau):
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters()):
            t.mul_(1 - tau).add_(s, alpha=tau)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    common.add_common_arguments(parser)
    parser.add_argument("--policy-delay", type=int, default=2)
    parser.add_argument("--target-noise", type=float, default=0.2)
    parser.add_argument("--noise-clip", type=float, default=0.5)
    args = parser.parse_args()
    common.train(args, lambda obs_dim, act_dim: PicTd3(obs_dim, act_dim, args), ["q_data", "q_a_star", "peer_share", "beta"])


if __name__ == "__main__":
    main()
