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
    assert bad.exit_code == 2 and not missing.parent.exists()
    # what a user sees: exactly one line on stderr, the same at any terminal width
    lines = bad.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "does not exist" in lines[0], bad.stderr


def test_errors_are_one_line_whatever_the_terminal_width(tmp_path):
    missing = tmp_path / ("a-very-long-folder-name-" * 6) / "nav.npz"
    for columns in ("20", "400"):
        bad = cli.invoke(app, ["labels", "collect", "--scenario", "navigation", "--out", str(missing)],
                         env={"COLUMNS": columns})
        assert bad.exit_code == 2
        assert bad.stderr.count("\n") == 1 and str(missing.parent) in bad.stderr, bad.stderr


def test_python_dash_m_runs_the_cli():
    import subprocess
    import sys

    for module in ("iso_mj", "iso_mj.cli"):
        done = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0 and "train" in done.stdout and "labels" in done.stdout, (module, done.stderr)


def test_help_and_algos_show_bracketed_text_that_rich_would_read_as_markup():
    """Descriptions such as "[s, o_i, id_i]" and "W[h_i||h_j]" reach the screen whole."""
    settings = cli.invoke(app, ["algos", "mappo"], env={"COLUMNS": "200"})
    assert settings.exit_code == 0 and "[s, o_i, id_i]" in settings.stdout
    helped = cli.invoke(app, ["gain", "train", "--help"], env={"COLUMNS": "200"})
    assert helped.exit_code == 0 and "W[h_i||h_j]" in helped.stdout


def test_set_values_read_as_yaml_with_exponent_floats_as_numbers():
    from iso_mj.cli import parse_overrides

    got = parse_overrides(["lr=1e-3", "clip=2.5E+1", "hidden=[64, 64]", "name=1e3x", "on=true"])
    assert got == {"lr": 0.001, "clip": 25.0, "hidden": [64, 64], "name": "1e3x", "on": True}
    assert isinstance(got["lr"], float)  # PyYAML alone gives the string '1e-3'
