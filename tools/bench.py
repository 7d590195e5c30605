"""Speed benchmarks, printed as ratios measured side by side in one run, on one core.

    python tools/bench.py            # every section
    python tools/bench.py env mpe    # some sections
    python tools/bench.py overhead --n 10 --profile
    python tools/bench.py scale --steps 200

Sections:
  env   env overhead: time per env.step / (frame_skip x time of a raw mj_step on the same
        compiled model, replaying the same controls from the same state). Goal <= 1.3.
  overhead  the same ratio for every registered world at one n (--n, 10 by default), intent
        labels on (the default) and off, side by side; --profile adds cProfile's top
        functions of env.step per world (labels on), to see where the Python time goes.
  scale navigation and defense past the paper: the presets <world>-n20, -n100, -n200 (arena
        side 2.5 n = 50, 250, 500 m, the paper's Table 11 rule):
        env steps/s, the overhead ratio, and GAIN's sparse (k = 8) forward time on that
        env's observations and positions, batch 1 (acting) and 32, one torch thread.
  rec   Rerun replay recording: env steps/s with a ReplayRecorder logging every step (poses,
        trails, rewards, events, true intents; flushes included) over steps/s without. Goal <= 2x.
  mpe   env steps/s against PettingZoo MPE's simple_spread (package mpe2) at the same N,
        random actions, as a ratio. Goal >= 10x at N = 4 and >= 50x at N = 20.
  gain  GAIN forward + backward at N = 10, 100, 1000 agents (batch 32), dense vs sparse
        (k = 8) vs hierarchical, as ratios to N = 10 (tools/bench_gain.py). Goal: sparse
        grows at most 15x from N = 100 to N = 1000.

Each figure is the best of `--repeats` interleaved rounds, so that a burst of load on a
shared machine hits both sides of a ratio alike.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from iso_mj import make_env  # noqa: E402


def pin_to_one_core() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})


def random_action_dicts(env, count: int, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        out.append({a: env.action_space(a).sample() for a in env.possible_agents})
        for a in env.possible_agents:
            env.action_space(a).seed(int(rng.integers(1 << 30)))
    return out


def time_env_steps(env, actions: list[dict], steps: int, seed: int) -> tuple[float, np.ndarray, tuple]:
    """Seconds per env.step over `steps` steps from reset(seed); also the controls applied."""
    env.reset(seed=seed)
    start_state = (env.data.qpos.copy(), env.data.qvel.copy(), env.data.mocap_pos.copy(), env.data.act.copy())
    controls = np.empty((steps, env.model.nu))
    elapsed = 0.0
    for k in range(steps):
        if len(env.agents) < env.n_agents:  # keep a full team: restart the episode, untimed
            env.reset(seed=seed + k)
        step_actions = {a: actions[k % len(actions)][a] for a in env.agents}
        t0 = time.perf_counter()
        env.step(step_actions)
        elapsed += time.perf_counter() - t0
        controls[k] = env.data.ctrl
    return elapsed / steps, controls, start_state


def time_raw_physics(env, controls: np.ndarray, start_state: tuple) -> float:
    """Seconds per frame_skip x mj_step, replaying `controls` from the same start state."""
    model, data = env.model, env.data
    mujoco.mj_resetData(model, data)
    data.qpos[:], data.qvel[:], data.mocap_pos[:], data.act[:] = start_state
    mujoco.mj_forward(model, data)
    t0 = time.perf_counter()
    for ctrl in controls:
        data.ctrl[:] = ctrl
        mujoco.mj_step(model, data, nstep=env.frame_skip)
    return (time.perf_counter() - t0) / len(controls)


def bench_env_overhead(world: str, sizes: list[int], steps: int, repeats: int) -> None:
    """Both with the online intention labeller (the default) and without it (intent_labels=False)."""
    print(f"\n## {world}: env overhead = env.step / (frame_skip x raw mj_step), goal <= 1.3")
    print(f"{'n':>5} {'intent labels':>14} {'env.step us':>12} {'raw us':>10} {'ratio':>7}")
    for n in sizes:
        for labels in (True, False):
            env = make_env(world, n_agents=n, seed=0, max_steps=100_000, intent_labels=labels)
            actions = random_action_dicts(env, 256, seed=n)
            best_env, best_raw = np.inf, np.inf
            for r in range(repeats):
                per_env, controls, start = time_env_steps(env, actions, steps, seed=r)
                per_raw = time_raw_physics(env, controls, start)
                best_env, best_raw = min(best_env, per_env), min(best_raw, per_raw)
            label = "on" if labels else "off"
            print(f"{n:>5} {label:>14} {best_env * 1e6:>12.1f} {best_raw * 1e6:>10.1f} {best_env / best_raw:>7.2f}")


def measure_overhead(env, steps: int, repeats: int, chunk: int = 20) -> tuple[float, float, float]:
    """(env.step seconds, frame_skip raw mj_step seconds, their ratio), each the median over
    chunks of `chunk` steps: a chunk of env steps, then the same controls replayed raw from
    the chunk's start state on a second MjData of the same model. Chunks this short put a
    burst of load from other processes on both sides of a ratio alike."""
    model, data = env.model, env.data
    raw = mujoco.MjData(model)
    actions = random_action_dicts(env, 256, seed=env.n_agents)
    env_times, raw_times, ratios = [], [], []
    k = 0
    for r in range(repeats * max(1, steps // chunk)):
        if r % max(1, steps // chunk) == 0 or len(env.agents) < env.n_agents:
            env.reset(seed=r)  # untimed; a full team throughout
        raw.qpos[:], raw.qvel[:], raw.act[:] = data.qpos, data.qvel, data.act
        raw.mocap_pos[:], raw.mocap_quat[:], raw.eq_active[:] = data.mocap_pos, data.mocap_quat, data.eq_active
        mujoco.mj_forward(model, raw)
        controls, elapsed = [], 0.0
        while len(controls) < chunk and len(env.agents) == env.n_agents:
            step_actions = {a: actions[k % len(actions)][a] for a in env.agents}
            k += 1
            t0 = time.perf_counter()
            env.step(step_actions)
            elapsed += time.perf_counter() - t0
            controls.append(data.ctrl.copy())
        if not controls:
            continue
        t0 = time.perf_counter()
        for ctrl in controls:
            raw.ctrl[:] = ctrl
            mujoco.mj_step(model, raw, nstep=env.frame_skip)
        raw_elapsed = time.perf_counter() - t0
        env_times.append(elapsed / len(controls))
        raw_times.append(raw_elapsed / len(controls))
        ratios.append(elapsed / raw_elapsed)
    return float(np.median(env_times)), float(np.median(raw_times)), float(np.median(ratios))


def bench_overhead_all_worlds(n: int, steps: int, repeats: int, profile: bool) -> None:
    """Every registered world at `n`, labels on and off, side by side in one run."""
    from iso_mj.worlds import WORLDS

    print(f"\n## env overhead at n = {n}: env.step / (frame_skip x raw mj_step), medians over 20-step chunks, "
          "goal <= 1.3 with labels on")
    print(f"{'world':>11} {'labels':>7} {'env.step us':>12} {'raw us':>10} {'ratio':>7}")
    for world in WORLDS:
        for labels in (True, False):
            env = make_env(world, n_agents=n, seed=0, max_steps=100_000, intent_labels=labels)
            per_env, per_raw, ratio = measure_overhead(env, steps, repeats)
            print(f"{world:>11} {'on' if labels else 'off':>7} {per_env * 1e6:>12.1f} {per_raw * 1e6:>10.1f} "
                  f"{ratio:>7.2f}", flush=True)
    if profile:
        import cProfile
        import pstats

        for world in WORLDS:
            env = make_env(world, n_agents=n, seed=0, max_steps=100_000, intent_labels=True)
            actions = random_action_dicts(env, 256, seed=n)
            time_env_steps(env, actions, 50, seed=0)  # warm (compiled kernels, caches)
            profiler = cProfile.Profile()
            profiler.enable()
            time_env_steps(env, actions, steps, seed=0)
            profiler.disable()
            print(f"\n### {world}, n = {n}, labels on: cProfile of {steps} env steps, top functions by own time")
            pstats.Stats(profiler, stream=sys.stdout).sort_stats("tottime").print_stats(15)


def scaled_env(world: str, n: int):
    """The world at n robots as the shipped preset `<world>-n<n>` (20, 100, 200): arena side
    2.5 n, the paper's Table 11 rule, and the rest scaled as each preset's YAML says."""
    from iso_mj.worlds.registry import presets

    name = f"{world}-n{n}"
    if name not in presets(world):
        raise SystemExit(f"bench scale: no preset {name!r}; scaled presets: {', '.join(presets(world))}")
    return make_env(name, max_steps=100_000)


def gain_forward_seconds(env, batch: int, repeats: int) -> float:
    """Median seconds of one GAIN forward_step (sparse attention, k = 8, Table 5 sizes) on
    `batch` copies of env's current observations and positions, without gradients."""
    import statistics

    import torch

    from iso_mj.models.gain import GAIN, GAINConfig

    torch.set_num_threads(1)
    torch.manual_seed(0)
    obs_dim = env.observation_space(env.possible_agents[0]).shape[0]
    model = GAIN(GAINConfig(obs_dim=obs_dim, n_intents=len(env.intents), attention="sparse", sparse_k=8)).eval()
    obs, _ = env.reset(seed=0)
    o = torch.as_tensor(np.stack([obs[a] for a in env.possible_agents]))[None].expand(batch, -1, -1).contiguous()
    pos = torch.as_tensor(np.asarray(env.positions), dtype=torch.float32)[None].expand(batch, -1, -1).contiguous()
    times = []
    with torch.no_grad():
        hidden = model.forward_step(o, None, positions=pos).hidden  # warm-up
        for _ in range(repeats):
            t0 = time.perf_counter()
            hidden = model.forward_step(o, hidden, positions=pos).hidden
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_scale(sizes: list[int], steps: int, repeats: int) -> None:
    print("\n## scale: navigation and defense at n = 20, 100, 200, arena side 2.5 n (paper Table 11), "
          "random actions, labels on; GAIN sparse (k = 8) forward, one thread")
    print(f"{'world':>11} {'n':>4} {'arena m':>8} {'build s':>8} {'steps/s':>8} {'overhead':>9} "
          f"{'GAIN B=1 ms':>12} {'GAIN B=32 ms':>13}")
    for world in ("navigation", "defense"):
        for n in sizes:
            t0 = time.perf_counter()
            env = scaled_env(world, n)
            built = time.perf_counter() - t0
            per_env, per_raw, ratio = measure_overhead(env, steps, repeats)
            g1 = gain_forward_seconds(env, 1, max(3, repeats))
            g32 = gain_forward_seconds(env, 32, max(3, repeats))
            print(f"{world:>11} {n:>4} {env.config.arena_size:>8.0f} {built:>8.1f} {1 / per_env:>8,.0f} "
                  f"{ratio:>9.2f} {g1 * 1e3:>12.2f} {g32 * 1e3:>13.2f}", flush=True)


