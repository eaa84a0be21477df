#!/usr/bin/env python3
"""The update steps of TD3+BC, PIC-TD3, IQL, CQL, EDAC and EPIC in plain PyTorch, timed the way
`peerrl bench` times peerrl's, so that `make bench` can report the ratio between the two.

The math is the one peerrl implements (and CORL's single-file TD3+BC, IQL, CQL and EDAC): plain
`torch.nn.Linear` layers, `torch.optim.Adam`, an N-member critic ensemble as one batched
matmul per layer (CORL's VectorizedLinear), EDAC's ensemble-similarity term through a double
backward, PIC's a* as argmax over each state's candidate actions of min over the critics.
The data are synthetic and of the paper's sizes (1M transitions, obs 17, act 6; states laid out
as random-walk episodes of 1000 steps): values do not change the cost of a step. A PIC state's
candidates are its own action and those of K rows of its own episode, a fixed-size table, which
is what peerrl's index holds on the same data (mean |A'| = K + 1).

IQL and CQL follow CORL's `algorithms/offline/iql.py` and `cql.py` update loops with their
defaults (IQL: Gaussian actor with a state-independent log σ, expectile 0.7, β = 3, advantage
weights clipped at 100, the actor's cosine learning-rate schedule over 1M steps, 256-256
networks; CQL: twin 256-256-256 critics, a 256-256-256 tanh-Gaussian actor, 10 sampled actions
per kind, importance sampling, α_CQL = 5 as peerrl's `min_q_weight`, policy lr 3e-5 as peerrl's
default, automatic entropy tuning, no Lagrange, no max-target backup, no BC warm-up).

    torch_reference.py --algo td3-bc --steps 500 --warmup 50 --json out.json
"""

import argparse
import json
import math
import time

import numpy as np
import torch
from torch import nn

OBS, ACT = 17, 6


def synthetic(transitions, k, seed):
    rng = np.random.default_rng(seed)
    steps = rng.normal(scale=0.1, size=(transitions, OBS)).astype(np.float32)
    episode = np.arange(transitions) // 1000
    starts = np.r_[0, np.flatnonzero(np.diff(episode)) + 1]
    observations = np.cumsum(steps, axis=0)
    observations -= np.repeat(observations[starts], np.diff(np.r_[starts, transitions]), axis=0)
    actions = rng.uniform(-1, 1, size=(transitions, ACT)).astype(np.float32)
    rewards = rng.normal(size=transitions).astype(np.float32)
    dones = (np.arange(transitions) % 1000 == 999).astype(np.float32)
    next_observations = np.roll(observations, -1, axis=0)
    rows = np.arange(transitions)
    offsets = np.r_[1 : k // 2 + 1, -np.arange(1, k - k // 2 + 1)]
    peers = np.clip(rows[:, None] + offsets[None, :], 0, transitions - 1)
    candidates = np.concatenate([rows[:, None], peers], axis=1)
    as_tensor = torch.from_numpy
    return {
        "obs": as_tensor(observations),
        "act": as_tensor(actions),
        "rew": as_tensor(rewards),
        "next_obs": as_tensor(next_observations),
        "done": as_tensor(dones),
        "candidates": as_tensor(candidates.astype(np.int64)),
    }


def sample(data, batch, generator):
    rows = torch.randint(0, data["obs"].shape[0], (batch,), generator=generator)
    return rows, data["obs"][rows], data["act"][rows], data["rew"][rows], data["next_obs"][rows], data["done"][rows]


def mlp(sizes, out_act=None):
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    if out_act is not None:
        layers.append(out_act)
    return nn.Sequential(*layers)


def soft_update(target, source, tau):
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters()):
            t.mul_(1 - tau).add_(s, alpha=tau)


