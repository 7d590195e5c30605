"""Forward + backward time of one GAIN step at N = 10, 100, 1000 agents: dense vs sparse vs hierarchical.

    python tools/bench_gain.py                  # batch 32, Table 5 sizes, 1 CPU thread
    python tools/bench_gain.py --sizes 10 100 --repeats 3

One "step" is forward_step on (B, N, d_obs) plus backward of the summed
logits.  Agents are placed uniformly at constant density (arena side
sqrt(N) * 2 m), so radius neighbourhoods keep their size as N grows.  Times
are medians over ``--repeats`` runs after one warm-up, printed with their ratio
to N = 10 of the same variant; the goal (issue 5) is sparse growing <= 15x
from N = 100 to 1000, where dense grows ~100x.

Dense attention needs B * N^2 * (3 * edge_hidden + ~6 * K * L) floats; when
that estimate is above ``--mem-limit-gb`` the dense step is measured on a
smaller batch and scaled linearly to the full batch (marked "*"): the work
is independent per batch row, so this is an extrapolation, not a measurement.

``--malloc-heap`` re-runs the script with glibc told to serve large blocks
from its heap (MALLOC_MMAP_THRESHOLD_ etc.).  By default glibc gives every
block over 32 MB a fresh mmap whose page faults, on some virtual machines,
cost more than the arithmetic at N = 1000; the flag separates the two.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time

import torch

from iso_mj.models.gain import GAIN, GAINConfig


def dense_bytes(cfg: GAINConfig, B: int, N: int) -> float:
    per_pair = (3 * cfg.edge_hidden if cfg.edge_bias else 0) + 6 * cfg.heads * cfg.layers
    return 4.0 * B * N * N * per_pair


def time_step(model: GAIN, B: int, N: int, d_obs: int, repeats: int, device: torch.device, seed: int = 0) -> float:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(B, N, d_obs, generator=g).to(device)
    pos = (torch.rand(B, N, 2, generator=g) * 2 * math.sqrt(N)).to(device)
    hid = torch.randn(B, N, model.config.hidden, generator=g).to(device)

    def step():
        model.zero_grad(set_to_none=True)
        out = model.forward_step(obs, hid, positions=pos)
        out.logits.sum().backward()
        if device.type == "cuda":
            torch.cuda.synchronize()

    step()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        step()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 1000])
    ap.add_argument("--kinds", nargs="+", default=["dense", "sparse", "hierarchical"])
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--obs-dim", type=int, default=16)
    ap.add_argument("--hidden", type=int, default=128)
    ap.add_argument("--heads", type=int, default=4)
    ap.add_argument("--layers", type=int, default=3)
    ap.add_argument("--sparse-k", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--mem-limit-gb", type=float, default=3.0)
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads (1 for stable ratios)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--malloc-heap", action="store_true", help="re-exec with glibc large blocks kept on the heap")
    args = ap.parse_args()
    tuned = "MALLOC_MMAP_THRESHOLD_" in os.environ
    if args.malloc_heap and not tuned:
        env = dict(os.environ, MALLOC_MMAP_THRESHOLD_=str(2**32), MALLOC_TRIM_THRESHOLD_=str(2**36),
                   MALLOC_TOP_PAD_=str(2**30))
        os.execve(sys.executable, [sys.executable, *sys.argv], env)

    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    print(f"GAIN forward+backward, one step, batch {args.batch}, hidden {args.hidden}, K={args.heads}, "
          f"L={args.layers}, sparse k={args.sparse_k}, hierarchical g=round(sqrt(N)); device {device}, "
          f"threads {torch.get_num_threads()}, torch {torch.__version__}, "
          f"malloc {'heap-tuned' if tuned else 'glibc default'}")
    results: dict[str, dict[int, float]] = {}
    notes: list[str] = []
    print(f"{'variant':<13}{'N':>6}{'time [ms]':>14}{'x N=10':>10}")
    for kind in args.kinds:
        cfg = GAINConfig(obs_dim=args.obs_dim, n_intents=5, hidden=args.hidden, heads=args.heads,
                         layers=args.layers, attention=kind, sparse_k=args.sparse_k)
        torch.manual_seed(0)
        model = GAIN(cfg).to(device)
        results[kind] = {}
        for N in args.sizes:
            B, scale, mark = args.batch, 1.0, ""
            if kind == "dense":
                need = dense_bytes(cfg, B, N) / 2**30
                if need > args.mem_limit_gb:
                    B = max(1, int(args.batch * args.mem_limit_gb / need))
                    scale, mark = args.batch / B, "*"
                    notes.append(f"* dense N={N}: ~{need:.1f} GB at batch {args.batch}; measured at batch {B}, "
                                 f"scaled x{scale:.0f}")
            reps = args.repeats if N < 1000 else max(2, args.repeats // 2)
            t = time_step(model, B, N, args.obs_dim, reps, device) * scale
            results[kind][N] = t
            base = results[kind].get(args.sizes[0])
            ratio = t / base if base else float("nan")
            print(f"{kind:<13}{N:>6}{t * 1e3:>13.1f}{mark:1}{ratio:>10.1f}", flush=True)
    for n in notes:
        print(n)
    if 100 in args.sizes and 1000 in args.sizes:
        print("growth from N=100 to N=1000:")
        for kind, r in results.items():
            g = r[1000] / r[100]
            goal = "  (goal <= 15x: " + ("met" if g <= 15 else "NOT met") + ")" if kind == "sparse" else ""
            print(f"  {kind:<13}{g:7.1f}x{goal}")


if __name__ == "__main__":
    main()