def bench_against_mpe(sizes: list[int], steps: int, repeats: int) -> None:
    from iso_mj.envs.external import simple_spread_module

    try:
        spread = simple_spread_module()
    except ImportError as error:
        print(f"\n## mpe: skipped ({error})")
        return
    name = spread.__name__.rsplit(".", 1)[-1]
    print(f"\n## navigation_v0 vs MPE {name} (mpe2), random actions, env steps/s; goal >= 10x at 4, >= 50x at 20")
    print(f"{'N':>5} {'ours steps/s':>13} {'MPE steps/s':>12} {'ratio':>7}")
    for n in sizes:
        ours = make_env("navigation", n_agents=n, seed=0, max_steps=100_000)
        our_actions = random_action_dicts(ours, 256, seed=n)
        mpe = spread.parallel_env(N=n, max_cycles=100_000, continuous_actions=False)
        mpe.reset(seed=0)
        mpe_actions = [{a: mpe.action_space(a).sample() for a in mpe.agents} for _ in range(256)]
        best_ours, best_mpe = np.inf, np.inf
        for r in range(repeats):
            per_ours, _, _ = time_env_steps(ours, our_actions, steps, seed=r)
            mpe.reset(seed=r)
            t0 = time.perf_counter()
            mpe_steps = max(steps // 4, 50)  # MPE is slow at large N; its rate is per step anyway
            for k in range(mpe_steps):
                mpe.step(mpe_actions[k % len(mpe_actions)])
            per_mpe = (time.perf_counter() - t0) / mpe_steps
            best_ours, best_mpe = min(best_ours, per_ours), min(best_mpe, per_mpe)
        print(f"{n:>5} {1 / best_ours:>13,.0f} {1 / best_mpe:>12,.0f} {best_mpe / best_ours:>6.1f}x")


def time_recorded_steps(env, actions: list[dict], steps: int, seed: int, path: str | None) -> float:
    """Seconds per env step, with every step handed to a ReplayRecorder writing `path` (None: off).

    The recorder's work (on_reset, on_step, its flushes and the final close) is timed with
    the steps; resets are not, on either side."""
    from iso_mj.viz.rerun import ReplayRecorder, true_intents

    recorder = ReplayRecorder(path, env) if path else None
    env.reset(seed=seed)
    elapsed = 0.0
    if recorder:
        t0 = time.perf_counter()
        recorder.on_reset(env)
        elapsed += time.perf_counter() - t0
    for k in range(steps):
        if not env.agents:
            env.reset(seed=seed + k)
            t0 = time.perf_counter()
            if recorder:
                recorder.on_reset(env)
            elapsed += time.perf_counter() - t0
        step_actions = {a: actions[k % len(actions)][a] for a in env.agents}
        t0 = time.perf_counter()
        _, rewards, _, _, infos = env.step(step_actions)
        if recorder:
            recorder.on_step(env, rewards, infos, {"intent_true": true_intents(env, infos)})
        elapsed += time.perf_counter() - t0
    if recorder:
        t0 = time.perf_counter()
        recorder.close()
        elapsed += time.perf_counter() - t0
    return elapsed / steps


def bench_recording(cases: list[tuple[str, int]], steps: int, repeats: int) -> None:
    import tempfile

    from iso_mj.worlds import WORLDS

    os.environ["RERUN"] = "on"  # the recorder refuses to run with Rerun logging switched off
    print("\n## Rerun replay recording: env steps/s with every step recorded vs not, random actions; goal <= 2x")
    print(f"{'world':>11} {'n':>4} {'off steps/s':>12} {'on steps/s':>11} {'cost':>6} {'MB/1k steps':>12}")
    with tempfile.TemporaryDirectory() as folder:
        for world, n in cases:
            if world not in WORLDS:
                continue
            env = make_env(world, n_agents=n, seed=0)
            actions = random_action_dicts(env, 256, seed=n)
            path = os.path.join(folder, f"{world}.rrd")
            best_off, best_on = np.inf, np.inf
            for r in range(repeats):
                best_off = min(best_off, time_recorded_steps(env, actions, steps, seed=r, path=None))
                best_on = min(best_on, time_recorded_steps(env, actions, steps, seed=r, path=path))
            size = os.path.getsize(path) / 1e6 * 1000 / steps
            print(f"{world:>11} {n:>4} {1 / best_off:>12,.0f} {1 / best_on:>11,.0f} {best_on / best_off:>5.2f}x {size:>12.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sections", nargs="*", default=["env", "overhead", "rec", "mpe", "gain", "scale"],
                        help="env, overhead, rec, mpe, gain, scale")
    parser.add_argument("--steps", type=int, default=2000, help="env steps per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved rounds; the best is kept")
    parser.add_argument("--n", type=int, default=10, help="robots per world in the overhead section")
    parser.add_argument("--profile", action="store_true", help="overhead: cProfile env.step of every world")
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 100, 200], help="robots in the scale section")
    args = parser.parse_args()
    pin_to_one_core()
    print(f"iso-mj benchmarks, one core, mujoco {mujoco.__version__}, numpy {np.__version__}")
    if "env" in args.sections:
        bench_env_overhead("navigation", [4, 10, 20], args.steps, args.repeats)
        bench_env_overhead("defense", [15], args.steps, args.repeats)  # the paper's largest n
        bench_env_overhead("collection", [12], args.steps, args.repeats)  # the paper's largest n
    if "overhead" in args.sections:
        bench_overhead_all_worlds(args.n, args.steps, args.repeats, args.profile)
    if "rec" in args.sections:
        bench_recording([("navigation", 10), ("collection", 12), ("defense", 15)], args.steps, args.repeats)
    if "mpe" in args.sections:
        bench_against_mpe([4, 20], args.steps, args.repeats)
    if "gain" in args.sections:
        # GAIN forward + backward at n = 10, 100, 1000: its own script, in a fresh process so
        # that torch's allocator state is not shared with the sections above.
        print("\n## GAIN forward + backward (tools/bench_gain.py)", flush=True)
        subprocess.run([sys.executable, str(Path(__file__).with_name("bench_gain.py"))], check=True)
    if "scale" in args.sections:
        bench_scale(args.sizes, max(50, args.steps // 10), args.repeats)


if __name__ == "__main__":
    main()