def pic_a_star(data, rows, obs, q_min_fn, k):
    """a* = argmax over each state's candidates of min over the critics, without gradient."""
    candidates = data["candidates"][rows]  # [B, K+1]
    cand_actions = data["act"][candidates]  # [B, K+1, A]
    b, obs_dim = obs.shape
    states = obs[:, None, :].expand(b, k + 1, obs_dim).reshape(-1, obs_dim)
    q = q_min_fn(states, cand_actions.reshape(-1, cand_actions.shape[2])).reshape(b, k + 1)
    best = q.argmax(dim=1)
    return cand_actions[torch.arange(b), best]


class Td3:
    def __init__(self, pic, k, hidden=256, delta=1.0, alpha=2.5, obs_dim=OBS, act_dim=ACT):
        self.actor = mlp([obs_dim, hidden, hidden, act_dim], nn.Tanh())
        self.actor_target = mlp([obs_dim, hidden, hidden, act_dim], nn.Tanh())
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critics = [mlp([obs_dim + act_dim, hidden, hidden, 1]) for _ in range(2)]
        self.targets = [mlp([obs_dim + act_dim, hidden, hidden, 1]) for _ in range(2)]
        for t, c in zip(self.targets, self.critics):
            t.load_state_dict(c.state_dict())
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=3e-4)
        self.critic_opt = torch.optim.Adam([p for c in self.critics for p in c.parameters()], lr=3e-4)
        self.pic, self.k, self.delta, self.alpha = pic, k, delta, alpha
        self.iterations = 0

    def q_min(self, obs, act):
        x = torch.cat([obs, act], dim=1)
        return torch.min(self.critics[0](x), self.critics[1](x)).squeeze(1)

    def update(self, data, rows, obs, act, rew, next_obs, done, generator):
        self.iterations += 1
        with torch.no_grad():
            noise = (torch.randn(act.shape, generator=generator) * 0.2).clamp(-0.5, 0.5)
            next_act = (self.actor_target(next_obs) + noise).clamp(-1, 1)
            x = torch.cat([next_obs, next_act], dim=1)
            target_q = torch.min(self.targets[0](x), self.targets[1](x)).squeeze(1)
            y = rew + 0.99 * (1 - done) * target_q
        x = torch.cat([obs, act], dim=1)
        critic_loss = sum(((c(x).squeeze(1) - y) ** 2).mean() for c in self.critics)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        if self.iterations % 2 == 0:
            pi = self.actor(obs)
            q = self.critics[0](torch.cat([obs, pi], dim=1))
            lam = self.alpha / q.abs().mean().detach()
            if self.pic:
                with torch.no_grad():
                    a_star = pic_a_star(data, rows, obs, self.q_min, self.k)
                constraint = self.delta * (pi - a_star).norm(dim=1).mean()
            else:
                constraint = ((pi - act) ** 2).mean()
            actor_loss = -lam * q.mean() + constraint
            self.actor_opt.zero_grad()
            actor_loss.backward()
            self.actor_opt.step()
            soft_update(self.actor_target, self.actor, 5e-3)
            for t, c in zip(self.targets, self.critics):
                soft_update(t, c, 5e-3)


class VectorizedLinear(nn.Module):
    """N linear layers applied at once: input [N, B, in] → [N, B, out]."""

    def __init__(self, n, fan_in, fan_out):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(n, fan_in, fan_out))
        self.bias = nn.Parameter(torch.empty(n, 1, fan_out))
        for i in range(n):
            nn.init.kaiming_uniform_(self.weight[i].T, a=math.sqrt(5))
        bound = 1 / math.sqrt(fan_in)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x):
        return x @ self.weight + self.bias


