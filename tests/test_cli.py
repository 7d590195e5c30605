"""The `iso-mj` command: figures printed, bad input exits 2 with a clear message."""

from typer.testing import CliRunner

from iso_mj.cli import app
from iso_mj.intent.dataset import load_dataset

cli = CliRunner()


def test_env_prints_tsr_return_collisions_and_steps_per_second():
    result = cli.invoke(app, ["env", "navigation", "--agents", "2", "--episodes", "2", "--policy", "heuristic"])
    assert result.exit_code == 0, result.output
    for column in ("TSR", "mean return", "collisions", "env steps/s"):
        assert column in result.output


def test_env_bad_input_exits_2_naming_the_problem():
    bad = cli.invoke(app, ["env", "navigation", "--agents", "0"])
    assert bad.exit_code == 2 and "n_agents" in bad.output
    bad = cli.invoke(app, ["env", "navigation", "--policy", "clever"])
    assert bad.exit_code == 2 and "heuristic" in bad.output
    bad = cli.invoke(app, ["env", "navigation", "--set", "max_speeed=3"])
    assert bad.exit_code == 2 and "max_speeed" in bad.output


def test_labels_collect_writes_a_dataset_and_fails_fast_on_a_bad_path(tmp_path):
    out = tmp_path / "nav.npz"
    result = cli.invoke(app, ["labels", "collect", "--scenario", "navigation", "--agents", "2", "--episodes", "1",
                              "--policy", "noisy:0.5", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert load_dataset(out).meta["policy"] == "noisy:0.5"
    missing = tmp_path / "nowhere" / "nav.npz"
    bad = cli.invoke(app, ["labels", "collect", "--scenario", "navigation", "--out", str(missing)])
    assert bad.exit_code == 2 and "does not exist" in bad.output and not missing.parent.exists()
