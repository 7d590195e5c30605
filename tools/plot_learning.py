"""One PNG of learning curves across worlds, from `tools/bench_learning.py` folders.

    .venv/bin/python tools/plot_learning.py results/bench_learning/navigation_n4 \
        results/bench_learning/navigation_n8 results/bench_learning/collection-easy_n6 \
        results/bench_learning/defense_n8 --out results/bench_learning/overview.png

One column per folder (a world and team size), two rows: evaluation TSR against env steps
(greedy solid, sampled dashed; every learner and seed in that folder's bench.json) and the
evaluation return (ACR, greedy), with the random policy's return as a black line.  It only
reads what bench_learning wrote (``bench.json``: its ``results`` and ``random``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402

COLORS = {"mappo": "tab:blue", "ippo": "tab:orange", "iso_magcg": "tab:green", "iso_magcg_replay": "tab:olive",
          "qmix": "tab:red", "qtran": "tab:purple", "maddpg": "tab:brown", "coma": "tab:pink", "mat": "tab:gray",
          "roma": "tab:cyan"}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path, help="bench_learning world folders (holding bench.json)")
    ap.add_argument("--out", type=Path, default=Path("results/bench_learning/overview.png"))
    args = ap.parse_args()
    benches = []
    for folder in args.folders:
        path = folder / "bench.json"
        if not path.is_file():
            ap.error(f"{path} does not exist: run tools/bench_learning.py for that world first")
        benches.append((folder, json.loads(path.read_text())))

    fig, axes = plt.subplots(2, len(benches), figsize=(5 * len(benches), 7.5), squeeze=False)
    for col, (folder, bench) in enumerate(benches):
        st = bench["settings"]
        top, bottom = axes[0, col], axes[1, col]
        for algo, runs in bench["results"].items():
            for i, (seed, r) in enumerate(sorted(runs.items())):
                xs = [c["env_steps"] for c in r["curve"]]
                color = COLORS.get(algo)
                label = f"{algo} ({len(runs)} seed{'s' if len(runs) > 1 else ''})" if i == 0 else None
                top.plot(xs, [c["tsr"] for c in r["curve"]], color=color, lw=1.3, marker="o", ms=3, label=label)
                top.plot(xs, [c.get("tsr_sampled") for c in r["curve"]], color=color, lw=1.0, ls="--", alpha=0.7)
                bottom.plot(xs, [c["acr"] for c in r["curve"]], color=color, lw=1.3, marker="o", ms=3, label=label)
        top.axhline(bench.get("threshold", 0.9), color="r", ls=":", lw=1)
        if bench.get("random"):
            bottom.axhline(bench["random"]["acr"], color="k", ls="--", lw=1, label="random")
        name = f"{st['world']} n={st['n_agents']}"
        if st.get("discrete_actions"):
            name += f", Discrete({st['discrete_actions']})"
        top.set_title(f"{name}\nTSR (greedy solid, sampled dashed)", fontsize=10)
        bottom.set_title(f"{name}: evaluation return (greedy)", fontsize=10)
        top.set_ylim(-0.03, 1.03)
        for ax in (top, bottom):
            ax.set_xlabel("env steps")
            ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda x, _: f"{x / 1000:.0f}k"))
            ax.legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
