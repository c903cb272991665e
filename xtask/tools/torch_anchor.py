"""The PyTorch side of `cargo xtask bench --torch PYTHON`: the same work as the `rl` and `pbrl`
suites' rows, written the way the official PyTorch code writes it, timed the same way (median of
many samples after a warm-up, one process, `torch.set_num_threads(t)` per thread count).

Rows (names as the Rust rows they anchor):
  sac_update_b512, sac_update_b1024  one SAC update as pytorch_sac does it (Table 5's victim:
      obs 39, action 4, 3x256 ReLU actor and double-Q critic, learned temperature, Adam):
      critic step, actor + temperature step (the actor loss's backward also fills the critic's
      gradients, discarded by the next critic step, as in pytorch_sac), Polyak target update.
  reward_ensemble_update  one B-Pref reward-model step: 3 members of 43 -> 3x256 LeakyReLU -> 1
      tanh, each with its own Adam, on 128 segment pairs of 50 steps (Bradley-Terry loss).

Prints one JSON array of records {"suite": "torch", "name", "threads", "median_ms",
"gflop_per_s", "torch"} on stdout (or writes it to --json).

    python3 xtask/tools/torch_anchor.py --threads 1 2 [--samples 31] [--warmup 10]
"""

import argparse
import json
import math
import statistics
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

OBS, ACT, HIDDEN, DEPTH = 39, 4, 256, 3
LOG_STD_BOUNDS = (-5.0, 2.0)
PAIRS, SEGMENT, MEMBERS = 128, 50, 3


