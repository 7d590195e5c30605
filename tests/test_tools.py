"""Diagnostics under tools/ on real (tiny) run folders."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from iso_mj import make_env
from iso_mj.experiment.runner import train

ROOT = Path(__file__).resolve().parents[1]


def tool(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_per_robot_success_rates_bound_the_team_success(tmp_path):
    per_robot = tool("per_robot_success")
    run = {"steps": 64, "num_envs": 1, "eval_every": 64, "eval_episodes": 1}
    train(lambda i: make_env("navigation", n_agents=3, max_steps=40), "mappo", run,
          {"actor_hidden": [8], "critic_hidden": [8], "rollout_length": 32}, out=tmp_path / "nav")
    rates, tsr = per_robot.reach_rates(tmp_path / "nav", episodes=3, seed=1000, sampled=False)
    assert rates.shape == (3,) and ((0 <= rates) & (rates <= 1)).all()
    assert tsr <= rates.min()  # a team success needs every robot at its target
    train(lambda i: make_env("collection", n_agents=2, max_steps=20), "mappo", run,
          {"actor_hidden": [8], "critic_hidden": [8], "rollout_length": 32}, out=tmp_path / "col")
    with pytest.raises(SystemExit, match="trained on collection"):
        per_robot.reach_rates(tmp_path / "col", episodes=1, seed=0, sampled=False)
    with pytest.raises(SystemExit, match="not found"):
        per_robot.reach_rates(tmp_path / "none", episodes=1, seed=0, sampled=False)


def test_diag_replay_q_reads_the_replay_ring_of_a_run(tmp_path):
    diag = tool("diag_replay_q")
    run = {"steps": 60, "num_envs": 2, "eval_every": 60, "eval_episodes": 1}
    tiny = {"actor_hidden": [8], "critic_hidden": [8], "gain_hidden": 8, "gain_heads": 1, "gain_layers": 1,
            "buffer_size": 400, "batch_size": 8, "learning_starts": 16}
    train(lambda i: make_env("navigation", n_agents=2, max_steps=12), "iso_magcg_replay", run, tiny,
          out=tmp_path / "replay")
    res = diag.measure(tmp_path / "replay", episodes=2, seed=5, recent=0.5)
    assert res["replay"]["rows"] == 60  # 30 steps of 2 worlds, every one held
    assert res["replay"]["all"]["q1"]["n"] == 60 * 2  # every robot in play on every row
    assert res["fresh"]["episodes"] == 2
    # 12-step episodes: "head" rows need 150 steps left, so only terminated ones can count
    assert res["replay"]["head"]["q1"]["n"] == res["replay"]["exact"]["q1"]["n"]
    train(lambda i: make_env("navigation", n_agents=2, max_steps=12), "mappo", run,
          {"actor_hidden": [8], "critic_hidden": [8], "rollout_length": 16}, out=tmp_path / "mappo")
    with pytest.raises(SystemExit, match="mappo run"):
        diag.measure(tmp_path / "mappo", episodes=1, seed=0, recent=0.5)


def test_plot_variants_averages_the_seeds_that_reached_each_evaluation(tmp_path):
    plot = tool("plot_variants")
    for seed, tsrs in ((0, [0.0, 0.5, 1.0]), (1, [0.2, 0.7])):  # seed 1 stopped at 200k
        run = tmp_path / "world_n2" / "mappo" / f"seed_{seed}"
        run.mkdir(parents=True)
        (run / "metrics.jsonl").write_text("".join(
            f'{{"env_steps": {100_000 * (k + 1)}, "tsr": {t}, "tsr_sampled": null}}\n' for k, t in enumerate(tsrs)))
    xs, mean, low, high, count = plot.mean_band(plot.curves(tmp_path / "world_n2", "mappo"), "tsr")
    assert xs == [100_000, 200_000, 300_000] and count == [2, 2, 1]
    assert mean == pytest.approx([0.1, 0.6, 1.0])
    assert low[0] < 0.1 < high[0] and low[2] == high[2] == 1.0  # one seed: no interval
    assert plot.mean_band(plot.curves(tmp_path / "world_n2", "mappo"), "tsr_sampled")[0] == []


def test_collection_behaviour_reports_the_heuristics_pace_and_its_two_way_steering(tmp_path, monkeypatch, capsys):
    behaviour = tool("collection_behaviour")
    run = {"steps": 64, "num_envs": 1, "eval_every": 64, "eval_episodes": 1}
    train(lambda i: make_env("collection-easy", n_agents=3), "mappo", run,
          {"actor_hidden": [8], "critic_hidden": [8], "rollout_length": 32}, out=tmp_path / "easy")
    monkeypatch.setattr("sys.argv", ["collection_behaviour", str(tmp_path / "easy"), "--episodes", "1", "--heuristic"])
    assert behaviour.main() == 0
    out = capsys.readouterr().out
    assert "heuristic, 1 episodes: TSR 1.00, 4.0 of 4 resources delivered" in out
    arrivals = out.split("delivered at steps ")[1].split(" (L light")[0].split()
    steps = [int(a.removesuffix("L")) for a in arrivals]  # collection-easy: four light ones, in order
    assert len(steps) == 4 and steps == sorted(steps) and 0 < steps[-1] <= 400, arrivals
    pace = out.splitlines()[-2]
    assert pace.startswith("pace: ") and "(median of 4)" in pace  # four grips, each delivered
    left = float(pace.split("turn left on ")[1].split()[0])
    assert 0.2 < left < 0.8  # the script steers both ways
    carry = out.splitlines()[-1]
    away = carry.split("facing away ")[1]  # the script tows tail first: facing away, driving backward
    assert float(away.split()[0]) > 0.8 and float(away.split("backward ")[1].split(",")[0]) > 0.6
