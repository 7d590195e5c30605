"""Learning benchmark (not a test): does ISO-MAGCG learn navigation with n = 4?

Criterion (issue 6): on each of 3 seeds, the final evaluation TSR of ISO-MAGCG is at
least the random policy's TSR + 0.5, within the stated env-step budget (one seed's run
under 30 minutes on the 2-core dev machine).

    .venv/bin/python tools/bench_learning.py                       # the stated budget
    .venv/bin/python tools/bench_learning.py --steps 4000 --eval-every 2000   # a quick look

Writes <out>/seed_<s>/ (the runner's run folders), <out>/curves.png (evaluation TSR and
return against env steps, the random policy as a line) and <out>/bench.json, and prints
a table with PASS/FAIL per seed.  Learner settings are Table 5 defaults except those in
BENCH_LEARNER (stated below and in bench.json); --set key=value overrides them.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from iso_mj.envs import make_env  # noqa: E402
from iso_mj.experiment.runner import Callback, train  # noqa: E402

# The stated budget: 100k env steps (2 worlds, one gradient update of batch 256 per 8 env
# steps: 12.5k updates).  Measured on the 2-core dev machine under load from other jobs:
# ~110 ms per full-size update, so one seed takes ~25 min; one update per 4 steps did not fit.
BUDGET_STEPS = 100_000
BENCH_LEARNER = {"update_every": 8.0, "learning_starts": 2000}
N_AGENTS = 4


class Printer(Callback):
    def __init__(self, label: str):
        self.label, self.t0 = label, time.time()

    def on_eval(self, r: dict) -> None:
        print(f"  [{self.label}] step {r['env_steps']:>7} ep {r['episodes']:>5} tsr {r['tsr']:.2f} "
              f"acr {r['acr']:8.1f} intent {r['intent_accuracy'] or float('nan'):.2f} "
              f"q {r.get('critic/q_mean', float('nan')):7.2f} ({time.time() - self.t0:5.0f} s)", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=BUDGET_STEPS)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--eval-every", type=int, default=10_000)
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--num-envs", type=int, default=2)
    ap.add_argument("--out", default="runs/bench_learning")
    ap.add_argument("--set", action="append", default=[], help="learner key=value (YAML value)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    learner = dict(BENCH_LEARNER)
    for pair in args.set:
        k, _, v = pair.partition("=")
        learner[k] = yaml.safe_load(v)

    def factory(i: int):
        return make_env("navigation", n_agents=N_AGENTS)

    run = {"steps": args.steps, "num_envs": args.num_envs, "eval_every": args.eval_every,
           "eval_episodes": args.eval_episodes}
    # The random policy on the same evaluation protocol (seed 0's evaluation episodes).
    rnd = train(factory, "random", {**run, "steps": 1, "eval_every": 1, "seed": 0}, out=out / "random")
    random_tsr = rnd["tsr"] or 0.0
    print(f"random policy: TSR {random_tsr:.2f}, ACR {rnd['acr']:.1f} on {args.eval_episodes} episodes")

    results = {}
    for seed in args.seeds:
        t0 = time.time()
        s = train(factory, "iso_magcg", {**run, "seed": seed}, learner, out=out / f"seed_{seed}",
                  callbacks=[Printer(f"seed {seed}")], meta={"world": "navigation", "n_agents": N_AGENTS})
        s["wall_s"] = time.time() - t0
        lines = (out / f"seed_{seed}" / "metrics.jsonl").read_text().splitlines()
        s["curve"] = [{k: json.loads(x).get(k) for k in ("env_steps", "tsr", "acr", "intent_accuracy")} for x in lines]
        s["pass"] = (s["tsr"] or 0.0) >= random_tsr + 0.5
        results[seed] = s

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 3, figsize=(15, 4))
        for seed, s in results.items():
            xs = [c["env_steps"] for c in s["curve"]]
            for ax, key in zip(axes, ("tsr", "acr", "intent_accuracy")):
                ax.plot(xs, [c[key] if c[key] is not None else float("nan") for c in s["curve"]], label=f"seed {seed}")
        axes[0].axhline(random_tsr, color="k", ls="--", label="random")
        axes[0].axhline(random_tsr + 0.5, color="r", ls=":", label="random + 0.5")
        axes[1].axhline(rnd["acr"], color="k", ls="--", label="random")
        for ax, title in zip(axes, ("evaluation TSR", "evaluation return (ACR)", "intention accuracy")):
            ax.set_title(title)
            ax.set_xlabel("env steps")
            ax.legend()
        fig.suptitle(f"ISO-MAGCG, navigation n={N_AGENTS}, {args.steps} env steps")
        fig.tight_layout()
        fig.savefig(out / "curves.png", dpi=100)
    except ImportError:
        print("matplotlib missing: no curves.png")

    print(f"\n{'seed':>4} {'TSR':>5} {'ACR':>8} {'intent':>6} {'steps/s':>8} {'wall s':>7}  result "
          f"(criterion: TSR >= {random_tsr:.2f} + 0.5)")
    for seed, s in results.items():
        print(f"{seed:>4} {s['tsr']:5.2f} {s['acr']:8.1f} {s['intent_accuracy'] or float('nan'):6.2f} "
              f"{s['env_steps_per_s']:8.1f} {s['wall_s']:7.0f}  {'PASS' if s['pass'] else 'FAIL'}")
    (out / "bench.json").write_text(json.dumps({"random": rnd, "learner": learner, "run": run,
                                                "results": {str(k): v for k, v in results.items()}}, indent=2))
    print(f"curves: {out / 'curves.png'}; details: {out / 'bench.json'}")
    return 0 if all(s["pass"] for s in results.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
