"""pymarl-style QMIX update in PyTorch on CPU at the sizes of `cargo bench --bench rmix`:
batch 256 transitions, 8 agents, 3 actions, agent MLP [in, 64, 64, 3], mixing width 32,
hypernet width 64 (two-layer hypernetworks), Adam, grad-norm clip 10, soft target update 0.01.

Usage: `bash benches/qmix_torch.sh` (makes a venv with torch from PyPI, or reuses the one of
benches/compare/run.sh, then runs this file).
Prints updates/s at 1 thread (and 2 threads).
"""
import time

import torch
import torch.nn as nn

B, N, A, S, F, E, H = 256, 8, 3, 42, 33, 32, 64


class Agent(nn.Module):
    def __init__(self):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(F, 64), nn.ReLU(), nn.Linear(64, 64), nn.ReLU(), nn.Linear(64, A))

    def forward(self, x):
        return self.net(x)


class QMixer(nn.Module):
    def __init__(self):
        super().__init__()
        self.w1 = nn.Sequential(nn.Linear(S, H), nn.ReLU(), nn.Linear(H, E * N))
        self.wf = nn.Sequential(nn.Linear(S, H), nn.ReLU(), nn.Linear(H, E))
        self.b1 = nn.Linear(S, E)
        self.v = nn.Sequential(nn.Linear(S, E), nn.ReLU(), nn.Linear(E, 1))

    def forward(self, qs, s):
        w1 = torch.abs(self.w1(s)).view(-1, N, E)
        b1 = self.b1(s).view(-1, 1, E)
        h = torch.nn.functional.elu(torch.bmm(qs.view(-1, 1, N), w1) + b1)
        wf = torch.abs(self.wf(s)).view(-1, E, 1)
        return (torch.bmm(h, wf).view(-1) + self.v(s).view(-1))


def main():
    torch.manual_seed(0)
    agent, mixer = Agent(), QMixer()
    t_agent, t_mixer = Agent(), QMixer()
    t_agent.load_state_dict(agent.state_dict())
    t_mixer.load_state_dict(mixer.state_dict())
    params = list(agent.parameters()) + list(mixer.parameters())
    opt = torch.optim.Adam(params, lr=5e-4)
    feats, nfeats = torch.rand(B * N, F), torch.rand(B * N, F)
    s, ns = torch.rand(B, S), torch.rand(B, S)
    acts = torch.randint(0, A, (B * N, 1))
    r, done = torch.full((B,), -0.5), torch.zeros(B)

    def update():
        q = agent(feats).gather(1, acts).view(B, N)
        qt = mixer(q, s)
        with torch.no_grad():
            best = agent(nfeats).argmax(1, keepdim=True)
            qn = t_agent(nfeats).gather(1, best).view(B, N)
            y = r + 0.95 * (1 - done) * t_mixer(qn, ns)
        loss = ((qt - y) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 10.0)
        opt.step()
        with torch.no_grad():
            for tp, p in zip(list(t_agent.parameters()) + list(t_mixer.parameters()), params):
                tp.mul_(0.99).add_(p, alpha=0.01)

    for threads in (1, 2):
        torch.set_num_threads(threads)
        for _ in range(50):
            update()
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < 5.0:
            update()
            n += 1
        print(f"torch {torch.__version__} threads {threads}: {n / (time.perf_counter() - t0):.0f} updates/s")


if __name__ == "__main__":
    main()
