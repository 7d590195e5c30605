"""`iso-mj ablate`: every Table 9 variant on several seeds, one table with intervals."""

import json
import math

from typer.testing import CliRunner

from iso_mj.cli import app
from iso_mj.experiment.ablate import VARIANTS
from iso_mj.experiment.report import mean_ci

TINY = ["--set", "run.eval_episodes=1", "--set", "run.max_episode_steps=12", "--set", "run.num_envs=1",
        "--set", "run.eval_every=24", "--set", "gain_hidden=8", "--set", "gain_layers=1",
        "--set", "actor_hidden=[8]", "--set", "critic_hidden=[8]"]


def test_mean_ci_is_the_t_interval_over_seeds():
    m = mean_ci([1.0, 2.0, 3.0])
    half = 4.302652729911275 * 1.0 / math.sqrt(3)  # t(0.975, 2) * sd / sqrt(n)
    assert m.mean == 2.0 and math.isclose(m.half_width, half, rel_tol=1e-9)
    assert mean_ci([0.5]).low is None and mean_ci([None, float("nan")]).mean is None


def test_ablate_writes_table_9_and_reuses_finished_runs(tmp_path):
    out = tmp_path / "abl"
    args = ["ablate", "--scenario", "navigation", "--agents", "2", "--seeds", "2", "--steps", "24",
            "--out", str(out), *TINY]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    report = json.loads((out / "ablation.json").read_text())
    assert list(report["variants"]) == [v.name for v in VARIANTS]
    for v in VARIANTS:
        entry = report["variants"][v.name]
        assert set(entry["per_seed"]) == {"0", "1"}
        assert entry["paper_navigation_tsr"] == v.paper_navigation / 100
        config = json.loads((out / v.name / "seed_0" / "config.json").read_text())
        for key, value in v.overrides.items():  # each run really is its variant
            assert config["learner_config"][key] == value
    md = (out / "ablation.md").read_text()
    assert all(v.label in md for v in VARIANTS) and (out / "ablation.png").stat().st_size > 0
    summary = out / "no_agea" / "seed_1" / "summary.json"
    before = summary.stat().st_mtime_ns
    again = CliRunner().invoke(app, args)
    assert again.exit_code == 0, again.output
    assert summary.stat().st_mtime_ns == before  # read back, not retrained


def test_ablate_bad_input_is_one_line_exit_2(tmp_path):
    bad = CliRunner().invoke(app, ["ablate", "--steps", "10", "--out", str(tmp_path), "--set", "gamma=7"])
    assert bad.exit_code == 2 and "gamma" in bad.stderr and bad.stderr.count("\n") == 1, bad.stderr
