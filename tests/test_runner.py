"""The runner end to end: every world, a foreign ParallelEnv, resume, NaN, checkpoints, metrics, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from pettingzoo import ParallelEnv

from iso_mj.config import ConfigError
from iso_mj.worlds import make_env
from iso_mj.worlds.registry import WORLDS
from iso_mj.experiment.checkpoints import CheckpointError, load_checkpoint, load_policy
from iso_mj.experiment.evaluation import run_episodes
from iso_mj.experiment.run_folder import RunFolderError
from iso_mj.experiment.metrics import (
    IntentAccuracy,
    convergence_speed,
    cooperation_efficiency,
    independent_result_path,
    load_independent_return,
)
from iso_mj.experiment.runner import SUMMARY_KEYS, Callback, RunError, Runner, train

# The runner's mechanics (resume, NaN stop, checkpoints) are tested on the replay-buffer
# ISO-MAGCG, whose buffer the NaN test poisons; it is called iso_magcg_replay once the
# on-policy ISO-MAGCG takes the name iso_magcg.
from iso_mj.learners import base as _learners  # noqa: E402
from resume_helpers import Kill, KillAt, curve

ALGO = "iso_magcg_replay" if "iso_magcg_replay" in _learners._MODULES else "iso_magcg"
TINY = dict(actor_hidden=[16], critic_hidden=[16], gain_hidden=8, gain_heads=2, gain_layers=1,
            batch_size=16, learning_starts=32, buffer_size=2000, update_every=2)


def nav(i: int):
    return make_env("navigation", n_agents=3, max_steps=25)


class Recorder(Callback):
    def __init__(self):
        self.events = {"start": 0, "train": 0, "episode": 0, "eval": 0, "end": 0}

    def on_start(self, info): self.events["start"] += 1
    def on_train_step(self, info): self.events["train"] += 1
    def on_episode(self, record): self.events["episode"] += 1
    def on_eval(self, record): self.events["eval"] += 1
    def on_end(self, summary): self.events["end"] += 1


@pytest.mark.parametrize("world", sorted(WORLDS))
def test_iso_magcg_runs_end_to_end_on_every_world(world, tmp_path):
    n = {"navigation": 3}.get(world, 4)
    rec = Recorder()
    s = train(lambda i: make_env(world, n_agents=n, max_steps=20), ALGO,
              {"steps": 80, "seed": 0, "num_envs": 2, "eval_every": 40, "eval_episodes": 1},
              TINY, out=tmp_path, callbacks=[rec], meta={"world": world, "n_agents": n})
    assert set(SUMMARY_KEYS) <= set(s)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert set(SUMMARY_KEYS) <= set(on_disk) and on_disk["env_steps"] == 80
    assert s["ce"] is None and "unavailable" in s["ce_note"]
    lines = (tmp_path / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 2 and json.loads(lines[-1])["env_steps"] == 80
    assert json.loads((tmp_path / "config.json").read_text())["learner"] == ALGO
    assert (tmp_path / "config.yaml").is_file() and Path(s["checkpoint"]).is_file()
    assert rec.events["start"] == rec.events["end"] == 1 and rec.events["eval"] == 2 and rec.events["train"] == 40
    assert s["env_steps_per_s"] > 0 and s["updates"] > 0


class TinyParallelEnv(ParallelEnv):
    """Not an iso-mj world: 2 agents on a line push towards 0 with Box actions; no state(), no intents."""

    metadata = {"name": "tiny_v0"}

    def __init__(self):
        self.possible_agents = ["a", "b"]
        self._act = gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self._obs = gymnasium.spaces.Box(-10.0, 10.0, (2,), np.float32)

    def observation_space(self, agent):
        return self._obs

    def action_space(self, agent):
        return self._act

    def reset(self, seed=None, options=None):
        self.rng = np.random.default_rng(seed)
        self.x = {a: float(self.rng.uniform(-3, 3)) for a in self.possible_agents}
        self.agents, self.t = list(self.possible_agents), 0
        return {a: np.array([self.x[a], 0.0], np.float32) for a in self.agents}, {a: {} for a in self.agents}

    def step(self, actions):
        self.t += 1
        for a, u in actions.items():
            self.x[a] += float(np.asarray(u).reshape(-1)[0])
        obs = {a: np.array([self.x[a], self.t / 10], np.float32) for a in self.agents}
        rew = {a: -abs(self.x[a]) for a in self.agents}
        term = {a: abs(self.x[a]) < 0.3 for a in self.agents}
        trunc = {a: self.t >= 10 for a in self.agents}
        self.agents = [a for a in self.agents if not (term[a] or trunc[a])]
        return obs, rew, term, trunc, {a: {} for a in obs}


@pytest.mark.parametrize("learner", [ALGO, "random"])
def test_runner_works_with_a_foreign_parallel_env(learner, tmp_path):
    s = train(lambda i: TinyParallelEnv(), learner, {"steps": 60, "num_envs": 1, "eval_every": 30, "eval_episodes": 2},
              TINY if learner == ALGO else None, out=tmp_path)
    assert s["env_steps"] == 60 and s["tsr"] is None and s["intent_accuracy"] is None and s["ce"] is None
    assert s["acr"] is not None


def test_resume_after_a_kill_continues_the_same_curve(tmp_path):
    run = {"steps": 120, "seed": 5, "num_envs": 2, "eval_every": 40, "eval_episodes": 1}
    full = train(nav, ALGO, run, TINY, out=tmp_path / "a")
    with pytest.raises(Kill):
        train(nav, ALGO, run, TINY, out=tmp_path / "b", callbacks=[KillAt(2)])
    assert len(curve(tmp_path / "b")) == 2
    resumed = train(nav, ALGO, run, TINY, out=tmp_path / "b", resume=True)
    assert curve(tmp_path / "b") == curve(tmp_path / "a")
    for key in ("tsr", "acr", "env_steps", "updates", "episodes"):
        assert resumed[key] == full[key]


def test_resume_errors_are_clear(tmp_path):
    run = {"steps": 40, "num_envs": 1, "eval_every": 40, "eval_episodes": 1}
    with pytest.raises(RunFolderError, match="nothing to resume: no checkpoint"):
        train(nav, ALGO, run, TINY, out=tmp_path / "none", resume=True)
    assert not (tmp_path / "none").exists()  # refused before anything was created
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "checkpoint.pt").write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="corrupt"):
        train(nav, ALGO, run, TINY, out=tmp_path / "bad", resume=True)
    train(nav, ALGO, run, TINY, out=tmp_path / "ok")
    with pytest.raises(RunFolderError, match="learner_config"):
        train(nav, ALGO, run, {**TINY, "gamma": 0.5}, out=tmp_path / "ok", resume=True)


def test_nan_loss_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path):
    run = {"steps": 200, "num_envs": 1, "eval_every": 40, "eval_episodes": 1}
    holder = {}

    def poison():
        holder["runner"].learner.buffer.data["rewards"][:] = np.nan

    runner = Runner(nav, ALGO, run, TINY, out=tmp_path, callbacks=[KillAt(1, poison)])
    holder["runner"] = runner
    with pytest.raises(RunError, match=r"loss 'critic' is nan.*last good checkpoint .*env step 40"):
        runner.run()
    ck = load_checkpoint(tmp_path / "checkpoint.pt")
    assert ck["runner"]["env_steps"] == 40 and ck["runner"]["evals"] == 1
    assert np.isfinite(ck["learner_state"]["buffer"]["data"]["rewards"]).all()
    assert not (tmp_path / "summary.json").exists()


def test_load_policy_acts_in_the_env(tmp_path):
    s = train(nav, ALGO, {"steps": 40, "num_envs": 1, "eval_every": 40, "eval_episodes": 1}, TINY, out=tmp_path)
    env = nav(0)
    policy = load_policy(s["checkpoint"], env)
    summary = run_episodes(env, policy, 2, seed=1)  # through the rollout layer: arrays, not env internals
    assert summary.env_steps == sum(summary.lengths) > 0
    assert policy.last_intent_probs.shape == (3, len(env.intents))
    again = run_episodes(lambda i: nav(i), load_policy(s["checkpoint"]), 2, seed=1, num_envs=2, threads=2)
    assert again.returns == summary.returns and again.lengths == summary.lengths
    with pytest.raises(TypeError, match="rollout"):
        policy(env)  # it never reads the env's private observations
    with pytest.raises(CheckpointError, match="n=3"):
        load_policy(s["checkpoint"], make_env("navigation", n_agents=5))


def test_bad_run_config_is_a_config_error():
    with pytest.raises(ConfigError, match="evaluate_every"):
        Runner(nav, ALGO, {"steps": 10, "evaluate_every": 3})
    with pytest.raises(ConfigError, match="steps"):
        Runner(nav, ALGO, {"steps": 0})


def test_metrics(tmp_path):
    assert cooperation_efficiency(-50.0, -100.0) == pytest.approx(0.5)
    assert cooperation_efficiency(150.0, 100.0) == pytest.approx(0.5)
    assert cooperation_efficiency(1.0, None) is None
    path = independent_result_path("navigation", 4, tmp_path)
    assert load_independent_return("navigation", 4, tmp_path) is None
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"acr": -80.0}))
    assert load_independent_return("navigation", 4, tmp_path) == -80.0
    assert convergence_speed([10, 20, 30, 40], [0.0, 0.5, 0.95, 1.0]) == 30
    assert convergence_speed([10, 20], [0.0, 0.0]) is None
    acc = IntentAccuracy()
    probs = np.array([[[0.9, 0.1], [0.2, 0.8], [0.6, 0.4]]])
    acc.update(probs, np.array([[0, 0, -1]]), np.array([[True, True, True]]))
    acc.update(probs, np.array([[0, 1, 1]]), np.array([[True, False, False]]))
    assert acc.value == pytest.approx(2 / 3)


def test_cli_train_and_bad_config_exit_2(tmp_path):
    from typer.testing import CliRunner

    from iso_mj.cli import app

    cli = CliRunner()
    args = ["train", "--scenario", "navigation", "--agents", "3", "--algo", ALGO, "--steps", "40",
            "--seed", "1", "--out", str(tmp_path / "r"), "--num-envs", "1", "--eval-every", "40",
            "--set", "env.max_steps=20", "--set", "run.eval_episodes=1"]
    tiny = [x for k, v in TINY.items() for x in ("--set", f"{k}={json.dumps(v)}")]
    res = cli.invoke(app, args + tiny + ["--ablate", "agea"])
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["env_steps"] == 40
    cfg = json.loads((tmp_path / "r" / "config.json").read_text())
    assert cfg["learner_config"]["agea"] is False
    bad = cli.invoke(app, args + ["--set", "batchsize=3"])
    assert bad.exit_code == 2 and "batchsize" in bad.output
    bad = cli.invoke(app, args + ["--ablate", "everything"])
    assert bad.exit_code == 2 and "ablate" in bad.output


# --------------------------------------------------------------------------- the rollout layer, evaluation


def test_evaluation_runs_greedy_and_sampled_and_reports_both(tmp_path):
    runner = Runner(nav, ALGO, {"steps": 40, "num_envs": 1, "eval_every": 40, "eval_episodes": 2}, TINY, out=tmp_path)
    seen = []
    act = runner.learner.act

    def spy(obs, masks, explore, carry=None):
        seen.append(explore)
        return act(obs, masks, explore, carry)

    runner.learner.act = spy
    before = len(seen)
    ev = runner.evaluate()
    assert {False, True} <= set(seen[before:])  # greedy and sampled actions both taken
    for key in ("tsr", "acr", "intent_accuracy", "mean_length"):
        assert key in ev and f"{key}_sampled" in ev
    s = runner.run()
    line = json.loads((tmp_path / "metrics.jsonl").read_text().splitlines()[-1])
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("tsr", "acr", "tsr_sampled", "acr_sampled"):
        assert key in line and key in summary and summary[key] == s[key]
    assert line["acr"] is not None and line["acr_sampled"] is not None


def test_evaluation_reports_each_reward_terms_return(tmp_path):
    # What a policy earns, by name: the terms' returns add up to the evaluation return.
    env = lambda i: make_env("navigation", n_agents=2, max_steps=30, reward_progress=1.0)  # noqa: E731
    Runner(env, "mappo", {"steps": 60, "num_envs": 1, "eval_every": 60, "eval_episodes": 2}, {"rollout_length": 16},
           out=tmp_path).run()
    line = json.loads((tmp_path / "metrics.jsonl").read_text().splitlines()[-1])
    for suffix in ("", "_sampled"):
        terms = {k: v for k, v in line.items() if k.startswith("return/") and k.endswith(suffix)
                 and (suffix or not k.endswith("_sampled"))}
        assert {f"return/{t}{suffix}" for t in ("step", "target", "collision", "progress")} <= set(terms)
        assert terms[f"return/step{suffix}"] < 0 and terms[f"return/progress{suffix}"] != 0
        assert sum(terms.values()) == pytest.approx(line[f"acr{suffix}"], abs=1e-4)


def test_sampled_evaluation_leaves_training_unchanged(tmp_path):
    """The sampled pass runs on a forked torch generator: training draws are what they were."""
    run = {"steps": 40, "num_envs": 1, "eval_every": 40, "eval_episodes": 2}
    import torch

    runner = Runner(nav, ALGO, run, TINY)
    state = torch.get_rng_state()
    runner.evaluate()
    assert torch.equal(torch.get_rng_state(), state)
    runner.close()


def test_threads_give_the_same_run_as_one_process(tmp_path):
    run = {"steps": 80, "seed": 3, "num_envs": 2, "eval_every": 40, "eval_episodes": 2}
    one = train(nav, ALGO, run, TINY, out=tmp_path / "one")
    two = train(nav, ALGO, {**run, "threads": 2}, TINY, out=tmp_path / "two")
    drop = ("env_steps_per_s", "checkpoint")
    assert {k: v for k, v in one.items() if k not in drop} == {k: v for k, v in two.items() if k not in drop}
    assert curve(tmp_path / "one") == curve(tmp_path / "two")


def test_every_episode_loop_goes_through_the_rollout_layer(tmp_path, monkeypatch):
    import inspect

    import iso_mj.experiment.runner as runner_module
    import iso_mj.intent.dataset as dataset_module
    from iso_mj.worlds.navigation.heuristic import navigation_heuristic
    from iso_mj.experiment.checkpoints import CheckpointPolicy
    from iso_mj.intent.dataset import collect_dataset
    from iso_mj.rollout import engine

    calls = {"n": 0}
    step = engine.Rollout.step

    def counting(self, actions=None):
        calls["n"] += 1
        return step(self, actions)

    monkeypatch.setattr(engine.Rollout, "step", counting)

    def through_rollout(fn):
        calls["n"] = 0
        fn()
        return calls["n"] > 0

    assert through_rollout(lambda: train(nav, "random", {"steps": 20, "num_envs": 1, "eval_every": 20, "eval_episodes": 1}))
    assert through_rollout(lambda: run_episodes(nav(0), navigation_heuristic, 1, seed=0))
    assert through_rollout(lambda: collect_dataset(nav(0), navigation_heuristic, 1, seed=0))

    def record():
        monkeypatch.setenv("RERUN", "on")
        from iso_mj.viz.rerun import ReplayRecorder, record_episodes

        env = nav(0)
        with ReplayRecorder(tmp_path / "r.rrd", env) as rec:
            record_episodes(rec, env, navigation_heuristic, 1, seed=0)

    assert through_rollout(record)

    def cli_env():
        from typer.testing import CliRunner

        from iso_mj.cli import app

        assert CliRunner().invoke(app, ["env", "navigation", "-n", "2", "-e", "1"]).exit_code == 0

    assert through_rollout(cli_env)
    # the copies are gone: no per-loop slots, no private observations, no hand-copied seeding
    assert not hasattr(runner_module, "_Slots")
    assert "_observations" not in inspect.getsource(CheckpointPolicy)
    assert "7919" not in inspect.getsource(dataset_module) and ".seed(" not in inspect.getsource(dataset_module)


def test_eval_noise_writes_a_table_a_json_file_and_a_png(tmp_path):
    from typer.testing import CliRunner

    from iso_mj.cli import app
    from iso_mj.experiment.evaluation import noise_sweep

    train(nav, ALGO, {"steps": 40, "num_envs": 1, "eval_every": 40, "eval_episodes": 1}, TINY, out=tmp_path / "run",
          meta={"world": "navigation", "n_agents": 3, "env": {"max_steps": 25}})
    ck = tmp_path / "run" / "checkpoint.pt"
    res = CliRunner().invoke(app, ["eval", "--checkpoint", str(ck), "--noise", "0,0.3", "--episodes", "2",
                                   "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "TSR sampled" in res.output and "0.3" in res.output
    report = json.loads((tmp_path / "noise.json").read_text())
    assert [r["sigma"] for r in report["rows"]] == [0.0, 0.3]
    for r in report["rows"]:
        assert {"tsr", "tsr_sampled", "acr", "acr_sampled"} <= set(r)
    assert report["env"] == {"max_steps": 25} and report["paper_claim"]["sigma"] == 0.1
    clean, noisy = report["rows"]
    assert (clean["acr"], clean["acr_sampled"]) != (noisy["acr"], noisy["acr_sampled"])  # the noise is applied
    assert (tmp_path / "noise.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # atomic writes leave no temporaries
    # greedy figures do not depend on the number of worlds or workers
    batched = noise_sweep(str(ck), [0.0, 0.3], 2, num_envs=2, threads=2)
    assert [r["acr"] for r in batched["rows"]] == [r["acr"] for r in report["rows"]]
    bad = CliRunner().invoke(app, ["eval", "--checkpoint", str(ck), "--noise", "0,x"])
    assert bad.exit_code == 2 and "--noise" in bad.output
