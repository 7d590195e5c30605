"""The `iso-mj` command."""

from __future__ import annotations

from typing import Any

import typer
import yaml
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

app = typer.Typer(add_completion=False, no_args_is_help=True, help="iso-mj: MuJoCo multi-robot benchmark.")
console = Console()


@app.callback()
def _root() -> None:
    """iso-mj: MuJoCo multi-robot benchmark (worlds, intention labels, learners, replays)."""


def parse_overrides(pairs: list[str] | None) -> dict[str, Any]:
    """`--set key=value` pairs as a dict; values are read as YAML (numbers, lists, bools)."""
    out: dict[str, Any] = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise typer.BadParameter(f"expected key=value, got {pair!r}", param_hint="--set")
        out[key.strip()] = yaml.safe_load(value)
    return out


def _fail(error: Exception) -> None:
    console.print(f"[red]error:[/red] {error}")
    raise typer.Exit(2)


@app.command("env")
def env_command(
    world: str = typer.Argument(..., help="navigation (more worlds in later versions)"),
    agents: int = typer.Option(4, "--agents", "-n", help="Number of robots."),
    episodes: int = typer.Option(5, "--episodes", "-e", min=1, help="Episodes to run."),
    policy: str = typer.Option("heuristic", "--policy", "-p", help="heuristic | random | checkpoint path"),
    seed: int = typer.Option(0, "--seed", help="Seed of the first episode (episode k uses seed + k)."),
    overrides: list[str] = typer.Option(None, "--set", help="Config override key=value (repeatable)."),
) -> None:
    """Run a scripted policy in a world and print TSR, return, collisions and env steps/s."""
    from iso_mj.config import ConfigError
    from iso_mj.envs import make_env
    from iso_mj.experiment.evaluation import run_episodes
    from iso_mj.experiment.policies import resolve_policy

    try:
        env = make_env(world, n_agents=agents, seed=seed, **parse_overrides(overrides))
        act = resolve_policy(policy, env)
    except (ConfigError, ValueError) as error:
        _fail(error)

    with Progress(
        TextColumn(f"{env.name} n={agents} {policy}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("episodes"), TimeElapsedColumn(), console=console, transient=True,
    ) as progress:
        task = progress.add_task("episodes", total=episodes)
        summary = run_episodes(
            env, act, episodes, seed, on_episode=lambda i, stats: progress.advance(task)
        )
    table = Table(title=f"{env.name}, {agents} robots, {policy} policy, {episodes} episodes (seeds {seed}..{seed + episodes - 1})")
    for column in ("TSR", "mean return", "collisions / episode", "mean length", "env steps/s"):
        table.add_column(column, justify="right")
    table.add_row(
        f"{summary.tsr:.2f}",
        f"{summary.mean_return:.1f}",
        f"{summary.mean_event('collisions'):.1f}",
        f"{sum(summary.lengths) / len(summary.lengths):.0f}",
        f"{summary.steps_per_second:,.0f}",
    )
    console.print(table)


# --------------------------------------------------------------------------- labels

labels_app = typer.Typer(no_args_is_help=True, help="Intention-labelled data sets (paper 3.2.4, Table 2).")
app.add_typer(labels_app, name="labels")


@labels_app.command("collect")
def labels_collect(
    scenario: str = typer.Option(..., "--scenario", "-s", help="World name, e.g. navigation."),
    agents: int = typer.Option(4, "--agents", "-n", help="Number of robots."),
    episodes: int = typer.Option(10, "--episodes", "-e", min=1, help="Episodes to record."),
    policy: str = typer.Option("heuristic", "--policy", "-p", help="heuristic | random | checkpoint path"),
    seed: int = typer.Option(0, "--seed", help="Seed of the first episode (episode k uses seed + k)."),
    out: str = typer.Option(..., "--out", "-o", help="Output .npz file (written atomically)."),
    overrides: list[str] = typer.Option(None, "--set", help="Config override key=value (repeatable)."),
) -> None:
    """Run a policy and write a labelled data set (obs, state, actions, labels, episode ids)."""
    from iso_mj.config import ConfigError
    from iso_mj.envs import make_env
    from iso_mj.experiment.policies import resolve_policy
    from iso_mj.intent.dataset import DatasetError, check_writable, collect_dataset, save_dataset

    try:
        check_writable(out)
        env = make_env(scenario, n_agents=agents, seed=seed, **parse_overrides(overrides))
        act = resolve_policy(policy, env)
        with Progress(
            TextColumn(f"collect {env.name} n={agents} {policy}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("episodes"), TimeElapsedColumn(), console=console, transient=True,
        ) as progress:
            task = progress.add_task("episodes", total=episodes)
            dataset = collect_dataset(env, act, episodes, seed, policy, on_episode=lambda i: progress.advance(task))
        path = save_dataset(dataset, out)
    except (ConfigError, DatasetError, ValueError, OSError) as error:
        _fail(error)
    labelled = int((dataset.labels >= 0).sum())
    console.print(f"wrote {path}: {len(dataset)} steps, {labelled} labels, {episodes} episodes of {env.name}")


# --------------------------------------------------------------------------- gain

gain_app = typer.Typer(no_args_is_help=True, help="GAIN, the intention network, trained alone on labelled data.")
app.add_typer(gain_app, name="gain")


def _print_intent_metrics(title: str, metrics: dict) -> None:
    table = Table(title=title)
    for column in ("intent", "precision", "recall", "support"):
        table.add_column(column, justify="right")
    for name, row in metrics["per_class"].items():
        table.add_row(name, f"{row['precision']:.3f}", f"{row['recall']:.3f}", str(row["support"]))
    console.print(table)
    console.print(f"accuracy {metrics['accuracy']:.3f} (majority-class rate {metrics['majority_rate']:.3f}, n = {metrics['n']})")


@gain_app.command("train")
def gain_train(
    data: str = typer.Option(..., "--data", help="Labelled data set (.npz from `iso-mj labels collect`)."),
    out: str = typer.Option(..., "--out", "-o", help="Output folder: gain.pt, metrics.json, confusion.png."),
    val: str = typer.Option(None, "--val", help="Validation data set; default: a share of the episodes."),
    epochs: int = typer.Option(50, "--epochs", min=1),
    batch: int = typer.Option(32, "--batch", min=1),
    lr: float = typer.Option(5e-4, "--lr", min=0.0),
    patience: int = typer.Option(5, "--patience", min=1, help="Epochs without a better validation loss before stopping."),
    seed: int = typer.Option(0, "--seed"),
    hidden: int = typer.Option(128, "--hidden", min=1),
    heads: int = typer.Option(4, "--heads", min=1),
    layers: int = typer.Option(3, "--layers", min=1),
    attention: str = typer.Option("dense", "--attention", help="dense | sparse | hierarchical | mlp"),
) -> None:
    """Train GAIN on a labelled data set with early stopping; print held-out metrics."""
    from iso_mj.models.gain import GAINConfig
    from iso_mj.models.gain_training import train_gain

    try:
        config = GAINConfig(hidden=hidden, heads=heads, layers=layers, attention=attention)
        metrics = train_gain(data, out, config, val, epochs=epochs, batch=batch, lr=lr, patience=patience, seed=seed)
    except (ValueError, OSError) as error:
        _fail(error)
    held_out = val if val else f"a held-out share of the episodes of {data}"
    _print_intent_metrics(f"GAIN on {held_out} (best epoch {metrics['best_epoch']})", metrics["val"])
    console.print(f"checkpoint {metrics['checkpoint']}; metrics in {out}/metrics.json, confusion matrix {out}/confusion.png")


@gain_app.command("eval")
def gain_eval(
    checkpoint: str = typer.Option(..., "--checkpoint", help="gain.pt written by `iso-mj gain train`."),
    data: str = typer.Option(..., "--data", help="Labelled data set to evaluate on."),
    out: str = typer.Option(None, "--out", "-o", help="Also write metrics.json and confusion.png here."),
) -> None:
    """Accuracy, per-class precision/recall and the confusion matrix of a GAIN checkpoint."""
    from iso_mj.models.gain_training import evaluate_gain

    try:
        metrics = evaluate_gain(checkpoint, data, out_dir=out)
    except (ValueError, OSError) as error:
        _fail(error)
    _print_intent_metrics(f"GAIN {checkpoint} on {data}", metrics)
