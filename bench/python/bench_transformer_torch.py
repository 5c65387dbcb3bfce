#!/usr/bin/env python3
"""PyTorch reference for the winch transformer's speed (bench/README.md).

The paper's lightweight model: per-step token [u_t (12), l_t (3)] = 15 values -> Linear to
d_model 70, learned time-step embedding (100 steps), one pre-norm block with 7-head causal
self-attention and a 70-100-70 feed-forward layer, final LayerNorm, Linear to 3 lengths.
Batch 50, context 50, AdamW lr 1e-4, MSE on every position.

Prints ONE JSON line: training sequences/s (median of reps) and single-decision latency
(batch 1, 50-step context, no grad), for the thread count given.

  python bench_transformer_torch.py [--threads 1] [--reps 5] [--seconds 3]
"""
import argparse
import json
import statistics
import time

import torch
import torch.nn as nn

TOKEN, D, HEADS, FFN, OUT, CTX, STEPS = 15, 70, 7, 100, 3, 50, 100


class Winch(nn.Module):
    def __init__(self):
        super().__init__()
        self.embed = nn.Linear(TOKEN, D)
        self.time = nn.Embedding(STEPS, D)
        self.ln1 = nn.LayerNorm(D)
        self.attn = nn.MultiheadAttention(D, HEADS, batch_first=True)
        self.ln2 = nn.LayerNorm(D)
        self.ffn = nn.Sequential(nn.Linear(D, FFN), nn.ReLU(), nn.Linear(FFN, D))
        self.ln_f = nn.LayerNorm(D)
        self.head = nn.Linear(D, OUT)
        mask = torch.triu(torch.ones(CTX, CTX, dtype=torch.bool), diagonal=1)
        self.register_buffer("mask", mask)

    def forward(self, tokens, steps):
        x = self.embed(tokens) + self.time(steps)
        h = self.ln1(x)
        a, _ = self.attn(h, h, h, attn_mask=self.mask, need_weights=False)
        x = x + a
        x = x + self.ffn(self.ln2(x))
        return self.head(self.ln_f(x))


def timed(fn, seconds):
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn()
        n += 1
    return n / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--batch", type=int, default=50)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = Winch()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    x = torch.randn(args.batch, CTX, TOKEN)
    steps = torch.arange(CTX).repeat(args.batch, 1)
    y = torch.randn(args.batch, CTX, OUT)

    def train_step():
        opt.zero_grad(set_to_none=True)
        loss = ((model(x, steps) - y) ** 2).mean()
        loss.backward()
        opt.step()

    x1, s1 = x[:1], steps[:1]

    def decide():
        with torch.no_grad():
            model(x1, s1)[:, -1]

    for _ in range(20):
        train_step()
        decide()
    train = [timed(train_step, args.seconds) * args.batch for _ in range(args.reps)]
    infer = [1e6 / timed(decide, args.seconds) for _ in range(args.reps)]
    print(json.dumps({
        "bench": "winch_transformer_torch",
        "threads": args.threads,
        "batch": args.batch,
        "params": sum(p.numel() for p in model.parameters()),
        "train_sequences_per_s": round(statistics.median(train), 1),
        "train_sequences_per_s_runs": [round(v, 1) for v in train],
        "decision_latency_us": round(statistics.median(infer), 1),
        "decision_latency_us_runs": [round(v, 1) for v in infer],
        "torch": torch.__version__,
    }))


if __name__ == "__main__":
    main()
