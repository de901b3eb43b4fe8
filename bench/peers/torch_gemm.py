#!/usr/bin/python3
"""PyTorch CPU peer of the prefill GEMM: y = x W^T with x [257, 4096], W [1024, 4096] (the decoder's
ffn fc2 at prefill, bench_gemm_lowp's prefill_257x1024x4096), once in fp32 and once with x and W in
bf16 (torch runs its bf16 matmul through oneDNN, on AVX512_BF16 where the CPU has it). Wall and
process CPU times are both reported. Prints one JSON line: the medians over the runs.

  /usr/bin/python3 bench/peers/torch_gemm.py --threads 1 [--runs 20]
"""
import argparse
import json
import statistics
import time

import torch
import torch.nn.functional as F


def timed(fn, runs):
    for _ in range(3):
        fn()
    wall, cpu = [], []
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    return statistics.median(wall), statistics.median(cpu)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--m", type=int, default=257)
    p.add_argument("--n", type=int, default=1024)
    p.add_argument("--k", type=int, default=4096)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(a.m, a.k, generator=g)
    w = torch.randn(a.n, a.k, generator=g) / a.k ** 0.5
    xb, wb = x.to(torch.bfloat16), w.to(torch.bfloat16)
    with torch.no_grad():
        f32_ms, f32_cpu = timed(lambda: F.linear(x, w), a.runs)
        bf_ms, bf_cpu = timed(lambda: F.linear(xb, wb), a.runs)
    print(json.dumps(dict(peer="torch_gemm", torch=torch.__version__, threads=a.threads, m=a.m, n=a.n, k=a.k,
                          f32_ms=round(f32_ms, 3), f32_cpu_ms=round(f32_cpu, 3), bf16_ms=round(bf_ms, 3),
                          bf16_cpu_ms=round(bf_cpu, 3))), flush=True)


if __name__ == "__main__":
    main()
