"""The paper's Table 9 ablations as one job: each variant on several seeds, one table.

    iso-mj ablate --scenario navigation --agents 4 --seeds 3 --steps 200000 --out runs/ablate

Every (variant, seed) is an ordinary training run in ``<out>/<variant>/seed_<k>`` (config,
metrics.jsonl, summary.json, checkpoint); a run whose summary already holds the asked
budget is read back, not retrained, so a killed ablation picks up where it stopped. The
figure per run is its final greedy evaluation TSR; the table gives the mean and the 95%
t interval over seeds (``report.mean_ci``), beside the paper's navigation column (8
robots, 2000 episodes: a claim measured on its own worlds, not a target).
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from iso_mj.atomic import atomic_write
from iso_mj.provenance import provenance

__all__ = ["ABLATIONS", "VARIANTS", "Variant", "run_ablation"]

# --ablate NAME on `iso-mj train`: the learner settings that switch one component off.
ABLATIONS: dict[str, dict[str, Any]] = {
    "gain": {"gain": False},
    "attention": {"gain_attention": "mlp"},
    "iso": {"iso": False},
    "agea": {"agea": False},
}


@dataclass(frozen=True)
class Variant:
    name: str  # folder name
    label: str  # Table 9's row name
    overrides: dict[str, Any]
    paper_navigation: float  # Table 9, navigation column (TSR %, 8 robots)


VARIANTS: tuple[Variant, ...] = (
    Variant("complete", "Complete", {}, 89.6),
    Variant("no_gain", "w/o GAIN", ABLATIONS["gain"], 78.4),
    Variant("no_attention", "w/o Attention (GAIN w/ MLP)", ABLATIONS["attention"], 82.1),
    Variant("no_iso", "w/o ISO", ABLATIONS["iso"], 81.2),
    Variant("no_agea", "w/o AGEA", ABLATIONS["agea"], 83.7),
    Variant("one_head", "w/o Multi-Head (K = 1)", {"gain_heads": 1}, 85.1),
)


def _train_one(job: dict) -> dict:
    """One (variant, seed) run; a process of its own when jobs > 1 (so top-level and plain-data in/out)."""
    import torch

    from iso_mj.worlds import make_env
    from iso_mj.experiment.runner import train

    torch.set_num_threads(1)
    folder = Path(job["out"])
    summary_path = folder / "summary.json"
    if summary_path.is_file():
        done = json.loads(summary_path.read_text())
        if done.get("env_steps", 0) >= job["run"]["steps"]:
            return done
    world, n, env_over = job["world"], job["n_agents"], job["env"]
    has_checkpoint = (folder / "checkpoint.pt").is_file()
    return train(lambda i: make_env(world, n_agents=n, **env_over), job["learner"], job["run"],
                 job["learner_config"], out=folder, meta={"world": world, "n_agents": n},
                 resume=has_checkpoint, force=not has_checkpoint)  # killed before its first checkpoint: start over


def run_ablation(
    world: str,
    n_agents: int,
    seeds: int,
    steps: int,
    out: str | os.PathLike,
    learner: str = "iso_magcg",
    env_overrides: dict | None = None,
    run_overrides: dict | None = None,
    learner_overrides: dict | None = None,
    variants: tuple[Variant, ...] = VARIANTS,
    jobs: int = 1,
    on_run: Callable[[str, int, dict], None] | None = None,
) -> dict:
    """Train every variant on seeds 0..seeds-1 and write ablation.{md,json,png} in `out`."""
    if seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds}")
    out = Path(out)
    plan = []
    for v in variants:
        for seed in range(seeds):
            plan.append((v, seed, {
                "world": world, "n_agents": n_agents, "env": dict(env_overrides or {}), "learner": learner,
                "learner_config": {**(learner_overrides or {}), **v.overrides},
                "run": {**(run_overrides or {}), "steps": steps, "seed": seed},
                "out": str(out / v.name / f"seed_{seed}"),
            }))
    results: dict[str, dict[int, dict]] = {v.name: {} for v in variants}

    def record(v: Variant, seed: int, summary: dict) -> None:
        results[v.name][seed] = summary
        if on_run is not None:
            on_run(v.name, seed, summary)

    if jobs <= 1:
        for v, seed, job in plan:
            record(v, seed, _train_one(job))
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for (v, seed, _), summary in zip(plan, pool.map(_train_one, [job for *_, job in plan])):
                record(v, seed, summary)
    return write_report(out, world, n_agents, steps, variants, results)


def write_report(out: Path, world: str, n_agents: int, steps: int, variants: tuple[Variant, ...],
                 results: dict[str, dict[int, dict]]) -> dict:
    """ablation.json, ablation.md and ablation.png from the runs' summaries."""
    from iso_mj.experiment.report import markdown_table, mean_ci  # scipy: only when a report is written

    rows, table = [], {}
    complete = mean_ci([s.get("tsr") for s in results[variants[0].name].values()])
    for v in variants:
        runs = results[v.name]
        tsr = mean_ci([s.get("tsr") for s in runs.values()])
        sampled = mean_ci([s.get("tsr_sampled") for s in runs.values()])
        change = None if tsr.mean is None or complete.mean is None else tsr.mean - complete.mean
        table[v.name] = {"label": v.label, "overrides": v.overrides, "tsr": tsr.to_dict(),
                         "tsr_sampled": sampled.to_dict(), "change_vs_complete": change,
                         "per_seed": {str(k): s.get("tsr") for k, s in sorted(runs.items())},
                         "paper_navigation_tsr": v.paper_navigation / 100}
        rows.append([v.label, str(tsr), str(sampled), "-" if v is variants[0] or change is None else f"{change:+.3f}",
                     f"{v.paper_navigation / 100:.3f}"])
    report = {"world": world, "n_agents": n_agents, "steps": steps, "variants": table,
              "metric": "final greedy evaluation TSR per run; mean ± 95% t interval over seeds",
              "provenance": provenance()}
    head = (f"# Ablations (paper Table 9): {world}, {n_agents} robots, {steps:,} env steps, "
            f"{max(len(r) for r in results.values())} seeds\n\n")
    md = head + markdown_table(["variant", "TSR (greedy)", "TSR (sampled)", "change", "paper (navigation, n = 8)"], rows)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_write(out / "ablation.json") as f:
        f.write((json.dumps(report, indent=2) + "\n").encode())
    with atomic_write(out / "ablation.md") as f:
        f.write(md.encode())
    _plot(out / "ablation.png", variants, table, head.strip("# \n"))
    report["markdown"] = md
    return report


def _plot(path: Path, variants: tuple[Variant, ...], table: dict, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    xs = range(len(variants))
    means = [table[v.name]["tsr"]["mean"] or 0.0 for v in variants]
    errs = [[0.0, 0.0] if table[v.name]["tsr"]["ci95"] is None else
            [means[i] - table[v.name]["tsr"]["ci95"][0], table[v.name]["tsr"]["ci95"][1] - means[i]]
            for i, v in enumerate(variants)]
    ax.bar(xs, means, yerr=list(zip(*errs)), capsize=4, color="tab:blue", label="ours (95% t interval)")
    ax.scatter(xs, [v.paper_navigation / 100 for v in variants], marker="_", s=400, color="tab:red",
               label="paper, navigation n = 8 (claim)", zorder=3)
    ax.set_xticks(list(xs), [v.label for v in variants], rotation=20, ha="right", fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("final TSR")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_write(path) as f:
        fig.savefig(f, format="png", dpi=110)
    plt.close(fig)
