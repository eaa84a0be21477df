#!/usr/bin/env python3
"""EPIC in plain PyTorch, written from the paper (Algorithm 1, Eq. 3, 10–12, Tables 4–5) over
EDAC as its authors' code runs it, as an independent reference for `peerrl train --algo epic` on
the same dataset file.

Per step (Algorithm 1's order): sample a batch; pick a* among each state's own action and its K
peers' actions (cKDTree over the raw dataset states, offline_common.py) by the minimum over all N
critics as they are before this step's update; update the critics by the summed TD errors towards
r + γ(1 − d)(min_i Q'_i(s', ã') − α_ent·log π(ã'|s')) plus η/(N − 1)·ES, where ES sums over
i ≠ j the inner products of the normalised action gradients ∇_a Q_i / (‖∇_a Q_i‖ + 1e-10) at the
dataset action (EDAC's term, by a double backward); update the actor by
α_ent·log π(ã|s) − β·min_i Q_i(s, ã) + δ·‖ã − a*‖ with ã the reparameterised sample and
β = α / mean|min_i Q_i(s, ã)|; update log α_ent towards the target entropy −dim(A); move the
target critics by τ.

Networks as EDAC's code: three hidden layers of 256 (ReLU) for the actor and every critic, the
critic ensemble as one batched matmul per layer, hidden biases 0.1, the actor's heads U(±1e-3)
and the critics' last layer U(±3e-3), log σ clamped to [−5, 2]; Adam 3e-4 for all three,
log α_ent starting at 0. Hopper-medium's Table 5 row: N = 10, K = 10, η = 1, δ = 1.

    .venv/bin/python bench/reference/epic_train.py runs/datasets/hopper-medium.hdf5 \
        --env Hopper-v5 --steps 20000 --seed 0 --csv runs/reference/epic-s0.csv

One CSV row per evaluation (deterministic policy tanh(μ)), with the mean over the last
`--log-window` steps of Q on the batch's dataset actions (all critics, before their update), of
min_i Q_i(s, a*) (the value that chose a*, the critics before their update), of a*'s peer
share, of β and of the temperature α_ent.
"""

import argparse
import copy
import math

import torch
from torch import nn
from torch.nn import functional as F

import offline_common as common

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class EnsembleLinear(nn.Module):
    """N independent linear layers applied as one batched matmul: [N, B, in] → [N, B, out]."""

    def __init__(self, inputs, outputs, members):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, inputs, outputs))
        self.bias = nn.Parameter(torch.empty(members, 1, outputs))
        for member in range(members):
            # nn.Linear's default initialisation, member by member.
            nn.init.kaiming_uniform_(self.weight[member].T, a=math.sqrt(5))
        bound = 1 / math.sqrt(inputs)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x):
        return torch.baddbmm(self.bias, x, self.weight)


class CriticEnsemble(nn.Module):
    def __init__(self, obs_dim, act_dim, members, hidden=256, layers=3):
        super().__init__()
        sizes = [obs_dim + act_dim] + [hidden] * layers
        self.hidden = nn.ModuleList(EnsembleLinear(i, o, members) for i, o in zip(sizes[:-1], sizes[1:]))
        self.out = EnsembleLinear(hidden, 1, members)
        with torch.no_grad():
            for layer in self.hidden:
                layer.bias.fill_(0.1)
            self.out.weight.uniform_(-3e-3, 3e-3)
            self.out.bias.uniform_(-3e-3, 3e-3)
        self.members = members

    def forward(self, obs, act):
        """Q of every member: [N, B]. obs and act are [B, ·] (shared) or [N, B, ·]."""
        x = torch.cat([obs, act], dim=-1)
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.members, -1, -1)
        for layer in self.hidden:
            x = F.relu(layer(x))
        return self.out(x).squeeze(-1)

    def q_min(self, obs, act):
        return self(obs, act).min(dim=0).values


