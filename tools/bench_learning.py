"""Learning benchmark (not a test): do MAPPO and IPPO (or ISO-MAGCG) learn a world?

Criterion (issue 11): MAPPO on navigation n = 4 (``reward_progress`` 2.0) reaches TSR >= 0.9
within 400k env steps on each of 3 seeds.  The headline TSR is the runner's greedy
evaluation (argmax / mean actions, ``eval_episodes`` fixed evaluation seeds); the
training TSR (sampled actions, the last ``--window`` training episodes) is reported
beside it.  For each learner it reports the env steps at which the criterion was first
met, the final TSR, and their mean with a 95% interval over seeds (Student's t,
``iso_mj.experiment.report.mean_ci``, where there are >= 2 seeds).

    .venv/bin/python tools/bench_learning.py                                # MAPPO and IPPO, 3 seeds, 400k
    .venv/bin/python tools/bench_learning.py --algos mappo --seeds 0 --steps 200000
    .venv/bin/python tools/bench_learning.py --algos iso_magcg --steps 40000   # ISO-MAGCG (BENCH_LEARNER below)
    .venv/bin/python tools/bench_learning.py --world defense --n 8 --algos mappo --seeds 0
    .venv/bin/python tools/bench_learning.py --aggregate-only                # re-read the runs, redraw
    .venv/bin/python tools/bench_learning.py --cost                          # time per act / update only
    .venv/bin/python tools/bench_learning.py --world mpe2:simple_spread_v4 --n 3 --algos mappo --seeds 0

Every (learner, seed) runs in its own process (``--jobs`` at a time; 1 by default on a
shared 2-core machine).  Writes under ``--out`` (results/bench_learning):
``<world>_n<n>/<algo>/seed_<s>/`` (the runner's run folder plus ``train_episodes.json``),
``<world>_n<n>/bench.json`` (settings, versions: mujoco, torch, git commit; per-seed and
aggregate figures) and ``<world>_n<n>/curves.png`` (evaluation and training TSR and
return against env steps, every learner and seed, the random policy as a line).
IPPO's mean evaluation result is written where ``experiment.metrics.independent_result_path``
looks (results/independent/<world>_n<n>.json, its "acr" = R_indep of the CE metric).
``--set key=value`` overrides a learner setting (YAML value) of every learner run,
``--set env.key=value`` an env setting on top of BENCH_ENV.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from iso_mj.cli import parse_overrides  # noqa: E402  (the CLI's reading of --set pairs)

# Per-learner settings on top of the learner's own defaults (stated in bench.json).
BENCH_LEARNER: dict[str, dict] = {
    "mappo": {},  # Table 6 / MAPPO-code defaults (iso_mj/learners/mappo.py)
    "ippo": {},
    "iso_magcg": {},  # the on-policy default: Table 5 nets on MAPPO's PPO (iso_mj/learners/iso_magcg.py)
    # Algorithm 1's replay core: full-size Table 5 nets cost ~110-200 ms per update on the 2-core
    # machine, so smaller nets at one update of batch 128 per 4 env steps (issue 6's settings);
    # since issue 12 its own defaults bring twin critics, tau 0.05 and critic masking; the twin
    # target at beta 0.25, not the min (the min under-estimated: iso_mj/learners/iso_magcg_replay.py).
    "iso_magcg_replay": {"update_every": 4.0, "learning_starts": 2000, "batch_size": 128, "actor_hidden": [128, 64],
                  "critic_hidden": [128, 64], "gain_hidden": 64, "gain_layers": 1, "entropy_coef": 0.05,
                         "twin_pessimism": 0.25},
}
# Per-world env settings: navigation uses the potential-based progress shaping (Ng et al. 1999).
BENCH_ENV: dict[str, dict] = {"navigation": {"reward_progress": 2.0}}
THRESHOLD = 0.9  # the default goal (issues 8, 12); --threshold for others (collection: 0.8 easy, 0.5 default)


def versions() -> dict:
    import mujoco
    import torch

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--", "iso_mj", "tools"], cwd=ROOT,
                                    capture_output=True, text=True).stdout.strip())
    except OSError:
        commit, dirty = None, None
    return {"mujoco": mujoco.__version__, "torch": torch.__version__, "numpy": np.__version__,
            "python": platform.python_version(), "git_commit": commit, "git_dirty": dirty,
            "machine": f"{platform.machine()}, {os.cpu_count()} cpus"}


def f2(x) -> str:
    return "n/a" if x is None else f"{x:.2f}"


def f1(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.1f}"


def _mean_or_none(values: list) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.mean(known)) if known else None


def parse_sets(pairs: list[str]) -> tuple[dict, dict]:
    """`--set` pairs (read as the CLI reads them) split into learner and ``env.`` keys."""
    learner, env = {}, {}
    for k, v in parse_overrides(pairs).items():
        (env if k.startswith("env.") else learner)[k.removeprefix("env.")] = v
    return learner, env


def settings(args) -> dict:
    over_l, over_e = parse_sets(args.set)
    env_cfg = {**BENCH_ENV.get(args.world, {}), **over_e}
    run = {"steps": args.steps, "num_envs": args.num_envs, "eval_every": args.eval_every,
           "eval_episodes": args.eval_episodes}
    learners = {a: {**BENCH_LEARNER.get(a, {}), **over_l} for a in args.algos}
    return {"world": args.world, "n_agents": args.n, "env": env_cfg, "run": run, "learners": learners,
            "discrete_actions": args.discrete_actions or None, "team_reward": args.team_reward}


def world_env(args, st: dict):
    """An iso-mj world by name, or a PettingZoo ParallelEnv of mpe2 as ``mpe2:<name>`` (N = --n)."""
    if args.world.startswith("mpe2:"):
        import importlib

        module = importlib.import_module(f"mpe2.{args.world.split(':', 1)[1]}")
        return module.parallel_env(N=args.n, **st["env"])
    from iso_mj.worlds import make_env

    env = make_env(args.world, n_agents=args.n, **st["env"])
    if args.discrete_actions:  # e.g. defense's Box (2,) as Discrete(9) for every learner
        from iso_mj.envs.wrappers import DiscretiseActions

        env = DiscretiseActions(env, args.discrete_actions)
    if args.team_reward:  # every robot paid the team's mean reward (issue 17's credit audit)
        from iso_mj.envs.wrappers import TeamReward

        env = TeamReward(env)
    return env


# ---------------------------------------------------------------------------
# One run (a child process)
# ---------------------------------------------------------------------------


def run_one(args, algo: str, seed: int, folder: Path) -> None:
    import torch

    torch.set_num_threads(1)
    from iso_mj.atomic import atomic_write
    from iso_mj.experiment.runner import Callback, train

    st = settings(args)

    class Recorder(Callback):
        def __init__(self):
            self.t0, self.episodes = time.time(), []
            self.start_steps, self.total_steps = 0, args.steps

        def on_start(self, info: dict) -> None:
            self.t0, self.start_steps, self.total_steps = time.time(), info["env_steps"], info["total_steps"]

        def on_episode(self, r: dict) -> None:
            self.episodes.append([r["env_steps"], r["return"], r["success"]])

        def on_eval(self, r: dict) -> None:
            save_episodes(self.episodes)  # at every evaluation, so a stopped run keeps its record
            recent = [e[2] for e in self.episodes[-args.window:] if e[2] is not None]
            train_tsr = float(np.mean(recent)) if recent else float("nan")
            elapsed = time.time() - self.t0
            done = r["env_steps"] - self.start_steps  # this process's steps (a resumed run starts past 0)
            left = elapsed / done * (self.total_steps - r["env_steps"]) if done > 0 else float("nan")
            print(f"  [{algo} seed {seed}] step {r['env_steps']:>7} ep {r['episodes']:>5} eval tsr {f2(r['tsr'])} "
                  f"(sampled {f2(r.get('tsr_sampled'))}) acr {r['acr']:8.1f} | train tsr {train_tsr:.2f} | "
                  f"ent {r.get('actor/entropy', float('nan')):.3f} ev {r.get('critic/explained_variance', float('nan')):.2f} "
                  f"({elapsed:5.0f} s, {done / max(elapsed, 1e-9):4.0f} steps/s, ~{left / 60:.0f} min left)",
                  flush=True)

    def factory(i: int):
        return world_env(args, st)

    episodes_path = folder / "train_episodes.json"
    t0 = time.time()

    def save_episodes(episodes: list) -> None:
        with atomic_write(episodes_path, "w") as f:
            json.dump({"wall_s": time.time() - t0, "episodes": episodes, "columns": ["env_steps", "return", "success"]}, f)

    rec = Recorder()
    # --resume: continue a run's checkpoint up to --steps (the runner checks it is the same run)
    resume = args.resume and (folder / "checkpoint.pt").is_file()
    if resume and episodes_path.is_file():
        # the run restarts from its checkpoint (its last evaluation): episodes after it come again
        evals = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines() if line.strip()]
        resumed_at = max((e["env_steps"] for e in evals if "eval" in e), default=0)
        rec.episodes = [e for e in json.loads(episodes_path.read_text())["episodes"] if e[0] <= resumed_at]
    train(factory, algo, {**st["run"], "seed": seed}, st["learners"][algo], out=folder,
          callbacks=[rec], meta={"world": args.world, "n_agents": args.n}, resume=resume, force=not resume)
    save_episodes(rec.episodes)


# ---------------------------------------------------------------------------
# Cost of the learner's calls (--cost)
# ---------------------------------------------------------------------------


def cost(args) -> dict:
    """Time per call of act (all B worlds at once), observe and update inside a real training
    run through the runner, beside the bare actor forward pass, in one process."""
    import torch

    torch.set_num_threads(1)
    from iso_mj.worlds import make_env
    from iso_mj.experiment.runner import Runner
    from iso_mj.learners.mappo import MAPPOConfig

    st = settings(args)
    out = {"world": args.world, "n_agents": args.n, "versions": versions(), "run": st["run"]}
    for algo in args.algos:
        B = args.num_envs
        steps = 3 * B * st["learners"][algo].get("rollout_length", MAPPOConfig().rollout_length) if algo in ("mappo", "ippo") else 4000
        runner = Runner(lambda i: world_env(args, st), algo,
                        {**st["run"], "steps": steps, "eval_every": 10 * steps, "eval_episodes": 1},
                        st["learners"][algo])
        learner = runner.learner
        times = {"act": [], "observe": [], "update": []}
        real = {k: getattr(learner, k) for k in times}
        probe: dict = {}

        def timed(name):
            def call(*a, **kw):
                t = time.perf_counter()
                r = real[name](*a, **kw)
                dt = time.perf_counter() - t
                if name == "act" and a[0].shape[0] == B and kw.get("explore", a[2] if len(a) > 2 else True):
                    times["act"].append(dt)
                    probe.setdefault("obs", a[0])
                elif name == "update" and r:
                    times["update"].append(dt)
                elif name == "observe":
                    times["observe"].append(dt)
                return r
            return call

        for k in times:
            setattr(learner, k, timed(k))
        summary = runner.run()
        row = {"num_envs": B, "env_steps": summary["env_steps"], "train_env_steps_per_s": summary["env_steps_per_s"],
               "act_us": 1e6 * float(np.median(times["act"])), "observe_us": 1e6 * float(np.median(times["observe"])),
               "updates": len(times["update"]), "update_ms": 1e3 * float(np.mean(times["update"])) if times["update"] else None}
        if times["update"]:
            row["update_us_per_env_step"] = 1e6 * float(np.sum(times["update"])) / summary["env_steps"]
        # The actor micro-benchmark feeds one robot's input: MAPPO's and IPPO's actor, not
        # MAT's decoder (which reads the whole team) nor the Q networks.
        if algo in ("mappo", "ippo") and "obs" in probe:
            with torch.no_grad():
                x = learner._actor_in(torch.as_tensor(probe["obs"]))
                h = torch.as_tensor(learner.initial_carry(len(x))) if learner.config.recurrent else None
                forward = (lambda: learner.actor.step(x, h)) if h is not None else (lambda: learner.actor(x))
                for _ in range(100):
                    forward()
                t = time.perf_counter()
                for _ in range(2000):
                    forward()
                row["actor_forward_us"] = 1e6 * (time.perf_counter() - t) / 2000
        out[algo] = row
        print(f"{algo}: " + ", ".join(f"{k} {v:,.1f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))
    return out


# ---------------------------------------------------------------------------
# Aggregation
# ---------------------------------------------------------------------------


def interval(values: list[float]) -> list[float] | None:
    """95% interval of the mean over seeds: Student's t (``iso_mj.experiment.report.mean_ci``,
    the project's one interval). A percentile bootstrap over three seeds is far too narrow,
    and it is what this tool printed before 2026-12-21. None under 2 values."""
    from iso_mj.experiment.report import mean_ci

    ci = mean_ci(values)
    return None if ci.low is None else [ci.low, ci.high]


def read_run(folder: Path, window: int, threshold: float = THRESHOLD) -> dict | None:
    """A run's figures; a run stopped before its budget (no summary.json) is read from its
    last evaluation and marked ``"finished": False``."""
    metrics = folder / "metrics.jsonl"
    lines = metrics.read_text().splitlines() if metrics.is_file() else []
    if not lines:
        return None
    evals = [json.loads(x) for x in lines]
    finished = (folder / "summary.json").is_file()
    if finished:
        summary = json.loads((folder / "summary.json").read_text())
    else:
        last = evals[-1]
        summary = {k: last.get(k) for k in ("tsr", "acr", "tsr_sampled", "acr_sampled", "env_steps", "updates")}
        summary["env_steps_per_s"] = None  # not known for a stopped run (JSON null, not NaN)
    eps = json.loads((folder / "train_episodes.json").read_text()) if (folder / "train_episodes.json").is_file() else {}
    episodes = eps.get("episodes", [])
    train_curve = []
    for e in evals:  # training TSR over the last `window` episodes before each evaluation
        recent = [s for step, _, s in episodes if step <= e["env_steps"] and s is not None][-window:]
        train_curve.append(float(np.mean(recent)) if recent else None)
    hit = next((e["env_steps"] for e in evals if (e["tsr"] or 0) >= threshold), None)
    hit_sampled = next((e["env_steps"] for e in evals if (e.get("tsr_sampled") or 0) >= threshold), None)
    hit_train = next((e["env_steps"] for e, t in zip(evals, train_curve) if (t or 0) >= threshold), None)
    return {
        "final_tsr": summary["tsr"], "final_acr": summary["acr"], "best_tsr": max((e["tsr"] or 0) for e in evals) if summary["tsr"] is not None else None,
        "final_tsr_sampled": summary.get("tsr_sampled"), "final_acr_sampled": summary.get("acr_sampled"),
        "final_train_tsr": train_curve[-1] if train_curve else None,
        "steps_to_threshold": hit, "steps_to_threshold_sampled": hit_sampled, "steps_to_threshold_train": hit_train,
        "env_steps": summary["env_steps"], "env_steps_per_s": summary["env_steps_per_s"], "updates": summary["updates"],
        "finished": finished,
        "wall_s": eps.get("wall_s"),
        "curve": [{"env_steps": e["env_steps"], "tsr": e["tsr"], "acr": e["acr"], "train_tsr": t,
                   "tsr_sampled": e.get("tsr_sampled"), "acr_sampled": e.get("acr_sampled"),
                   "entropy": e.get("actor/entropy"), "explained_variance": e.get("critic/explained_variance")}
                  for e, t in zip(evals, train_curve)],
    }


def aggregate(runs: dict[int, dict], steps: int) -> dict:
    """Over seeds: the end-of-budget figures of the finished runs only (a stopped run's last
    evaluation is not its budget's), and the first evaluation reaching the threshold of every
    run (a stopped run that reached it did reach it; one that did not is listed as stopped)."""
    done = {s: r for s, r in runs.items() if r["finished"]}
    finals = [r["final_tsr"] for r in done.values() if r["final_tsr"] is not None]
    hits = [r["steps_to_threshold"] for r in runs.values()]
    hits_s = [r["steps_to_threshold_sampled"] for r in runs.values()]
    sampled = [r["final_tsr_sampled"] for r in done.values() if r["final_tsr_sampled"] is not None]
    acrs = [r["final_acr"] for r in done.values()]
    return {
        "seeds": sorted(runs),
        "finished_seeds": sorted(done),
        "stopped_at": {s: r["env_steps"] for s, r in sorted(runs.items()) if not r["finished"]},
        "steps_to_threshold_per_seed": [runs[s]["steps_to_threshold"] for s in sorted(runs)],
        "passed": [s for s, r in runs.items() if r["steps_to_threshold"] is not None and r["steps_to_threshold"] <= steps],
        "passed_sampled": [s for s, r in runs.items()
                           if r["steps_to_threshold_sampled"] is not None and r["steps_to_threshold_sampled"] <= steps],
        "final_tsr_sampled_mean": float(np.mean(sampled)) if sampled else None,
        "final_tsr_sampled_ci95": interval(sampled),
        "steps_to_threshold_sampled_mean": float(np.mean(hits_s)) if all(h is not None for h in hits_s) else None,
        "steps_to_threshold_sampled_ci95": interval(hits_s) if all(h is not None for h in hits_s) else None,
        "final_tsr_mean": float(np.mean(finals)) if finals else None, "final_tsr_ci95": interval(finals),
        "final_train_tsr_mean": _mean_or_none([r["final_train_tsr"] or 0 for r in done.values()]),
        "final_acr_mean": _mean_or_none(acrs),
        "final_acr_ci95": interval(acrs),
        "steps_to_threshold_mean": float(np.mean(hits)) if all(h is not None for h in hits) else None,
        "steps_to_threshold_ci95": interval(hits) if all(h is not None for h in hits) else None,
        "env_steps_per_s_mean": _mean_or_none([r["env_steps_per_s"] for r in runs.values()]),
    }


def comparison_table(world: str, agg: dict, threshold: float = THRESHOLD) -> str:
    """Markdown: each learner's greedy and sampled TSR, ACR and CE (mean [95% t interval] over
    its seeds; TSR and CE in %), the seeds whose greedy TSR reached `threshold` and the first
    evaluation at which each did, with the paper's Table 7 figures for the world beside them."""
    from iso_mj.experiment.paper_tables import TABLE7_NOTE, table7_row

    def cell(mean, ci, scale=1.0, digits=1):
        if mean is None:
            return "n/a"
        text = f"{scale * mean:.{digits}f}"
        return text if ci is None else f"{text} [{scale * ci[0]:.{digits}f}, {scale * ci[1]:.{digits}f}]"

    def paper(row, key):
        return "" if row is None else f"{row[key][0]} ± {row[key][1]}"

    def reached(a):  # counted as `passed` is (within the budget), so the table and the printout agree
        stopped = a["stopped_at"]

        def first(seed, h):
            if h is not None:
                return f"{h / 1000:.0f}k"
            return f"stopped at {stopped[seed] / 1000:.0f}k" if seed in stopped else "never"

        firsts = ", ".join(first(s, h) for s, h in zip(a["seeds"], a["steps_to_threshold_per_seed"]))
        return f"{len(a['passed'])}/{len(a['seeds'])} ({firsts})"

    def seeds(a):
        stopped = a["stopped_at"]
        if not stopped:
            return str(len(a["seeds"]))
        where = ", ".join(f"seed {s} at {k / 1000:.0f}k" for s, k in stopped.items())
        return f"{len(a['seeds']) - len(stopped)} + {len(stopped)} stopped ({where})"

    lines = [f"| learner | seeds | TSR % (greedy) | TSR % (sampled) | ACR | CE % | greedy TSR >= {threshold} (first at) "
             "| paper TSR % | paper ACR | paper CE % |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for algo, a in agg.items():
        row = table7_row(world, algo)
        lines.append(
            f"| {algo} | {seeds(a)} | {cell(a['final_tsr_mean'], a['final_tsr_ci95'], 100)} "
            f"| {cell(a['final_tsr_sampled_mean'], a['final_tsr_sampled_ci95'], 100)} "
            f"| {cell(a['final_acr_mean'], a['final_acr_ci95'])} | {cell(a.get('ce'), a.get('ce_ci95'), 100)} "
            f"| {reached(a)} | {paper(row, 'tsr')} | {paper(row, 'acr')} | {paper(row, 'ce')} |")
    return "\n".join(lines) + (f"\n\nIntervals: Student's t over seeds. TSR, ACR and CE are the end-of-budget evaluations of "
                                f"the finished runs; a stopped run counts only in the threshold column. Paper columns: {TABLE7_NOTE}.")


def plot(path: Path, title: str, results: dict, random: dict | None, threshold: float = THRESHOLD) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import matplotlib.ticker
    except ImportError:
        print("matplotlib missing: no curves.png")
        return
    fig, axes = plt.subplots(1, 4, figsize=(20, 4.2))
    fixed = {"mappo": "tab:blue", "ippo": "tab:orange", "iso_magcg": "tab:green"}  # as in earlier figures
    others = iter(("tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray", "tab:olive", "tab:cyan"))
    colors = {algo: fixed.get(algo) or next(others, None) for algo in results}  # one colour a learner, all seeds
    keys = ("tsr", "tsr_sampled", "train_tsr", "acr")
    for algo, runs in results.items():
        # Each seed thin and faint; the mean over the seeds evaluated at each step thick, so
        # that eight learners x three seeds stay readable.
        by_step: dict[int, list[dict]] = {}
        for seed, r in sorted(runs.items()):
            xs = [c["env_steps"] for c in r["curve"]]
            for ax, key in zip(axes, keys):
                ax.plot(xs, [np.nan if c.get(key) is None else c[key] for c in r["curve"]],
                        color=colors.get(algo), alpha=0.25, lw=0.8)
            for c in r["curve"]:
                by_step.setdefault(c["env_steps"], []).append(c)
        xs = sorted(by_step)
        label = f"{algo} (mean of {len(runs)})" if len(runs) > 1 else algo
        for ax, key in zip(axes, keys):
            ys = [_mean_or_none([c.get(key) for c in by_step[x]]) for x in xs]
            ax.plot(xs, [np.nan if y is None else y for y in ys], color=colors.get(algo), lw=2.0, label=label)
    for ax in axes[:3]:
        ax.axhline(threshold, color="r", ls=":", lw=1, label=f"TSR {threshold}")
    if random:
        axes[0].axhline(random["tsr"] or 0, color="k", ls="--", lw=1, label="random")
        axes[3].axhline(random["acr"], color="k", ls="--", lw=1, label="random")
    for ax, t in zip(axes, ("evaluation TSR, greedy (headline)", "evaluation TSR, sampled actions",
                            "training TSR (sampled, recent episodes)", "evaluation return (ACR, greedy)")):
        ax.set_title(t)
        ax.set_xlabel("env steps")
        ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda x, _: f"{x / 1000:.0f}k"))
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def random_baseline(args: argparse.Namespace, st: dict, base: Path, poll_s: float = 2.0) -> dict:
    """The random policy's evaluation, shared by every invocation with this --out: read from
    base/random when it is there, else run. Two invocations started together into one --out
    (say, one per seed) do not race: the second waits for the first one's result."""
    from iso_mj.experiment.run_folder import RunFolderInUse
    from iso_mj.experiment.runner import train

    path = base / "random" / "summary.json"
    waiting = False
    while not path.is_file():  # it does not change between invocations
        try:
            return train(lambda i: world_env(args, st), "random",
                         {**st["run"], "steps": 1, "eval_every": 1, "seed": 0}, out=base / "random", force=True)
        except RunFolderInUse:
            if not waiting:
                print(f"waiting for another invocation's random-policy evaluation in {base / 'random'}")
                waiting = True
            time.sleep(poll_s)
    return json.loads(path.read_text())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--algos", nargs="+", default=["mappo", "ippo"], help="learners (iso-mj algos lists them)")
    ap.add_argument("--world", default="navigation", help="world or preset, e.g. collection-easy")
    ap.add_argument("--n", type=int, default=4, help="robots")
    ap.add_argument("--steps", type=int, default=400_000, help="env steps per run (the budget)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="one run per learner and seed")
    ap.add_argument("--eval-every", type=int, default=40_000, help="env steps between evaluations")
    ap.add_argument("--eval-episodes", type=int, default=20, help="episodes per evaluation, greedy and sampled each")
    ap.add_argument("--num-envs", type=int, default=8, help="worlds stepped together in training")
    ap.add_argument("--window", type=int, default=50, help="training episodes in the training TSR")
    ap.add_argument("--jobs", type=int, default=1, help="runs at once (one process each)")
    ap.add_argument("--out", default="results/bench_learning", help="runs go to <out>/<world>_n<n>/<algo>/seed_<s>")
    ap.add_argument("--independent-root", default=str(ROOT / "results"),
                    help="where IPPO's R_indep goes (<root>/independent/<world>_n<n>.json)")
    ap.add_argument("--set", action="append", default=[], help="learner key=value or env.key=value (YAML value)")
    ap.add_argument("--discrete-actions", type=int, default=0, metavar="K",
                    help="run every learner through DiscretiseActions(K) (Box worlds; 0 = the world's own actions)")
    ap.add_argument("--team-reward", action="store_true",
                    help="pay every robot the team's mean reward (envs.wrappers.TeamReward); runs go to <world>_n<n>_team")
    ap.add_argument("--resume", action="store_true",
                    help="continue each run from its checkpoint up to --steps (a stopped or shorter run)")
    ap.add_argument("--threshold", type=float, default=THRESHOLD,
                    help="the TSR goal the runs are scored against")
    ap.add_argument("--aggregate-only", action="store_true", help="only re-read the runs (finished or stopped) and redraw")
    ap.add_argument("--cost", action="store_true", help="only time act / observe / update (no training)")
    ap.add_argument("--child", help=argparse.SUPPRESS)  # "algo:seed": run one, in this process
    args = ap.parse_args()
    base = Path(args.out) / f"{args.world.replace(':', '_')}_n{args.n}{'_team' if args.team_reward else ''}"

    if args.child:
        algo, seed = args.child.split(":")
        run_one(args, algo, int(seed), base / algo / f"seed_{seed}")
        return 0

    if args.cost:
        base.mkdir(parents=True, exist_ok=True)
        (base / "cost.json").write_text(json.dumps(cost(args), indent=2) + "\n")
        print(f"details: {base / 'cost.json'}")
        return 0

    st = settings(args)
    print(f"{args.world} n={args.n} env {st['env'] or '(defaults)'}; run {st['run']}; learners {st['learners']}")
    base.mkdir(parents=True, exist_ok=True)
    if not args.aggregate_only:
        rnd = random_baseline(args, st, base)
        print(f"random policy: TSR {rnd['tsr']}, ACR {rnd['acr']:.1f} on {args.eval_episodes} episodes")
        jobs = [(a, s) for a in args.algos for s in args.seeds]
        passthrough = [x for x in sys.argv[1:]]
        running: list[subprocess.Popen] = []
        for algo, seed in jobs:
            while len(running) >= args.jobs:
                running = [p for p in running if p.poll() is None]
                time.sleep(1.0)
            running.append(subprocess.Popen([sys.executable, __file__, *passthrough, "--child", f"{algo}:{seed}"]))
        for p in running:
            p.wait()
    random = json.loads((base / "random" / "summary.json").read_text()) if (base / "random" / "summary.json").is_file() else None

    results: dict[str, dict[int, dict]] = {}
    for algo in args.algos:
        for seed in args.seeds:
            r = read_run(base / algo / f"seed_{seed}", args.window, args.threshold)
            if r is not None:
                results.setdefault(algo, {})[seed] = r
    agg = {a: aggregate(runs, args.steps) for a, runs in results.items()}

    print(f"\n{'algo':>9} {'seed':>4} {'eval TSR':>8} {'best':>5} {'sampled':>7} {'train TSR':>9} {'ACR':>8} "
          f"{'to ' + str(args.threshold):>8} {'sampled':>8} {'steps/s':>8} {'wall s':>7}")
    for algo, runs in results.items():
        for seed, r in sorted(runs.items()):
            hit = r["steps_to_threshold"]
            hs = r["steps_to_threshold_sampled"]
            print(f"{algo:>9} {seed:>4} {f2(r['final_tsr']):>8} {f2(r['best_tsr']):>5} {f2(r['final_tsr_sampled']):>7} "
                  f"{r['final_train_tsr'] or float('nan'):9.2f} {r['final_acr']:8.1f} {hit if hit is not None else 'never':>8} "
                  f"{hs if hs is not None else 'never':>8} {r['env_steps_per_s'] or float('nan'):8.0f} {r['wall_s'] or float('nan'):7.0f}")
        a = agg[algo]
        print(f"{algo:>9}  all: final TSR {f2(a['final_tsr_mean'])} {a['final_tsr_ci95']}; final ACR {f1(a['final_acr_mean'])} {a['final_acr_ci95']}; steps to {args.threshold}: "
              f"{a['steps_to_threshold_mean']} {a['steps_to_threshold_ci95']}; passed {len(a['passed'])}/{len(runs)} greedy, "
              f"{len(a['passed_sampled'])}/{len(runs)} sampled (final sampled TSR {a['final_tsr_sampled_mean']} "
              f"{a['final_tsr_sampled_ci95']})")

    if "ippo" in results and not args.world.startswith("mpe2:"):  # R_indep for CE: the mean IPPO evaluation result over seeds
        path = Path(args.independent_root) / "independent" / f"{args.world}_n{args.n}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        a = agg["ippo"]
        path.write_text(json.dumps({
            "learner": "ippo", "world": args.world, "n_agents": args.n, "acr": a["final_acr_mean"],
            "acr_ci95": a["final_acr_ci95"], "tsr": a["final_tsr_mean"], "seeds": a["seeds"],
            "per_seed": {str(s): {"acr": r["final_acr"], "tsr": r["final_tsr"]} for s, r in results["ippo"].items()},
            "env": st["env"], "run": st["run"], "learner_config": st["learners"].get("ippo", {}),
            "source": str(base / "ippo"), "versions": versions(),
            "note": "R_indep of the CE metric: greedy evaluation ACR of IPPO (decentralised values), mean over seeds",
        }, indent=2) + "\n")
        print(f"R_indep (IPPO ACR {a['final_acr_mean']:.1f}) -> {path}")
    if not args.world.startswith("mpe2:"):  # CE of every learner's mean ACR against the stored R_indep
        from iso_mj.experiment.metrics import cooperation_efficiency, load_independent_return

        r_indep = load_independent_return(args.world, args.n, args.independent_root)
        for algo, a in agg.items():
            a["r_indep"], a["ce"] = r_indep, cooperation_efficiency(a["final_acr_mean"], r_indep)
            ces = [cooperation_efficiency(r["final_acr"], r_indep) for r in results[algo].values() if r["finished"]]
            a["ce_ci95"] = interval(ces)  # None without R_indep: every per-seed CE is None
            print(f"{algo:>9}  CE against R_indep {r_indep}: {a['ce']}")

    table = comparison_table(args.world, agg, args.threshold)
    print("\n" + table)
    (base / "comparison.md").write_text(
        f"# {args.world} n = {args.n}, {args.steps:,} env steps, seeds {args.seeds}\n\n{table}\n")

    title = f"{args.world} n={args.n}, {args.steps:,} env steps, env {st['env']}"
    plot(base / "curves.png", title, results, random, args.threshold)
    (base / "bench.json").write_text(json.dumps({
        "settings": st, "threshold": args.threshold, "criterion": f"greedy evaluation TSR >= {args.threshold} within {args.steps} env steps (headline); sampled actions beside it",
        "versions": versions(), "random": random, "aggregate": agg,
        "results": {a: {str(s): r for s, r in runs.items()} for a, runs in results.items()},
    }, indent=2) + "\n")
    print(f"curves: {base / 'curves.png'}; details: {base / 'bench.json'}")
    ok = all(len(agg[a]["passed"]) == len(results[a]) for a in agg if a == "mappo")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