def mlp(inputs, outputs, activation=nn.ReLU, final=None):
    layers, width = [], inputs
    for _ in range(DEPTH):
        layers += [nn.Linear(width, HIDDEN), activation()]
        width = HIDDEN
    layers.append(nn.Linear(width, outputs))
    if final is not None:
        layers.append(final())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Diagonal Gaussian squashed by tanh, log-std squashed into LOG_STD_BOUNDS."""

    def __init__(self):
        super().__init__()
        self.trunk = mlp(OBS, 2 * ACT)

    def sample(self, obs):
        mu, log_std = self.trunk(obs).chunk(2, dim=-1)
        lo, hi = LOG_STD_BOUNDS
        log_std = lo + 0.5 * (hi - lo) * (torch.tanh(log_std) + 1)
        std = log_std.exp()
        u = mu + std * torch.randn_like(mu)
        action = torch.tanh(u)
        log_prob = (-0.5 * ((u - mu) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1, keepdim=True)
        log_prob -= (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1, keepdim=True)
        return action, log_prob


class Critic(nn.Module):
    def __init__(self):
        super().__init__()
        self.q1, self.q2 = mlp(OBS + ACT, 1), mlp(OBS + ACT, 1)

    def forward(self, obs, action):
        x = torch.cat([obs, action], dim=-1)
        return self.q1(x), self.q2(x)


class Sac:
    def __init__(self, lr=1e-4, tau=0.005, gamma=0.99, init_temperature=0.1):
        self.actor, self.critic, self.target = Actor(), Critic(), Critic()
        self.target.load_state_dict(self.critic.state_dict())
        self.log_alpha = torch.tensor(math.log(init_temperature), requires_grad=True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=lr)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=lr)
        self.tau, self.gamma, self.target_entropy = tau, gamma, -float(ACT)

    def update(self, obs, action, reward, next_obs, not_done):
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            next_action, next_log_prob = self.actor.sample(next_obs)
            tq1, tq2 = self.target(next_obs, next_action)
            target = reward + not_done * self.gamma * (torch.min(tq1, tq2) - alpha * next_log_prob)
        q1, q2 = self.critic(obs, action)
        critic_loss = F.mse_loss(q1, target) + F.mse_loss(q2, target)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        new_action, log_prob = self.actor.sample(obs)
        aq1, aq2 = self.critic(obs, new_action)
        actor_loss = (alpha * log_prob - torch.min(aq1, aq2)).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        alpha_loss = (self.log_alpha.exp() * (-log_prob - self.target_entropy).detach()).mean()
        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()
        with torch.no_grad():
            for p, t in zip(self.critic.parameters(), self.target.parameters()):
                t.mul_(1 - self.tau).add_(p, alpha=self.tau)


def sac_flop(batch):
    """Dense-layer FLOPs of one update as the Rust row counts them (2·m·n·k per product: the work
    that has to be done, not the critic weight gradients PyTorch also computes in the actor step),
    so the two GFLOP/s columns compare."""
    q = [(OBS + ACT, HIDDEN)] + [(HIDDEN, HIDDEN)] * (DEPTH - 1) + [(HIDDEN, 1)]
    pi = [(OBS, HIDDEN)] + [(HIDDEN, HIDDEN)] * (DEPTH - 1) + [(HIDDEN, 2 * ACT)]
    fwd = lambda net: sum(2 * batch * i * o for i, o in net)
    dx = lambda net: sum(2 * batch * i * o for i, o in net[1:])
    critic = fwd(pi) + 2 * fwd(q) + 2 * (fwd(q) + fwd(q) + dx(q))
    actor = fwd(pi) + 2 * (fwd(q) + dx(q) + 2 * batch * q[0][0] * q[0][1]) + fwd(pi) + dx(pi)
    return critic + actor


class RewardEnsemble:
    def __init__(self, lr=3e-4):
        self.members = [mlp(OBS + ACT, 1, activation=lambda: nn.LeakyReLU(0.01), final=nn.Tanh) for _ in range(MEMBERS)]
        self.opts = [torch.optim.Adam(m.parameters(), lr=lr) for m in self.members]

    def update(self, seg0, seg1, labels):
        for m, opt in zip(self.members, self.opts):
            r0 = m(seg0).sum(dim=1)
            r1 = m(seg1).sum(dim=1)
            loss = F.cross_entropy(torch.cat([r0, r1], dim=-1), labels)
            opt.zero_grad()
            loss.backward()
            opt.step()


def ensemble_flop():
    i, h = OBS + ACT, HIDDEN
    macs = i * h + (DEPTH - 1) * h * h + h
    return 3.0 * 2.0 * macs * (2 * PAIRS * SEGMENT) * MEMBERS


def median_ms(fn, warmup, samples):
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(samples):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def rows(threads, warmup, samples):
    torch.manual_seed(0)
    out = []
    for t in threads:
        torch.set_num_threads(t)
        for batch in (512, 1024):
            sac = Sac()
            obs, next_obs = torch.randn(batch, OBS), torch.randn(batch, OBS)
            action = torch.rand(batch, ACT) * 2 - 1
            reward, not_done = torch.randn(batch, 1), torch.ones(batch, 1)
            ms = median_ms(lambda: sac.update(obs, action, reward, next_obs, not_done), warmup, samples)
            out.append(record(f"sac_update_b{batch}", t, ms, sac_flop(batch)))
        ens = RewardEnsemble()
        seg0 = torch.rand(PAIRS, SEGMENT, OBS + ACT) * 2 - 1
        seg1 = torch.rand(PAIRS, SEGMENT, OBS + ACT) * 2 - 1
        labels = torch.randint(0, 2, (PAIRS,))
        ms = median_ms(lambda: ens.update(seg0, seg1, labels), min(warmup, 3), min(samples, 11))
        out.append(record("reward_ensemble_update", t, ms, ensemble_flop()))
    return out


def record(name, threads, ms, flop):
    return {
        "suite": "torch",
        "name": name,
        "threads": threads,
        "median_ms": ms,
        "gflop_per_s": flop / (ms * 1e-3) / 1e9,
        "torch": f"{torch.__version__} ({torch.backends.cpu.get_cpu_capability()})",
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--samples", type=int, default=31)
    ap.add_argument("--json", default=None, help="write the records here instead of stdout")
    args = ap.parse_args()
    text = json.dumps(rows(args.threads, args.warmup, args.samples), indent=1)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text)
    else:
        sys.stdout.write(text + "\n")


if __name__ == "__main__":
    main()