class Actor(nn.Module):
    def __init__(self, obs_dim, act_dim, hidden=256, layers=3):
        super().__init__()
        sizes = [obs_dim] + [hidden] * layers
        self.trunk = nn.ModuleList(nn.Linear(i, o) for i, o in zip(sizes[:-1], sizes[1:]))
        self.mu = nn.Linear(hidden, act_dim)
        self.log_std = nn.Linear(hidden, act_dim)
        with torch.no_grad():
            for layer in self.trunk:
                layer.bias.fill_(0.1)
            for head in (self.mu, self.log_std):
                head.weight.uniform_(-1e-3, 1e-3)
                head.bias.uniform_(-1e-3, 1e-3)

    def heads(self, obs):
        x = obs
        for layer in self.trunk:
            x = F.relu(layer(x))
        return self.mu(x), self.log_std(x).clamp(LOG_STD_MIN, LOG_STD_MAX)

    def sample(self, obs, generator):
        """ã = tanh(μ + σ·ε) and log π(ã|s), the tanh's Jacobian in its stable form."""
        mu, log_std = self.heads(obs)
        std = log_std.exp()
        eps = torch.randn(mu.shape, generator=generator)
        u = mu + std * eps
        log_prob = (-0.5 * eps.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(dim=1)
        log_prob = log_prob - (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(dim=1)
        return torch.tanh(u), log_prob

    def deterministic(self, obs):
        return torch.tanh(self.heads(obs)[0])


class Epic:
    def __init__(self, obs_dim, act_dim, args):
        self.actor = Actor(obs_dim, act_dim)
        self.critics = CriticEnsemble(obs_dim, act_dim, args.num_critics)
        self.critics_target = copy.deepcopy(self.critics)
        self.log_alpha = torch.zeros(1, requires_grad=True)
        self.target_entropy = -float(act_dim)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=args.lr)
        self.critic_optimizer = torch.optim.Adam(self.critics.parameters(), lr=args.lr)
        self.alpha_optimizer = torch.optim.Adam([self.log_alpha], lr=args.lr)
        self.args = args

    def act(self, obs):
        return self.actor.deterministic(obs)

    def ensemble_similarity(self, obs, act):
        """Σ_{i≠j} ⟨ĝ_i, ĝ_j⟩ averaged over the batch, ĝ_i the normalised ∇_a Q_i(s, a)."""
        members = self.args.num_critics
        obs_tiled = obs.unsqueeze(0).expand(members, -1, -1)
        act_tiled = act.unsqueeze(0).expand(members, -1, -1).clone().requires_grad_(True)
        q = self.critics(obs_tiled, act_tiled)
        grads = torch.autograd.grad(q.sum(), act_tiled, create_graph=True)[0]  # [N, B, A]
        grads = grads / (grads.norm(dim=2, keepdim=True) + 1e-10)
        grads = grads.transpose(0, 1)  # [B, N, A]
        inner = grads @ grads.transpose(1, 2)  # [B, N, N]
        off_diagonal = 1.0 - torch.eye(members).unsqueeze(0)
        return (inner * off_diagonal).sum(dim=(1, 2)).mean()

    def update(self, step, data, candidates, rows, generator):
        args = self.args
        obs, act, rew = data["obs"][rows], data["act"][rows], data["rew"][rows]
        next_obs, done = data["next_obs"][rows], data["done"][rows]
        metrics = {}
        a_star, metrics["peer_share"], metrics["q_a_star"] = common.select_a_star(
            data, rows, obs, candidates, self.critics.q_min
        )
        alpha = self.log_alpha.exp().detach()

        with torch.no_grad():
            next_act, next_log_prob = self.actor.sample(next_obs, generator)
            next_q = self.critics_target.q_min(next_obs, next_act) - alpha * next_log_prob
            target = rew + args.discount * (1.0 - done) * next_q
        q = self.critics(obs, act)
        critic_loss = ((q - target.unsqueeze(0)) ** 2).mean(dim=1).sum()
        if args.num_critics > 1 and args.eta > 0:
            critic_loss = critic_loss + args.eta / (args.num_critics - 1) * self.ensemble_similarity(obs, act)
        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        self.critic_optimizer.step()
        metrics["q_data"] = q.mean().item()

        pi, log_prob = self.actor.sample(obs, generator)
        q_pi = self.critics.q_min(obs, pi)
        beta = args.alpha / q_pi.abs().mean().detach()
        distance = (pi - a_star).norm(dim=1).mean()
        actor_loss = (alpha * log_prob).mean() - beta * q_pi.mean() + args.delta * distance
        self.actor_optimizer.zero_grad()
        actor_loss.backward()
        self.actor_optimizer.step()

        alpha_loss = -(self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()
        self.alpha_optimizer.zero_grad()
        alpha_loss.backward()
        self.alpha_optimizer.step()

        with torch.no_grad():
            for t, s in zip(self.critics_target.parameters(), self.critics.parameters()):
                t.mul_(1 - args.tau).add_(s, alpha=args.tau)
        metrics["beta"] = beta.item()
        metrics["temperature"] = alpha.item()
        return metrics


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    common.add_common_arguments(parser)
    parser.add_argument("--num-critics", type=int, default=10, help="N")
    parser.add_argument("--eta", type=float, default=1.0, help="weight of the ES term")
    args = parser.parse_args()
    common.train(args, lambda obs_dim, act_dim: Epic(obs_dim, act_dim, args), ["q_data", "q_a_star", "peer_share", "beta", "temperature"])


if __name__ == "__main__":
    main()
