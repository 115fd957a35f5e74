"""Cost of one training step on this machine: s/step, frames/s, GFLOP/s, and where the time goes.

python benchmarks/train_step.py [--preset cpu] [--model clasp] [--batch 16] [--steps 10] [--threads 0]
Prints JSON; --profile adds the top operators by CPU time.
"""

import argparse
import json
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

from clasp_cli.model.clasp import CLASP
from clasp_cli.model.config import build_config

PEAK_GFLOPS = 180.0  # 2 cores × AVX2 FMA fp32, measured with a matrix-product loop on this machine


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--model", default="clasp", choices=["clasp", "baseline"])
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    cfg, tcfg = build_config(args.preset, args.model)
    torch.manual_seed(0)
    model = CLASP(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=tcfg.lr)
    x = torch.rand(args.batch, cfg.seq_len, 3, cfg.image_size, cfg.image_size)

    def step() -> None:
        loss, _ = model.loss(x, n_cond=cfg.n_cond)
        opt.zero_grad()
        loss.backward()
        opt.step()

    for _ in range(2):
        step()
    with FlopCounterMode(display=False) as fc:
        step()
    flops = fc.get_total_flops()
    times = []
    for _ in range(args.steps):
        t0 = time.perf_counter()
        step()
        times.append(time.perf_counter() - t0)
    s = sorted(times)[len(times) // 2]
    out = {
        "preset": args.preset,
        "model": args.model,
        "batch": args.batch,
        "threads": torch.get_num_threads(),
        "params": sum(p.numel() for p in model.parameters()),
        "s_per_step_median": round(s, 4),
        "frames_per_s": round(args.batch * cfg.seq_len / s, 1),
        "gflop_per_step": round(flops / 1e9, 2),
        "gflop_per_s": round(flops / 1e9 / s, 1),
        "fraction_of_peak": round(flops / 1e9 / s / PEAK_GFLOPS, 3),
    }
    if args.profile:
        with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
            step()
        total = sum(e.self_cpu_time_total for e in prof.key_averages())
        top = sorted(prof.key_averages(), key=lambda e: -e.self_cpu_time_total)[:12]
        out["profile_self_cpu_share"] = {e.key: round(e.self_cpu_time_total / total, 3) for e in top}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
