"""Learning benchmark (not a test): does ISO-MAGCG learn navigation with n = 4?

Criterion (issue 6): on each of 3 seeds, the final evaluation TSR of ISO-MAGCG is at
least the random policy's TSR + 0.5, within the stated env-step budget (one seed's run
under 30 minutes on the 2-core dev machine).

    .venv/bin/python tools/bench_learning.py                       # the stated budget
    .venv/bin/python tools/bench_learning.py --steps 4000 --eval-every 2000   # a quick look

Writes <out>/seed_<s>/ (the runner's run folders), <out>/curves.png (evaluation TSR and
return against env steps, the random policy as a line) and <out>/bench.json, and prints
a table with PASS/FAIL per seed.  Learner settings are Table 5 defaults except those in
BENCH_LEARNER (stated below and in bench.json); --set key=value overrides them, and
--set env.key=value sets a navigation config field (BENCH_ENV: the benchmark's env settings).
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

# The stated budget: 40k env steps (2 worlds).  Full-size Table 5 nets cost ~110-200 ms per
# update on the loaded 2-core dev machine (24k steps in ~9 min gave TSR 0.00 on the sparse
# reward), so the benchmark uses smaller nets (~30 ms per update) at one update of batch 128
# per 4 env steps (~10k updates; ~6 min per seed), and the potential-based progress shaping
# of navigation (reward_progress, off by default; Ng et al. 1999).  Measured (seed 0): with
# these settings eval ACR peaks at 20-40k steps and falls after (a 90k run ended at TSR 0.00);
# gamma 0.95 and one update per 2 steps were no better at 30k.
BUDGET_STEPS = 40_000
BENCH_LEARNER = {
    "update_every": 4.0,              # Table 5 gives none (ours: 1)
    "learning_starts": 2000,          # ours: 1000
    "batch_size": 128,                # Table 5: 256
    "actor_hidden": [128, 64],        # Table 5: [256, 128, 64]
    "critic_hidden": [128, 64],       # Table 5: [256, 128, 64]
    "gain_hidden": 64,                # Table 5: 128
    "gain_layers": 1,                 # Table 5: 3
    "entropy_coef": 0.05,             # ours: 0.01 (at 0.01 the actor collapsed to standing still)
}
BENCH_ENV: dict = {"reward_progress": 2.0}  # per metre of progress towards the target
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
    ap.add_argument("--eval-every", type=int, default=5_000)
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--num-envs", type=int, default=2)
    ap.add_argument("--out", default="runs/bench_learning")
    ap.add_argument("--set", action="append", default=[], help="learner key=value (YAML value)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    learner, env_cfg = dict(BENCH_LEARNER), dict(BENCH_ENV)
    for pair in args.set:
        k, _, v = pair.partition("=")
        if k.startswith("env."):
            env_cfg[k[4:]] = yaml.safe_load(v)
        else:
            learner[k] = yaml.safe_load(v)
    print(f"env: navigation n={N_AGENTS} {env_cfg or '(defaults)'}; learner (Table 5 except): {learner}")

    def factory(i: int):
        return make_env("navigation", n_agents=N_AGENTS, **env_cfg)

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
    (out / "bench.json").write_text(json.dumps({"random": rnd, "env": env_cfg, "learner": learner, "run": run,
                                                "results": {str(k): v for k, v in results.items()}}, indent=2))
    print(f"curves: {out / 'curves.png'}; details: {out / 'bench.json'}")
    return 0 if all(s["pass"] for s in results.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
