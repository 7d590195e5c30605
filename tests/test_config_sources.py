"""One source for each default: GAIN's settings and the CLI's options come from the config models.

GAINConfig holds GAIN's sizes; ISO-MAGCG's learner configs take their GAIN fields from it
(iso_mj.learners.gain_settings), and `iso-mj gain train` / `iso-mj train` build their
options from GAINConfig and RunConfig (iso_mj.cli_options). These tests fail if a copy
creeps back: a field re-typed in a learner config, an option whose shown default is not the
model's, a model field without its option.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import typer
from pydantic import BaseModel, Field
from typer.testing import CliRunner

from iso_mj.cli import app
from iso_mj.cli_options import default_text, model_options
from iso_mj.experiment.run_config import RunConfig
from iso_mj.learners.base import learner_config
from iso_mj.learners.gain_settings import GAIN_SETTINGS
from iso_mj.models.gain_config import GAINConfig, GAINTrainingConfig

ROOT = Path(__file__).resolve().parents[1]
cli = CliRunner()


@pytest.mark.parametrize("learner", ["iso_magcg", "iso_magcg_replay"])
def test_learner_gain_fields_are_gainconfigs_own(learner):
    cfg = learner_config(learner, {})
    cls = type(cfg)
    for name, field in GAIN_SETTINGS.items():
        mine, theirs = cls.model_fields[name], GAINConfig.model_fields[field]
        assert mine.default == theirs.default and mine.description == theirs.description, name
        assert mine.metadata == theirs.metadata, f"{name}: bounds differ from GAINConfig.{field}"
        for klass in cls.__mro__:  # written in no learner config class: generated only
            if klass.__name__ != "GAINSettings":
                assert name not in klass.__dict__.get("__annotations__", {}), f"{klass.__name__} re-types {name}"
    built = cfg.gain_config(obs_dim=7, n_intents=4)
    assert (built.hidden, built.heads, built.layers, built.attention, built.lambda_kl) == (128, 4, 3, "dense", 0.1)
    with pytest.raises(ValueError, match="gain_hidden=10.*divisible"):
        learner_config(learner, {"gain_hidden": 10})
    assert learner_config(learner, {"gain_hidden": 10, "gain": False}).gain_hidden == 10  # GAIN off: unused


def test_saved_run_configs_still_load():
    """Checkpoints and config.json keep the flat names (gain_hidden, ...): older runs load as they are."""
    saved = sorted((ROOT / "results").glob("**/iso_magcg/seed_0/config.json"))
    assert saved, "no stored ISO-MAGCG run config to check against"
    for path in saved:
        stored = json.loads(path.read_text())
        dump = learner_config(stored["learner"], stored["learner_config"]).model_dump(mode="json")
        assert {k: dump[k] for k in stored["learner_config"]} == stored["learner_config"], path  # later fields aside


def test_train_gain_defaults_are_the_training_configs():
    import inspect

    from iso_mj.models.gain_training import train_gain

    params = inspect.signature(train_gain).parameters
    for name, info in GAINTrainingConfig.model_fields.items():
        assert params[name].default == info.default, name
    with pytest.raises(ValueError, match="dropout"):
        train_gain("unused.npz", "unused", dropout=1.0)  # checked by the model before anything is read


def _help(args: list[str]) -> str:
    result = cli.invoke(app, [*args, "--help"], env={"COLUMNS": "400"})
    assert result.exit_code == 0, result.output
    return result.output


def _shown_default(text: str, flag: str) -> str:
    line = next(ln for ln in text.splitlines() if re.search(rf"{re.escape(flag)}\b", ln))
    return re.search(r"\[default: \(?(.*?)\)?\]", line).group(1)


@pytest.mark.parametrize("args, model, skip, renamed", [
    (["train"], RunConfig, (), {}),
    (["gain", "train"], GAINConfig, ("obs_dim", "n_intents"), {}),
    (["gain", "train"], GAINTrainingConfig, (), {}),
])
def test_every_field_has_its_option_with_the_models_default(args, model, skip, renamed):
    text = _help(args)
    for field in model.model_fields:
        if field in skip:
            continue
        flag = renamed.get(field, "--" + field.replace("_", "-"))
        assert flag in text, f"{' '.join(args)} has no {flag} for {model.__name__}.{field}"
        assert _shown_default(text, flag) == default_text(model, field), flag


def test_old_spellings_still_work_and_errors_are_one_line(tmp_path):
    text = _help(["gain", "train"])
    assert "--radius" in text and "--groups" in text  # kept as aliases of --sparse-radius, --n-groups
    bad = cli.invoke(app, ["train", "--out", str(tmp_path / "run"), "--steps", "0", "--no-progress"])
    assert bad.exit_code == 2 and bad.stderr.count("\n") == 1 and "steps" in bad.stderr and ">= 1" in bad.stderr.replace(
        "greater than or equal to 1", ">= 1"), bad.stderr
    bad = cli.invoke(app, ["gain", "train", "--data", str(tmp_path / "none.npz"), "--out", str(tmp_path / "g"), "--heads", "3"])
    assert bad.exit_code == 2 and bad.stderr.count("\n") == 1 and "divisible" in bad.stderr, bad.stderr
    bad = cli.invoke(app, ["gain", "train", "--data", "x.npz", "--out", str(tmp_path / "g"), "--attention", "star"])
    assert bad.exit_code == 2 and bad.stderr.count("\n") == 1 and "'star'" in bad.stderr and "'mlp'" in bad.stderr, bad.stderr


class _Toy(BaseModel):
    size: int = Field(3, ge=1, description="How big.")
    mode: str = Field("a", description="Which.")
    on: bool = Field(True, description="Switch.")
    pair: tuple[int, int] = Field((1, 2), description="No CLI form: --set only.")


def test_model_options_pass_only_what_was_given():
    toy = typer.Typer()
    seen = []

    @toy.command()
    @model_options(_Toy, param="values", names={"size": ("--size", "-s")})
    def show(name: str = typer.Option("x", "--name"), values: dict | None = None) -> None:
        seen.append((name, values))

    assert cli.invoke(toy, []).exit_code == 0
    assert cli.invoke(toy, ["-s", "5", "--no-on", "--mode", "b"]).exit_code == 0
    assert seen == [("x", {}), ("x", {"size": 5, "on": False, "mode": "b"})]
    assert "--pair" not in cli.invoke(toy, ["--help"]).output
    with pytest.raises(ValueError, match="no fields"):
        model_options(_Toy, param="values", only=("sise",))


@pytest.mark.parametrize("args, names", [
    (["train", "--steps", "abc", "--out", "x"], "--steps"),
    (["train"], "--out"),
    (["env", "navigation", "--bogus", "1"], "--bogus"),
    (["trian"], "train"),
])
def test_command_line_errors_are_one_line_too(args, names):
    """typer's own parse errors (not only the commands' ConfigErrors) come out as one line."""
    for columns in ("30", "300"):
        bad = cli.invoke(app, args, env={"COLUMNS": columns})
        assert bad.exit_code == 2, bad.output
        assert bad.stderr.count("\n") == 1 and bad.stderr.startswith("error: ") and names in bad.stderr, bad.stderr


def test_no_arguments_still_print_the_help():
    result = cli.invoke(app, [])
    assert result.exit_code == 2 and "train" in result.output and "error:" not in result.output
