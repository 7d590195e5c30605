"""What each change bought: one learner's curves under several settings, mean over seeds.

    .venv/bin/python tools/plot_variants.py --algo mappo --threshold 0.8 \
        "shaping 0.5=results/bench_learning/collection_T128/collection-easy_n6" \
        "+ split=results/bench_learning/collection_split_v2/collection-easy_n6" \
        --out results/bench_learning/collection-easy_variants.png

Each ``LABEL=FOLDER`` is a `tools/bench_learning.py` world folder (``<out>/<world>_n<n>``);
the tool reads ``FOLDER/<algo>/seed_*/metrics.jsonl`` and draws, per label, the greedy
evaluation TSR (left) and the sampled one (right) against env steps: the mean over the seeds
that reached each evaluation, with the 95 % Student's t interval as a band (the project's
one interval, ``iso_mj.experiment.report.mean_ci``) and the seed count in the legend; a
hollow point is a mean over fewer seeds (a stopped or running run counts up to where it is). It only reads; nothing is trained.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from iso_mj.experiment.report import mean_ci  # noqa: E402


def curves(folder: Path, algo: str) -> dict[int, dict[int, dict]]:
    """{seed: {env_steps: evaluation record}} of every run of `algo` under `folder`."""
    out = {}
    for run in sorted((folder / algo).glob("seed_*")):
        metrics = run / "metrics.jsonl"
        if metrics.is_file():
            records = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()]
            out[int(run.name.removeprefix("seed_"))] = {r["env_steps"]: r for r in records if "tsr" in r}
    return out


def mean_band(runs: dict[int, dict[int, dict]], key: str) -> tuple[list[int], list[float], list[float], list[float], list[int]]:
    """Steps, mean, low, high and seed count of `key` over the seeds evaluated at each step."""
    steps = sorted({s for curve in runs.values() for s in curve})
    xs, mean, low, high, count = [], [], [], [], []
    for s in steps:
        values = [curve[s][key] for curve in runs.values() if s in curve and curve[s].get(key) is not None]
        if not values:
            continue
        ci = mean_ci(values)
        xs.append(s)
        mean.append(ci.mean)
        low.append(ci.mean if ci.low is None else ci.low)
        high.append(ci.mean if ci.high is None else ci.high)
        count.append(ci.n)
    return xs, mean, low, high, count


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("variants", nargs="+", help="LABEL=FOLDER, a bench_learning world folder per setting")
    ap.add_argument("--algo", default="mappo")
    ap.add_argument("--threshold", type=float, default=None, help="the TSR goal, drawn as a line")
    ap.add_argument("--title", default=None)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    variants = []
    for item in args.variants:
        label, sep, folder = item.rpartition("=")  # a label may hold "=", a folder rarely does
        if not sep or not label or not folder:
            ap.error(f"{item!r}: give LABEL=FOLDER")
        runs = curves(Path(folder), args.algo)
        if not runs:
            ap.error(f"{folder}: no {args.algo}/seed_*/metrics.jsonl there (a bench_learning world folder?)")
        variants.append((label, runs))

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    for (label, runs), color in zip(variants, plt.cm.viridis_r([i / max(len(variants) - 1, 1) for i in range(len(variants))])):
        for ax, key in zip(axes, ("tsr", "tsr_sampled")):
            xs, mean, low, high, count = mean_band(runs, key)
            ax.plot(xs, mean, color=color, lw=1.6, label=f"{label} ({len(runs)} seeds)")
            full = [c == len(runs) for c in count]  # hollow: a point some seeds have not reached yet
            ax.scatter([x for x, f in zip(xs, full) if f], [m for m, f in zip(mean, full) if f], color=color, s=12)
            ax.scatter([x for x, f in zip(xs, full) if not f], [m for m, f in zip(mean, full) if not f],
                       facecolors="none", edgecolors=color, s=16)
            ax.fill_between(xs, low, high, color=color, alpha=0.1, lw=0)
    for ax, what in zip(axes, ("greedy", "sampled")):
        if args.threshold is not None:
            ax.axhline(args.threshold, color="r", ls=":", lw=1)
        ax.set_title(f"{args.algo}: evaluation TSR ({what}), mean and 95% t interval over seeds", fontsize=10)
        ax.set_xlabel("env steps")
        ax.set_ylim(-0.03, 1.03)
        ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda x, _: f"{x / 1000:.0f}k"))
    axes[0].legend(fontsize=8, loc="upper left")
    if args.title:
        fig.suptitle(args.title, fontsize=11)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