class Ensemble(nn.Module):
    def __init__(self, n, hidden):
        super().__init__()
        sizes = [OBS + ACT] + hidden + [1]
        self.layers = nn.ModuleList(VectorizedLinear(n, a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.n = n

    def forward(self, obs, act):
        """obs, act: [B, ·] (shared by members) or [N, B, ·]; returns [N, B]."""
        x = torch.cat([obs, act], dim=-1)
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.n, *x.shape)
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = torch.relu(x)
        return x.squeeze(-1)


class TanhGaussianActor(nn.Module):
    def __init__(self, hidden):
        super().__init__()
        self.trunk = mlp([OBS] + hidden, nn.ReLU())
        self.mu = nn.Linear(hidden[-1], ACT)
        self.log_std = nn.Linear(hidden[-1], ACT)

    def forward(self, obs):
        h = self.trunk(obs)
        mu, log_std = self.mu(h), self.log_std(h).clamp(-5, 2)
        std = log_std.exp()
        u = mu + std * torch.randn_like(mu)
        action = torch.tanh(u)
        log_prob = (-0.5 * ((u - mu) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        log_prob = log_prob - (2 * (math.log(2) - u - nn.functional.softplus(-2 * u))).sum(-1)
        return action, log_prob


class SacN:
    """EDAC (η > 0), and EPIC when `pic` is on: Algorithm 1 of the paper."""

    def __init__(self, n, pic, k, hidden=(256, 256, 256), eta=1.0, delta=1.0, alpha=2.5):
        hidden = list(hidden)
        self.actor = TanhGaussianActor(hidden)
        self.critic = Ensemble(n, hidden)
        self.target = Ensemble(n, hidden)
        self.target.load_state_dict(self.critic.state_dict())
        self.log_alpha = torch.zeros(1, requires_grad=True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=3e-4)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=3e-4)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=3e-4)
        self.n, self.pic, self.k, self.eta, self.delta, self.alpha = n, pic, k, eta, delta, alpha

    def q_min(self, obs, act):
        return self.critic(obs, act).min(0).values

    def diversity(self, obs, act):
        obs_n = obs.unsqueeze(0).expand(self.n, *obs.shape)
        act_n = act.unsqueeze(0).expand(self.n, *act.shape).detach().requires_grad_(True)
        q = self.critic(obs_n, act_n)
        grads = torch.autograd.grad(q.sum(), act_n, create_graph=True)[0]  # [N, B, A]
        grads = grads / (grads.norm(dim=2, keepdim=True) + 1e-10)
        grads = grads.transpose(0, 1)  # [B, N, A]
        similarity = grads @ grads.transpose(1, 2)  # [B, N, N]
        mask = 1 - torch.eye(self.n).unsqueeze(0)
        return (similarity * mask).sum(dim=(1, 2)).mean() / (self.n - 1)

    def update(self, data, rows, obs, act, rew, next_obs, done, generator):
        alpha = self.log_alpha.exp().detach()
        pi, log_pi = self.actor(obs)
        alpha_loss = (-self.log_alpha * (log_pi.detach() - ACT)).mean()
        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()

        q_min = self.critic(obs, pi).min(0).values
        sac_loss = (alpha * log_pi - q_min).mean()
        if self.pic:
            beta = self.alpha / q_min.abs().mean().detach()
            with torch.no_grad():
                a_star = pic_a_star(data, rows, obs, self.q_min, self.k)
            actor_loss = beta * sac_loss + self.delta * (pi - a_star).norm(dim=1).mean()
        else:
            actor_loss = sac_loss
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()

        with torch.no_grad():
            next_act, next_log_pi = self.actor(next_obs)
            q_next = self.target(next_obs, next_act).min(0).values - alpha * next_log_pi
            y = rew + 0.99 * (1 - done) * q_next
        q = self.critic(obs, act)
        critic_loss = ((q - y.unsqueeze(0)) ** 2).mean(dim=1).sum()
        if self.eta > 0:
            critic_loss = critic_loss + self.eta * self.diversity(obs, act)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        soft_update(self.target, self.critic, 5e-3)


class Iql:
    """CORL's ImplicitQLearning: V by expectile regression, twin Q toward r + γV(s′),
    advantage-weighted Gaussian behaviour cloning."""

    def __init__(self, hidden=256, expectile=0.7, beta=3.0, max_steps=1_000_000):
        sizes = [hidden, hidden]
        self.value = mlp([OBS] + sizes + [1])
        self.critics = [mlp([OBS + ACT] + sizes + [1]) for _ in range(2)]
        self.targets = [mlp([OBS + ACT] + sizes + [1]) for _ in range(2)]
        for t, c in zip(self.targets, self.critics):
            t.load_state_dict(c.state_dict())
        self.actor = mlp([OBS] + sizes + [ACT], nn.Tanh())
        self.log_std = nn.Parameter(torch.zeros(ACT))
        self.value_opt = torch.optim.Adam(self.value.parameters(), lr=3e-4)
        self.critic_opt = torch.optim.Adam([p for c in self.critics for p in c.parameters()], lr=3e-4)
        self.actor_opt = torch.optim.Adam(list(self.actor.parameters()) + [self.log_std], lr=3e-4)
        self.schedule = torch.optim.lr_scheduler.CosineAnnealingLR(self.actor_opt, max_steps)
        self.expectile, self.beta = expectile, beta

    def update(self, data, rows, obs, act, rew, next_obs, done, generator):
        with torch.no_grad():
            next_v = self.value(next_obs).squeeze(1)
            x = torch.cat([obs, act], dim=1)
            target_q = torch.min(self.targets[0](x), self.targets[1](x)).squeeze(1)
        adv = target_q - self.value(obs).squeeze(1)
        value_loss = (torch.abs(self.expectile - (adv < 0).float()) * adv**2).mean()
        self.value_opt.zero_grad()
        value_loss.backward()
        self.value_opt.step()

        y = rew + (1 - done) * 0.99 * next_v
        q_loss = sum(((c(x).squeeze(1) - y) ** 2).mean() for c in self.critics) / 2
        self.critic_opt.zero_grad()
        q_loss.backward()
        self.critic_opt.step()
        for t, c in zip(self.targets, self.critics):
            soft_update(t, c, 5e-3)

        weights = torch.exp(self.beta * adv.detach()).clamp(max=100.0)
        policy = torch.distributions.Normal(self.actor(obs), self.log_std.clamp(-20.0, 2.0).exp())
        actor_loss = (weights * -policy.log_prob(act).sum(-1)).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        self.schedule.step()


class CqlActor(nn.Module):
    """CORL's TanhGaussianPolicy: one trunk giving mean and log σ, log σ = m·raw + o, tanh."""

    def __init__(self, hidden):
        super().__init__()
        self.net = mlp([OBS] + hidden + [2 * ACT])
        self.log_std_multiplier = nn.Parameter(torch.ones(()))
        self.log_std_offset = nn.Parameter(torch.full((), -1.0))

    def forward(self, obs, repeat=None):
        if repeat is not None:
            obs = obs.unsqueeze(1).expand(obs.shape[0], repeat, obs.shape[1])
        mean, raw = torch.split(self.net(obs), ACT, dim=-1)
        log_std = (self.log_std_multiplier * raw + self.log_std_offset).clamp(-20.0, 2.0)
        dist = torch.distributions.TransformedDistribution(
            torch.distributions.Normal(mean, log_std.exp()), torch.distributions.TanhTransform(cache_size=1)
        )
        action = dist.rsample()
        return action, dist.log_prob(action).sum(-1)


class Cql:
    """CORL's ContinuousCQL step: SAC actor and temperature, twin critics with the CQL(H)
    log-sum-exp regulariser over uniform, current-policy and next-policy actions."""

    def __init__(self, hidden=(256, 256, 256), n_actions=10, cql_alpha=5.0):
        hidden = list(hidden)
        self.actor = CqlActor(hidden)
        self.critics = [mlp([OBS + ACT] + hidden + [1]) for _ in range(2)]
        self.targets = [mlp([OBS + ACT] + hidden + [1]) for _ in range(2)]
        for t, c in zip(self.targets, self.critics):
            t.load_state_dict(c.state_dict())
        self.log_alpha = torch.zeros((), requires_grad=True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=3e-5)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=3e-5)
        self.critic_opts = [torch.optim.Adam(c.parameters(), lr=3e-4) for c in self.critics]
        self.n_actions, self.cql_alpha = n_actions, cql_alpha

    def q(self, i, obs, act, target=False):
        """Critic i at (s, a); `act` [B, A] or [B, n, A] (s repeated n times) → [B] or [B, n]."""
        if act.dim() == 3:
            obs = obs.unsqueeze(1).expand(obs.shape[0], act.shape[1], obs.shape[1])
        net = (self.targets if target else self.critics)[i]
        return net(torch.cat([obs, act], dim=-1)).squeeze(-1)

    def update(self, data, rows, obs, act, rew, next_obs, done, generator):
        new_actions, log_pi = self.actor(obs)
        alpha_loss = -(self.log_alpha * (log_pi - ACT).detach()).mean()
        alpha = self.log_alpha.exp()
        q_new = torch.min(self.q(0, obs, new_actions), self.q(1, obs, new_actions))
        policy_loss = (alpha * log_pi - q_new).mean()

        q_pred = [self.q(i, obs, act) for i in range(2)]
        with torch.no_grad():
            next_actions, _ = self.actor(next_obs)
            target_q = torch.min(self.q(0, next_obs, next_actions, True), self.q(1, next_obs, next_actions, True))
            y = rew + (1 - done) * 0.99 * target_q
        n = self.n_actions
        random_actions = torch.empty(obs.shape[0], n, ACT).uniform_(-1, 1, generator=generator)
        with torch.no_grad():
            current_actions, current_log_pi = self.actor(obs, repeat=n)
            next_sampled, next_log_pi = self.actor(next_obs, repeat=n)
        random_density = math.log(0.5**ACT)
        qf_loss = 0.0
        for i in range(2):
            q_rand = self.q(i, obs, random_actions)
            q_current = self.q(i, obs, current_actions)
            q_next = self.q(i, obs, next_sampled)
            torch.cat([q_rand, q_pred[i].unsqueeze(1), q_next, q_current], dim=1).std(dim=1)
            logits = torch.cat([q_rand - random_density, q_next - next_log_pi, q_current - current_log_pi], dim=1)
            gap = (torch.logsumexp(logits, dim=1) - q_pred[i]).mean()
            qf_loss = qf_loss + ((q_pred[i] - y) ** 2).mean() + self.cql_alpha * gap

        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()
        self.actor_opt.zero_grad()
        policy_loss.backward()
        self.actor_opt.step()
        for opt in self.critic_opts:
            opt.zero_grad()
        qf_loss.backward()
        for opt in self.critic_opts:
            opt.step()
        for t, c in zip(self.targets, self.critics):
            soft_update(t, c, 5e-3)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", required=True, choices=["td3-bc", "pic-td3", "iql", "cql", "edac", "epic"])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--warmup", type=int, default=50)
    parser.add_argument("--transitions", type=int, default=1_000_000)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--num-critics", type=int, default=10)
    parser.add_argument("--k", type=int, default=10)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json")
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    generator = torch.Generator().manual_seed(args.seed)
    data = synthetic(args.transitions, args.k, args.seed)
    agent = {
        "td3-bc": lambda: Td3(pic=False, k=args.k),
        "pic-td3": lambda: Td3(pic=True, k=args.k),
        "iql": lambda: Iql(),
        "cql": lambda: Cql(),
        "edac": lambda: SacN(args.num_critics, pic=False, k=args.k),
        "epic": lambda: SacN(args.num_critics, pic=True, k=args.k),
    }[args.algo]()

    times = []
    for step in range(args.warmup + args.steps):
        batch = sample(data, args.batch_size, generator)
        started = time.perf_counter()
        agent.update(data, *batch, generator)
        if step >= args.warmup:
            times.append(time.perf_counter() - started)
    times = np.array(times)
    row = {
        "algo": args.algo,
        "median_ms_per_step": float(np.median(times) * 1e3),
        "steps_per_second": float(len(times) / times.sum()),
        "threads": args.threads,
        "num_critics": args.num_critics if args.algo in ("edac", "epic") else 2,
        "k": args.k if args.algo in ("pic-td3", "epic") else None,
        "torch": torch.__version__,
    }
    print(json.dumps(row))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(row, f, indent=2)


if __name__ == "__main__":
    main()
