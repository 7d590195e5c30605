"""Training throughput through the one rollout layer, measured side by side in one run.

    python tools/bench_train.py                       # navigation n = 4 and n = 20, T = 1 and 2
    python tools/bench_train.py --agents 4 --threads 1 2 --repeats 3

For each (n, T) it times, in interleaved rounds (best of --repeats, so that a burst of load
on the shared machine hits every figure alike):

  env      the env alone: K worlds stepped by a bare loop (random actions, env.step and
           env.state(), nothing else), one process: what the engine's overhead is measured on
  random   `iso-mj train --algo random` (Runner + Rollout, K worlds, T workers)
  <algo>   `iso-mj train --algo mappo` (or --algo), the same engine and worlds

and prints env steps/s (training only: Runner's env_steps / train seconds, evaluation not
counted) and the learner's share as <algo> / random.  The engine's own cost per world-step
is measured apart, in CPU time on null worlds (navigation's shapes, a step that costs
nothing): a bare dict loop against the same steps through Rollout.step.  Goal of issue 11: MAPPO on
navigation n = 4 at >= 3,200 env steps/s on this 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "disable")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from iso_mj import make_env  # noqa: E402
from iso_mj.experiment.runner import Runner  # noqa: E402


def bare_env_steps_per_s(n: int, K: int, steps: int, seed: int = 0) -> float:
    """K worlds stepped in a plain loop: random actions, env.step, env.state()."""
    envs = [make_env("navigation", n_agents=n) for _ in range(K)]
    rng = np.random.default_rng(seed)
    for k, e in enumerate(envs):
        e.reset(seed=seed + k)
    done = 0
    t0 = time.perf_counter()
    while done < steps:
        for k, e in enumerate(envs):
            if not e.agents:
                e.reset(seed=seed + done + k)
            a = rng.integers(0, 5, size=len(e.agents))
            e.step(dict(zip(e.agents, a)))
            e.state()
            done += 1
    return done / (time.perf_counter() - t0)


class _NullWorld:
    """A world with navigation's shapes (n robots, 31 observations, labels, a state) whose step
    costs almost nothing: what the engine adds per world-step, without physics noise."""

    intents = ("Navigate", "Avoid", "Wait", "Replan")

    def __init__(self, n: int, length: int = 200):
        import gymnasium

        self.possible_agents = [f"robot_{i}" for i in range(n)]
        self._obs_space = gymnasium.spaces.Box(-2.0, 2.0, (31,), np.float32)
        self._act_space = gymnasium.spaces.Discrete(5)
        self.state_space = gymnasium.spaces.Box(-2.0, 2.0, (8 * n,), np.float32)
        self._obs, self._state, self.length = np.zeros((n, 31), np.float32), np.zeros(8 * n, np.float32), length
        self.agents, self.episode_stats = [], {}

    def observation_space(self, agent):
        return self._obs_space

    def action_space(self, agent):
        return self._act_space

    def reset(self, seed=None, options=None):
        self.agents, self.t, self.episode_stats = list(self.possible_agents), 0, {"return": 0.0, "success": 0.0}
        return dict(zip(self.agents, self._obs)), {a: {"intent": 0} for a in self.agents}

    def step(self, actions):
        agents = self.agents
        np.asarray([actions[a] for a in agents])
        self.t += 1
        end = self.t >= self.length
        out = (dict(zip(agents, self._obs)), dict.fromkeys(agents, 0.1), dict.fromkeys(agents, False),
               dict.fromkeys(agents, end), {a: {"intent": 0} for a in agents})
        if end:
            self.agents = []
        return out

    def state(self):
        return self._state.copy()


def engine_overhead_us(n: int, K: int, steps: int = 1500, rounds: int = 3) -> tuple[float, float]:
    """(bare loop, engine) CPU microseconds per world-step on null worlds (process time, so that
    other processes on the machine do not count)."""
    from iso_mj.rollout import Rollout, WorldSeeds

    actions = np.random.default_rng(0).integers(0, 5, size=(steps, K, n))
    envs = [_NullWorld(n) for _ in range(K)]
    for e in envs:
        e.reset()
    rollout = Rollout([_NullWorld(n) for _ in range(K)], seeder=WorldSeeds([np.random.default_rng(k) for k in range(K)]))
    rollout.start()

    def bare() -> float:
        t0 = time.process_time()
        for s in range(steps):
            for k, e in enumerate(envs):
                if not e.agents:
                    e.reset()
                e.step(dict(zip(e.agents, actions[s, k])))
                e.state()
        return (time.process_time() - t0) / (steps * K) * 1e6

    def engine() -> float:
        t0 = time.process_time()
        for s in range(steps):
            rollout.step(actions[s])
        return (time.process_time() - t0) / (steps * K) * 1e6

    b, e = min(bare() for _ in range(rounds)), min(engine() for _ in range(rounds))
    return b, e


def train_steps_per_s(algo: str, n: int, K: int, T: int, steps: int, learner_cfg: dict | None = None) -> dict:
    """One short training run (no evaluation until the end); training env steps/s and the
    rollout's own figures."""
    runner = Runner(lambda i: make_env("navigation", n_agents=n), algo,
                    {"steps": steps, "num_envs": K, "threads": T, "eval_every": 10**9, "eval_episodes": 1},
                    learner_cfg)
    s = runner.run()
    st = runner.rollout.stats
    return {"steps_per_s": s["env_steps_per_s"], "rollout_s": st.seconds, "env_s": st.env_seconds,
            "steps": st.steps, "updates": s["updates"]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--agents", type=int, nargs="+", default=[4, 20])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--algo", nargs="+", default=None,
                   help="Learners to time side by side (default: mappo if it exists, else random), e.g. mappo iso_magcg.")
    p.add_argument("--steps", type=int, default=None, help="Env steps per timed run (default 8192 at n = 4, 4096 at n = 20).")
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--json", default=None, help="Also write the figures to this JSON file.")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    algos = args.algo
    if algos is None:
        from iso_mj.learners.base import _MODULES

        algos = ["mappo" if "mappo" in _MODULES else "random"]
    K = args.num_envs
    results = []
    for n in args.agents:
        steps = args.steps or (8192 if n <= 4 else 4096)
        best: dict[str, float] = {}
        extra: dict[str, dict] = {}
        for _ in range(args.repeats):
            v = bare_env_steps_per_s(n, K, steps // 2)
            best["env"] = max(best.get("env", 0.0), v)
            for T in args.threads:
                for name in dict.fromkeys(["random", *algos]):
                    r = train_steps_per_s(name, n, K, T, steps)
                    key = f"{name}/T{T}"
                    if r["steps_per_s"] > best.get(key, 0.0):
                        best[key], extra[key] = r["steps_per_s"], r
        null_bare, null_engine = engine_overhead_us(n, K)
        overhead_us = null_engine - null_bare
        print(f"navigation n={n:2d} K={K}: engine overhead {overhead_us:.1f} us CPU per world-step (null worlds: "
              f"bare loop {null_bare:.1f} us, through the engine {null_engine:.1f} us)", flush=True)
        for T in args.threads:
            for algo in algos:
                rnd, alg = best[f"random/T{T}"], best[f"{algo}/T{T}"]
                row = {"n": n, "K": K, "threads": T, "env_alone": best["env"], "random": rnd, algo: alg,
                       "share_of_random": alg / rnd, "random_share_of_env": rnd / best["env"],
                       "engine_overhead_us_per_step": overhead_us, "algo": algo}
                results.append(row)
                print(f"navigation n={n:2d} K={K} T={T}: env alone {best['env']:7,.0f}/s | random {rnd:7,.0f}/s "
                      f"({rnd / best['env']:.2f} of env alone) | {algo} {alg:7,.0f}/s ({alg / rnd:.2f} of random)",
                      flush=True)
            if len(algos) > 1:  # learners against the first one, measured in the same rounds
                first = best[f"{algos[0]}/T{T}"]
                print("  ratios: " + ", ".join(f"{a} / {algos[0]} = {best[f'{a}/T{T}'] / first:.2f}" for a in algos[1:]))
    goal = next((r for r in results if r["n"] == 4 and r["algo"] == "mappo"), None)
    if goal is not None:
        top = max(r["mappo"] for r in results if r["n"] == 4 and r["algo"] == "mappo")
        print(f"goal: MAPPO navigation n=4 >= 3,200 env steps/s; best here {top:,.0f} ({'MET' if top >= 3200 else 'NOT MET'})")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
