#!/usr/bin/python3
"""PyTorch CPU peer of the skeleton decoder: an OPT-350M-configured post-LN stack with Puppeteer's
sizes (24 layers, width 1024, 16 heads, ffn 4096, relu, vocabulary 131, head tied to the token table,
no project_in/out), random weights. Times the prefill of 257 prefix vectors and greedy decoding on a
preallocated KV cache, as bench_gemm_lowp's decoder cases do. Wall and process CPU times are both
reported (the CPU time is the fairer one when other processes share the cores).

  /usr/bin/python3 bench/peers/torch_decoder.py --threads 1 [--decode 24 --runs 3 --gemv --dtype bf16]

--gemv sends 1-row linears through torch.addmv (BLAS sgemv); Debian's OpenBLAS sgemm streams weights
much slower at M = 1, so both are worth a look. --dtype bf16 stores the weights in bf16 (what our
--precision bf16 does; torch computes in bf16 then). Prints one JSON line: the medians over the runs.
"""
import argparse
import json
import statistics
import time

import torch
import torch.nn.functional as F

USE_GEMV = False


def linear(x, w, b):
    if USE_GEMV and x.shape[0] == 1:
        return torch.addmv(b, w, x[0]).unsqueeze(0)
    return F.linear(x, w, b)


class Block:
    def __init__(self, d, ffn, heads, maxlen, dtype, gen):
        def mat(o, i):
            return (torch.randn(o, i, generator=gen) / i ** 0.5).to(dtype)

        def vec(n):
            return (0.02 * torch.randn(n, generator=gen)).to(dtype)

        self.heads, self.hd = heads, d // heads
        self.wq, self.wk, self.wv, self.wo = (mat(d, d) for _ in range(4))
        self.bq, self.bk, self.bv, self.bo = (vec(d) for _ in range(4))
        self.w1, self.b1, self.w2, self.b2 = mat(ffn, d), vec(ffn), mat(d, ffn), vec(d)
        self.ln1 = (torch.ones(d, dtype=dtype), torch.zeros(d, dtype=dtype))
        self.ln2 = (torch.ones(d, dtype=dtype), torch.zeros(d, dtype=dtype))
        self.k = torch.zeros(heads, maxlen, self.hd, dtype=dtype)
        self.v = torch.zeros(heads, maxlen, self.hd, dtype=dtype)

    def __call__(self, x, pos):
        t, d = x.shape
        q = linear(x, self.wq, self.bq).view(t, self.heads, self.hd).transpose(0, 1) * self.hd ** -0.5
        self.k[:, pos:pos + t] = linear(x, self.wk, self.bk).view(t, self.heads, self.hd).transpose(0, 1)
        self.v[:, pos:pos + t] = linear(x, self.wv, self.bv).view(t, self.heads, self.hd).transpose(0, 1)
        s = torch.bmm(q, self.k[:, :pos + t].transpose(1, 2))
        if t > 1:  # causal inside the new rows
            s = s + torch.full((t, pos + t), float("-inf"), dtype=s.dtype).triu(pos + 1)
        a = torch.bmm(torch.softmax(s, -1), self.v[:, :pos + t]).transpose(0, 1).reshape(t, d)
        x = F.layer_norm(x + linear(a, self.wo, self.bo), (d,), *self.ln1)
        return F.layer_norm(x + linear(F.relu(linear(x, self.w1, self.b1)), self.w2, self.b2), (d,), *self.ln2)


def main():
    global USE_GEMV
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--layers", type=int, default=24)
    ap.add_argument("--prefill", type=int, default=257)
    ap.add_argument("--decode", type=int, default=24)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--gemv", action="store_true")
    ap.add_argument("--dtype", choices=["fp32", "bf16"], default="fp32")
    a = ap.parse_args()
    USE_GEMV = a.gemv
    torch.set_num_threads(a.threads)
    dtype = torch.float32 if a.dtype == "fp32" else torch.bfloat16
    d, ffn, heads, vocab = 1024, 4096, 16, 131
    maxlen = a.prefill + a.decode + 1
    gen = torch.Generator().manual_seed(0)
    blocks = [Block(d, ffn, heads, maxlen, dtype, gen) for _ in range(a.layers)]
    emb = torch.randn(vocab, d, generator=gen).to(dtype)
    posemb = torch.randn(maxlen + 2, d, generator=gen).to(dtype)
    prefix = torch.randn(a.prefill, d, generator=gen).to(dtype)
    pre, step, pre_cpu, step_cpu = [], [], [], []
    with torch.inference_mode():
        for _ in range(a.runs + 1):  # the first run warms up and is not counted
            t0, c0 = time.perf_counter(), time.process_time()
            h = prefix + posemb[2:2 + a.prefill]
            for b in blocks:
                h = b(h, 0)
            tok = int(F.linear(h[-1:], emb).argmax())
            t1, c1 = time.perf_counter(), time.process_time()
            for i in range(a.decode):
                pos = a.prefill + i
                h = emb[tok:tok + 1] + posemb[pos + 2:pos + 3]
                for b in blocks:
                    h = b(h, pos)
                tok = int(F.linear(h, emb).argmax())
            t2, c2 = time.perf_counter(), time.process_time()
            pre.append((t1 - t0) * 1e3)
            step.append((t2 - t1) * 1e3 / a.decode)
            pre_cpu.append((c1 - c0) * 1e3)
            step_cpu.append((c2 - c1) * 1e3 / a.decode)
    pre, step, pre_cpu, step_cpu = pre[1:], step[1:], pre_cpu[1:], step_cpu[1:]
    print(json.dumps(dict(peer="torch_decoder", torch=torch.__version__, threads=a.threads, dtype=a.dtype,
                          gemv=a.gemv, layers=a.layers, prefill_ms=round(statistics.median(pre), 2),
                          ms_per_token=round(statistics.median(step), 3),
                          prefill_cpu_ms=round(statistics.median(pre_cpu), 2),
                          cpu_ms_per_token=round(statistics.median(step_cpu), 3))), flush=True)


if __name__ == "__main__":
    main()
