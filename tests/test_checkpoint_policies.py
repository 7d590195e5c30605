"""Every registered learner's checkpoint plays as a policy (`iso-mj env --policy CHECKPOINT`)."""

import pytest
from typer.testing import CliRunner

from iso_mj.cli import app
from iso_mj.worlds import make_env
from iso_mj.experiment.runner import train
from iso_mj.learners.base import _MODULES

TINY = {"iso_magcg": dict(gain_hidden=8, gain_heads=2, gain_layers=1, rollout_length=8, gain_batch=8,
                          actor_hidden=[8], critic_hidden=[8]),
        "iso_magcg_replay": dict(gain_hidden=8, gain_heads=2, gain_layers=1, actor_hidden=[8], critic_hidden=[8],
                                 batch_size=8, learning_starts=8)}


@pytest.mark.parametrize("learner", sorted({*_MODULES, "random"}))
def test_a_trained_checkpoint_plays_through_iso_mj_env(learner, tmp_path):
    train(lambda i: make_env("navigation", n_agents=2, max_steps=10), learner,
          {"steps": 16, "seed": 0, "num_envs": 1, "eval_every": 16, "eval_episodes": 1},
          TINY.get(learner, {}), out=tmp_path)
    result = CliRunner().invoke(app, ["env", "navigation", "--agents", "2", "--episodes", "1",
                                      "--policy", str(tmp_path / "checkpoint.pt"), "--set", "max_steps=10"])
    assert result.exit_code == 0, result.output
    assert "TSR" in result.output


def _return_column(output: str) -> str:
    row = next(line for line in output.splitlines() if line.startswith("│"))
    return row.split("│")[2].strip()  # the "mean return" cell


def test_env_sampled_plays_a_checkpoint_sampled_reproducibly_and_refuses_a_scripted_policy(tmp_path):
    train(lambda i: make_env("navigation", n_agents=2, max_steps=30), "mappo",
          {"steps": 16, "seed": 0, "num_envs": 1, "eval_every": 16, "eval_episodes": 1}, {"rollout_length": 8},
          out=tmp_path)
    cli = CliRunner()
    base = ["env", "navigation", "--agents", "2", "--episodes", "3", "--set", "max_steps=30",
            "--policy", str(tmp_path / "checkpoint.pt")]
    greedy, sampled, again = (cli.invoke(app, base + extra, env={"COLUMNS": "200"})
                              for extra in ([], ["--sampled"], ["--sampled"]))
    for result in (greedy, sampled, again):
        assert result.exit_code == 0, result.output
    assert "(sampled)" in sampled.output and "(sampled)" not in greedy.output
    assert _return_column(sampled.output) == _return_column(again.output)  # the checkpoint's own generator
    assert _return_column(sampled.output) != _return_column(greedy.output)
    bad = cli.invoke(app, ["env", "navigation", "--agents", "2", "--episodes", "1", "--sampled"])
    assert bad.exit_code == 2 and "checkpoint" in bad.output and "'heuristic'" in bad.output


def test_a_checkpoint_plays_in_the_env_settings_it_trained_with(tmp_path):
    """A run with an observation option (and a team size) the world does not default to plays
    without repeating them; --set still goes on top, and another world is refused by the fit check."""
    trained = dict(n_agents=2, max_steps=12, observe_motion=True, reward_approach=0.5)
    train(lambda i: make_env("collection-easy", **trained), "mappo",
          {"steps": 16, "seed": 0, "num_envs": 1, "eval_every": 16, "eval_episodes": 1}, {"rollout_length": 8},
          out=tmp_path)
    cli, ckpt = CliRunner(), str(tmp_path / "checkpoint.pt")
    played = cli.invoke(app, ["env", "collection-easy", "--episodes", "1", "--policy", ckpt], env={"COLUMNS": "200"})
    assert played.exit_code == 0, played.output
    assert "2 robots" in played.output and "12 │" in played.output  # the trained team size and episode length
    shorter = cli.invoke(app, ["env", "collection-easy", "--episodes", "1", "--policy", ckpt, "--set", "max_steps=5"],
                         env={"COLUMNS": "200"})
    assert shorter.exit_code == 0 and "5 │" in shorter.output
    other = cli.invoke(app, ["env", "navigation", "--episodes", "1", "--policy", ckpt])
    assert other.exit_code != 0 and "was trained for" in other.output
