#!/usr/bin/env python3
"""PyTorch's figure for one DDPG update, the same update `cargo bench --bench update` times.

The networks of docs/method.md §2.2 (actor OBS-64-64-64-4 tanh; critic s->64 and a->64 tanh,
joint [64; 64]->64 tanh, then ->1), float32, Adam (fused), gamma 0.99, tau 0.005. One update, as
`wac`'s `Learner::learn` for DDPG: sample a minibatch from a replay buffer (indices drawn
uniformly with replacement), TD target through both target networks, critic step (MSE, Adam),
actor step through the just-updated critic (only the actor's gradients are asked for, as `wac`
back-propagates the critic into the action rows alone), soft update of both targets.

    python benches/torch_update.py [--obs 23] [--batch 64 256] [--updates 2000] [--threads 1]

Prints one line per batch size: `torch batch updates threads us_per_update_wall
us_per_update_thread_cpu updates_per_s`. Needs torch (any recent CPU build) and nothing else.
"""

import argparse
import time

import torch
from torch import nn


class Critic(nn.Module):
    def __init__(self, obs, act=4, h=64):
        super().__init__()
        self.s = nn.Linear(obs, h)
        self.a = nn.Linear(act, h)
        self.j = nn.Linear(2 * h, h)
        self.out = nn.Linear(h, 1)

    def forward(self, s, a):
        hs, ha = torch.tanh(self.s(s)), torch.tanh(self.a(a))
        return self.out(torch.tanh(self.j(torch.cat([hs, ha], dim=1))))


def actor(obs, act=4, h=64):
    return nn.Sequential(
        nn.Linear(obs, h), nn.Tanh(), nn.Linear(h, h), nn.Tanh(),
        nn.Linear(h, h), nn.Tanh(), nn.Linear(h, act), nn.Tanh(),
    )


def bench(obs, batch, updates, fill=4096, gamma=0.99, tau=0.005):
    torch.manual_seed(0)
    pi, q = actor(obs), Critic(obs)
    pi_t, q_t = actor(obs), Critic(obs)
    pi_t.load_state_dict(pi.state_dict())
    q_t.load_state_dict(q.state_dict())
    for p in list(pi_t.parameters()) + list(q_t.parameters()):
        p.requires_grad_(False)
    opt_pi = torch.optim.Adam(pi.parameters(), lr=1e-4, fused=True)
    opt_q = torch.optim.Adam(q.parameters(), lr=1e-3, fused=True)
    S, S2 = torch.rand(fill, obs) * 4 - 2, torch.rand(fill, obs) * 4 - 2
    A, R = torch.rand(fill, 4) * 2 - 1, torch.rand(fill, 1) * 0.2 - 0.1
    D = (torch.arange(fill) % 50 == 0).float().unsqueeze(1)
    online = list(pi.parameters()) + list(q.parameters())
    target = list(pi_t.parameters()) + list(q_t.parameters())
    pi_params = list(pi.parameters())

    def update():
        i = torch.randint(0, fill, (batch,))
        s, a, r, s2, d = S[i], A[i], R[i], S2[i], D[i]
        with torch.no_grad():
            y = r + gamma * (1.0 - d) * q_t(s2, pi_t(s2))
        loss_q = ((q(s, a) - y) ** 2).mean()
        opt_q.zero_grad(set_to_none=True)
        loss_q.backward()
        opt_q.step()
        loss_pi = -q(s, pi(s)).mean()
        grads = torch.autograd.grad(loss_pi, pi_params)
        for p, g in zip(pi_params, grads):
            p.grad = g
        opt_pi.step()
        with torch.no_grad():
            torch._foreach_lerp_(target, online, tau)

    for _ in range(50):
        update()
    w0, c0 = time.perf_counter(), time.thread_time()
    for _ in range(updates):
        update()
    w, c = time.perf_counter() - w0, time.thread_time() - c0
    return 1e6 * w / updates, 1e6 * c / updates


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--obs", type=int, default=23)
    ap.add_argument("--batch", type=int, nargs="+", default=[64, 256])
    ap.add_argument("--updates", type=int, default=2000)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    for b in args.batch:
        wall, cpu = bench(args.obs, b, args.updates)
        print(f"torch {b} {args.updates} {args.threads} {wall:.1f} {cpu:.1f} {1e6 / wall:.0f}")


if __name__ == "__main__":
    main()
