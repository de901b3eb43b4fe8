#!/usr/bin/python3
"""PyTorch CPU peer of the skinning network at depth 1 (random weights, fp32, inference): the same
layer sizes as nn/skinning_net.h so the GEMM and attention shapes match bench_skinning's
BM_skinning_net/1.

  P = proj(part features 448 -> 768 -> 768) + point PE(6 -> 768)        [Np, 768]
  J = skeleton condition(6 -> 768 -> 768)                                [Nj, 768]
  block: J += attn(J, J) + TAJA bias; J += ff(J)
         P += attn(P, S); P += ff(P)      (S = 257 shape tokens)
         J += attn(J, S); J += ff(J)
         J += attn(J, P); J += ff(J)
         P += attn(P, J); P += ff(P)
  W = softmax_j(alpha cos(P_i, J_j))
attn = pre-LN on query and context, to_q 768 -> 512, to_kv 768 -> 1024, 8 heads of 64, to_out 512 -> 768;
ff = pre-LN, 768 -> 6144 GEGLU -> 768.

  /usr/bin/python3 bench/peers/torch_skin.py --threads 1 [--points 8192 --joints 70 --runs 3]
Prints one JSON line with the median forward wall and process CPU times.
"""
import argparse
import json
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


class Attn(nn.Module):
    def __init__(self, d=768, heads=8, dh=64):
        super().__init__()
        self.h, self.dh = heads, dh
        self.norm, self.norm_ctx = nn.LayerNorm(d), nn.LayerNorm(d)
        self.to_q = nn.Linear(d, heads * dh, bias=False)
        self.to_kv = nn.Linear(d, 2 * heads * dh, bias=False)
        self.to_out = nn.Linear(heads * dh, d)

    def forward(self, x, ctx, bias=None):
        n, m = x.shape[0], ctx.shape[0]
        q = self.to_q(self.norm(x)).view(n, self.h, self.dh).transpose(0, 1)
        k, v = self.to_kv(self.norm_ctx(ctx)).chunk(2, -1)
        k = k.reshape(m, self.h, self.dh).transpose(0, 1)
        v = v.reshape(m, self.h, self.dh).transpose(0, 1)
        s = torch.bmm(q, k.transpose(1, 2)) * self.dh ** -0.5
        if bias is not None:
            s = s + bias
        return self.to_out(torch.bmm(torch.softmax(s, -1), v).transpose(0, 1).reshape(n, -1))


class FF(nn.Module):
    def __init__(self, d=768, mult=4):
        super().__init__()
        self.norm = nn.LayerNorm(d)
        self.net0, self.net2 = nn.Linear(d, 2 * mult * d), nn.Linear(mult * d, d)

    def forward(self, x):
        a, g = self.net0(self.norm(x)).chunk(2, -1)
        return self.net2(a * F.gelu(g))


class Net(nn.Module):
    def __init__(self, d=768, part=448, bins=10):
        super().__init__()
        self.proj = nn.Sequential(nn.Linear(part, d), nn.GELU(), nn.Linear(d, d))
        self.pe = nn.Linear(6, d)
        self.cond = nn.Sequential(nn.Linear(6, d), nn.GELU(), nn.Linear(d, d))
        self.attn = nn.ModuleList(Attn(d) for _ in range(5))
        self.ff = nn.ModuleList(FF(d) for _ in range(5))
        self.rel = nn.Embedding(bins, d // 4)
        self.rel_proj = nn.Linear(d // 4, 8)
        self.alpha = nn.Parameter(torch.ones(1))

    def forward(self, part, pts, bones, shape, dist):
        P = self.proj(part) + self.pe(pts)
        J = self.cond(bones)
        taja = self.rel_proj(self.rel(dist)).permute(2, 0, 1)  # [heads, Nj, Nj]
        J = J + self.attn[0](J, J, taja)
        J = J + self.ff[0](J)
        P = P + self.attn[1](P, shape)
        P = P + self.ff[1](P)
        J = J + self.attn[2](J, shape)
        J = J + self.ff[2](J)
        J = J + self.attn[3](J, P)
        J = J + self.ff[3](J)
        P = P + self.attn[4](P, J)
        P = P + self.ff[4](P)
        return torch.softmax(self.alpha.abs() * (F.normalize(P, dim=-1) @ F.normalize(J, dim=-1).T), -1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--points", type=int, default=8192)
    ap.add_argument("--joints", type=int, default=70)
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    net = Net().eval()
    part = torch.randn(a.points, 448)
    pts = torch.randn(a.points, 6)
    bones = torch.randn(a.joints, 6)
    shape = torch.randn(257, 768)
    dist = torch.randint(0, 10, (a.joints, a.joints))
    times, cpu = [], []
    with torch.inference_mode():
        net(part, pts, bones, shape, dist)
        for _ in range(a.runs):
            t0, c0 = time.perf_counter(), time.process_time()
            net(part, pts, bones, shape, dist)
            times.append((time.perf_counter() - t0) * 1e3)
            cpu.append((time.process_time() - c0) * 1e3)
    print(json.dumps(dict(peer="torch_skin", torch=torch.__version__, threads=a.threads, points=a.points,
                          joints=a.joints, fwd_ms=round(statistics.median(times), 2),
                          fwd_cpu_ms=round(statistics.median(cpu), 2))), flush=True)


if __name__ == "__main__":
    main()
