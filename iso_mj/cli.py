"""The `iso-mj` command."""

from __future__ import annotations

import re
import sys
from typing import Any

import typer
import yaml
from typer.core import TyperGroup
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from iso_mj.cli_options import model_options  # options generated from the config models
from iso_mj.config import WorldConfig
from iso_mj.experiment.ablate import ABLATIONS  # one source for --ablate and `ablate`
from iso_mj.experiment.run_config import RunConfig
from iso_mj.models.gain_config import GAINConfig, GAINTrainingConfig


def _user_error(error: BaseException) -> str | None:
    """The one-line message of an error caused by bad input (a config, a layout, a file, a
    full or read-only disk), or None for anything else: that is a bug, and keeps its traceback."""
    import errno

    from iso_mj.config import ConfigError
    from iso_mj.experiment.checkpoints import CheckpointError
    from iso_mj.experiment.run_folder import RunFolderError
    from iso_mj.intent.dataset import DatasetError
    from iso_mj.sim import PhysicsError, PlacementError

    if isinstance(error, (ConfigError, PlacementError, PhysicsError, CheckpointError, RunFolderError, DatasetError)):
        return str(error)
    if isinstance(error, OSError) and error.errno in (errno.ENOSPC, errno.EDQUOT):
        return f"cannot write {error.filename or 'the output'}: the disk is full ({error.strerror}); free some space or choose another output folder"
    if isinstance(error, OSError) and error.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return f"cannot write {error.filename or 'the output'}: {error.strerror}; choose a folder you can write to"
    return None


class _Commands(TyperGroup):
    """The command group: a failure from bad input anywhere in a command (one the command did
    not catch itself, e.g. a layout that cannot be placed at the first reset or a disk that
    fills up mid-run) becomes one line on stderr and exit status 2 (`_fail`)."""

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except Exception as error:
            message = _user_error(error)
            if message is None:
                raise
            _fail(ValueError(message))

    def main(self, *args: Any, **kwargs: Any) -> Any:
        """As typer's, but an error in the command line itself (an unknown, missing or badly
        typed option) is also one line on stderr, naming the command: typer's own report is a
        box of several lines that reads differently at every terminal width."""
        from typer._click.exceptions import ClickException  # typer vendors click; not re-exported

        if not kwargs.get("standalone_mode", True):
            return super().main(*args, **kwargs)
        kwargs["standalone_mode"] = False  # errors come back here instead of being printed
        try:
            code = super().main(*args, **kwargs)  # the exit code of a typer.Exit, else the command's value
        except ClickException as error:
            if type(error).__name__ != "NoArgsIsHelpError":  # that one has printed the help already
                ctx = getattr(error, "ctx", None)
                where = f"{ctx.command_path}: " if ctx is not None else ""
                hint = f" (see {ctx.command_path} --help)" if ctx is not None else ""
                typer.echo(f"error: {where}{' '.join(error.format_message().split())}{hint}", err=True)
            sys.exit(error.exit_code)
        except typer.Abort:
            typer.echo("aborted", err=True)
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)


app = typer.Typer(cls=_Commands, add_completion=False, no_args_is_help=True, help="iso-mj: MuJoCo multi-robot benchmark.")
console = Console(markup=False)  # what we print is data (paths, "[s, o_i]"), never Rich markup


@app.callback()
def _root() -> None:
    """iso-mj: MuJoCo multi-robot benchmark (worlds, intention labels, learners, replays)."""


_EXPONENT_FLOAT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def parse_overrides(pairs: list[str] | None) -> dict[str, Any]:
    """`--set key=value` pairs as a dict; values are read as YAML (numbers, lists, bools).
    ConfigError (one line: which pair, what is wrong) for a pair that is not key=value or
    whose value is not YAML."""
    from iso_mj.config import ConfigError

    out: dict[str, Any] = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {pair!r}: expected key=value, e.g. --set max_steps=100")
        try:
            parsed = yaml.safe_load(value)
            if isinstance(parsed, str) and _EXPONENT_FLOAT.fullmatch(parsed.strip()):
                parsed = float(parsed)  # PyYAML (YAML 1.1) reads 1e-3 as a string; YAML 1.2 as a float
            out[key.strip()] = parsed
        except yaml.YAMLError as error:
            problem = getattr(error, "problem", None) or str(error).splitlines()[0]
            raise ConfigError(
                f"--set {pair!r}: the value {value!r} is not valid YAML ({problem}); write numbers, true/false, "
                "lists such as [0.4, 0.9], or quote a string"
            ) from None
    return out


def _fail(error: Exception, code: int = 2) -> None:
    """One line on stderr naming the problem, then exit `code` (2: bad input).

    Written with plain ``typer.echo``, not rich: rich wraps at the terminal's width, so the
    same error would read differently (and break mid-word) on every terminal."""
    message = " ".join(str(error).split())  # one line, whatever the error's own newlines
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


# The world's own defaults (its config, then its scenario YAML) decide what an option left out is.
_WORLD_DEFAULT = "the world's own: its config, then scenarios/<world>.yaml"
_AGENTS = dict(only=("n_agents",), names={"n_agents": ("--agents", "-n")}, defaults={"n_agents": _WORLD_DEFAULT})


def _sampled_option() -> Any:
    return typer.Option(False, "--sampled", help="A checkpoint policy samples its actions (as in training) "
                                                  "instead of taking the greedy ones (as in evaluation).")


@app.command("env")
@model_options(WorldConfig, param="world_options", **_AGENTS)
def env_command(
    world: str = typer.Argument(..., help="navigation | collection | defense"),
    episodes: int = typer.Option(5, "--episodes", "-e", min=1, help="Episodes to run."),
    policy: str = typer.Option("heuristic", "--policy", "-p", help="heuristic | random | noisy[:EPS] | checkpoint path"),
    sampled: bool = _sampled_option(),
    seed: int = typer.Option(0, "--seed", help="Seed of the first episode (episode k uses seed + k)."),
    overrides: list[str] = typer.Option(None, "--set", help="Config override key=value (repeatable)."),
    num_envs: int = typer.Option(1, "--num-envs", min=1, help="Worlds stepped together (results do not depend on it)."),
    threads: int = typer.Option(1, "--threads", min=1, help="Rollout worker processes (1: this process)."),
    world_options: dict[str, Any] | None = None,  # --agents, if given (filled by model_options)
) -> None:
    """Run a policy in a world and print TSR, return, collisions and env steps/s. A checkpoint
    plays in the env settings it trained with (team size, reward and observation options);
    --agents and --set go on top."""
    from iso_mj.config import ConfigError
    from iso_mj.worlds import make_env
    from iso_mj.experiment.evaluation import run_episodes
    from iso_mj.experiment.policies import checkpoint_env_settings, checkpoint_payload, resolve_policy

    try:
        # a checkpoint (loaded once) plays in the env settings it trained with; --agents and --set go on top
        checkpoint = checkpoint_payload(policy)
        config = {**checkpoint_env_settings(checkpoint, world), **(world_options or {}), **parse_overrides(overrides)}
        env = make_env(world, seed=seed, **config)
        act = resolve_policy(policy, env, explore=sampled, payload=checkpoint)
    except (ConfigError, ValueError) as error:
        _fail(error)

    agents = len(env.possible_agents)
    worlds = env if num_envs == 1 else (lambda i: env if i == 0 else make_env(world, seed=seed, **config))
    with Progress(
        TextColumn(f"{env.name} n={agents} {policy}{' (sampled)' if sampled else ''}", markup=False), BarColumn(),
        MofNCompleteColumn(), TextColumn("episodes"), TimeElapsedColumn(), console=console, transient=True,
    ) as progress:
        task = progress.add_task("episodes", total=episodes)
        summary = run_episodes(
            worlds, act, episodes, seed, on_episode=lambda i, stats: progress.advance(task),
            num_envs=num_envs, threads=threads,
        )
    table = Table(
        title=f"{env.name}, {agents} robots, {policy} policy{' (sampled)' if sampled else ''}, {episodes} episodes "
              f"(seeds {seed}..{seed + episodes - 1})",
        caption="world events (collisions, deliveries, interceptions, ...) are means per episode",
    )
    # The world's own episode counts (collisions, deliveries, interceptions, ...) per episode.
    events = sorted(summary.events)
    for column in ("TSR", "mean return", *(e.replace("_", " ") for e in events), "mean length", "env steps/s"):
        table.add_column(column, justify="right")
    table.add_row(
        f"{summary.tsr:.2f}",
        f"{summary.mean_return:.1f}",
        *(f"{summary.mean_event(e):.1f}" for e in events),
        f"{sum(summary.lengths) / len(summary.lengths):.0f}",
        f"{summary.steps_per_second:,.0f}",
    )
    console.print(table)


# --------------------------------------------------------------------------- labels

labels_app = typer.Typer(no_args_is_help=True, help="Intention-labelled data sets (paper 3.2.4, Table 2).")
app.add_typer(labels_app, name="labels")


@labels_app.command("collect")
@model_options(WorldConfig, param="world_options", **_AGENTS)
def labels_collect(
    scenario: str = typer.Option(..., "--scenario", "-s", help="World name, e.g. navigation."),
    episodes: int = typer.Option(10, "--episodes", "-e", min=1, help="Episodes to record."),
    policy: str = typer.Option("heuristic", "--policy", "-p", help="heuristic | random | noisy[:EPS] | checkpoint path"),
    seed: int = typer.Option(0, "--seed", help="Seed of the first episode (episode k uses seed + k)."),
    out: str = typer.Option(..., "--out", "-o", help="Output .npz file (written atomically)."),
    overrides: list[str] = typer.Option(None, "--set", help="Config override key=value (repeatable)."),
    num_envs: int = typer.Option(1, "--num-envs", min=1, help="Worlds stepped together (the data set does not depend on it)."),
    threads: int = typer.Option(1, "--threads", min=1, help="Rollout worker processes (1: this process)."),
    world_options: dict[str, Any] | None = None,  # --agents, if given (filled by model_options)
) -> None:
    """Run a policy and write a labelled data set (obs, state, actions, labels, episode ids)."""
    from iso_mj.config import ConfigError
    from iso_mj.worlds import make_env
    from iso_mj.experiment.policies import resolve_policy
    from iso_mj.intent.dataset import DatasetError, check_writable, collect_dataset, save_dataset

    try:
        check_writable(out)
        config = {**(world_options or {}), **parse_overrides(overrides)}
        env = make_env(scenario, seed=seed, **config)
        agents = len(env.possible_agents)
        act = resolve_policy(policy, env)
        worlds = env if num_envs == 1 else (lambda i: env if i == 0 else make_env(scenario, seed=seed, **config))
        with Progress(
            TextColumn(f"collect {env.name} n={agents} {policy}", markup=False), BarColumn(), MofNCompleteColumn(),
            TextColumn("episodes"), TimeElapsedColumn(), console=console, transient=True,
        ) as progress:
            task = progress.add_task("episodes", total=episodes)
            dataset = collect_dataset(worlds, act, episodes, seed, policy, on_episode=lambda i: progress.advance(task),
                                      num_envs=num_envs, threads=threads)
        path = save_dataset(dataset, out)
    except (ConfigError, DatasetError, ValueError, OSError) as error:
        _fail(error)
    labelled = int((dataset.labels >= 0).sum())
    console.print(f"wrote {path}: {len(dataset)} steps, {labelled} labels, {episodes} episodes of {env.name}")



def _fmt_share(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


@labels_app.command("stats")
def labels_stats(
    file: str = typer.Argument(..., help="Labelled data set (.npz from `iso-mj labels collect`)."),
    as_json: bool = typer.Option(False, "--json", help="Print the table as JSON instead."),
    max_windows: int = typer.Option(1500, "--max-windows", min=2, help="Windows clustered for the navigation agreement (DTW is N^2)."),
    seed: int = typer.Option(0, "--seed", help="Seed of that subsample."),
) -> None:
    """The paper's Table 2 for a data set: labels, class distribution, auto-check pass rate, agreement."""
    import json

    from iso_mj.intent.dataset import DatasetError, load_dataset
    from iso_mj.worlds import label_quality

    try:
        q = label_quality(load_dataset(file), max_windows=max_windows, seed=seed)
    except (DatasetError, ValueError, OSError) as error:
        _fail(error)
    if as_json:
        typer.echo(json.dumps(q, indent=2))
        return
    check, agreement = q["auto_check"], q["agreement"]
    table = Table(title=f"{file}: {q['env'] or q['world']}, {q['n_agents']} robots, {q['policy'] or '?'} policy, "
                        f"{q['episodes']} episodes, {q['steps']} steps")
    for column in ("intent", "labels", "share", "auto-check pass", "checked"):
        table.add_column(column, justify="right")
    for name, row in q["class_distribution"].items():
        per = check["per_intent"][name] if check["available"] else None
        table.add_row(
            name, str(row["count"]), _fmt_share(row["share"]),
            _fmt_share(per["pass_rate"]) if per else "-", str(per["n_checked"]) if per else "-",
        )
    table.add_section()
    table.add_row(
        "total", str(q["total_labels"]), "1.000" if q["total_labels"] else "-",
        _fmt_share(check["pass_rate"]) if check["available"] else "n/a",
        str(check["n_checked"]) if check["available"] else "-",
    )
    console.print(table)
    if not check["available"]:
        console.print(f"auto-check: n/a ({check['reason']})")
    if agreement["available"]:
        console.print(
            f"agreement {_fmt_share(agreement['agreement'])}, Cohen's kappa {_fmt_share(agreement['kappa'])} "
            f"(n = {agreement['n']}): {agreement['labeller_a']} vs {agreement['labeller_b']}"
        )
        if agreement.get("mapping"):
            console.print("cluster mapping: " + ", ".join(f"{c} -> {v}" for c, v in agreement["mapping"].items()))
    else:
        console.print(f"agreement: n/a ({agreement['reason']})")
    if q["unlabelled_in_play"]:
        console.print(f"{q['unlabelled_in_play']} robot-steps in play carry no label")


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
@model_options(GAINConfig, param="gain", exclude=("obs_dim", "n_intents"),  # those two come from the data set
               names={"sparse_radius": ("--sparse-radius", "--radius"), "n_groups": ("--n-groups", "--groups")})
@model_options(GAINTrainingConfig, param="training")
def gain_train(
    data: str = typer.Option(..., "--data", help="Labelled data set (.npz from `iso-mj labels collect`)."),
    out: str = typer.Option(..., "--out", "-o", help="Output folder: gain.pt, metrics.json, confusion.png."),
    val: str = typer.Option(None, "--val", help="Validation data set; default: a share of the episodes."),
    gain: dict[str, Any] | None = None,  # the GAINConfig options given (filled by model_options)
    training: dict[str, Any] | None = None,  # the GAINTrainingConfig options given
) -> None:
    """Train GAIN on a labelled data set with early stopping; print held-out metrics."""
    from iso_mj.config import ConfigError, validate
    from iso_mj.models.gain_training import train_gain

    try:
        config = validate(GAINConfig, gain, "gain")
        metrics = train_gain(data, out, config, val, **(training or {}))
    except (ConfigError, ValueError, OSError) as error:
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


# ---------------------------------------------------------------------------- train (runner + learners)



def split_train_overrides(pairs: list[str] | None) -> tuple[dict, dict, dict]:
    """`--set` pairs for `train`: `env.key=v` -> the world, `run.key=v` -> the run, `key=v` or
    `learner.key=v` -> the learner's config."""
    env, run, learner = {}, {}, {}
    for key, value in parse_overrides(pairs).items():
        scope, dot, rest = key.partition(".")
        if dot and scope == "env":
            env[rest] = value
        elif dot and scope == "run":
            run[rest] = value
        elif dot and scope == "learner":
            learner[rest] = value
        else:
            learner[key] = value
    return env, run, learner


@app.command("train")
@model_options(RunConfig, param="run", names={"steps": ("--steps",)})
@model_options(WorldConfig, param="world_options", **_AGENTS)
def train_command(
    scenario: str = typer.Option("navigation", "--scenario", help="World name (navigation, collection, defense, ...)."),
    algo: str = typer.Option("iso_magcg", "--algo", help="Learner (iso_magcg, random, ...)."),
    out: str = typer.Option(..., "--out", "-o", help="Run folder: config, metrics.jsonl, summary.json, checkpoint.pt."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its checkpoint."),
    force: bool = typer.Option(False, "--force", help="Replace the run already in --out (its checkpoint, metrics and summary)."),
    ablate: list[str] = typer.Option(None, "--ablate", help="gain | attention | iso | agea (repeatable)."),
    heads: int = typer.Option(None, "--heads", help=f"The learner's gain_heads: {GAINConfig.model_fields['heads'].description}"),
    overrides: list[str] = typer.Option(None, "--set", help=(
        "key=value (learner; `iso-mj algos NAME` lists its fields), env.key=value (world), run.key=value; "
        "a --set value wins over the option of the same field.")),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show the progress bar."),
    record_every: int = typer.Option(0, "--record-every", min=0,
                                     help="Write an evaluation replay (.rrd) every K evaluations into --out/replays (0: none)."),
    run: dict[str, Any] | None = None,  # the RunConfig options given (filled by model_options)
    world_options: dict[str, Any] | None = None,  # --agents, if given
) -> None:
    """Train a learner; results in --out (summary.json has tsr, acr, ce, cs, intent_accuracy, ...)."""
    from iso_mj.config import ConfigError
    from iso_mj.worlds import make_env
    from iso_mj.experiment.checkpoints import CheckpointError
    from iso_mj.experiment.run_config import validate_run
    from iso_mj.experiment.run_folder import RunFolderError
    from iso_mj.experiment.runner import RichProgress, RunError, Runner

    try:
        env_over, run_over, learner_over = split_train_overrides(overrides)
        for name in ablate or []:
            if name not in ABLATIONS:
                raise ConfigError(f"unknown --ablate {name!r}; allowed: {', '.join(ABLATIONS)}")
            learner_over.update(ABLATIONS[name])
        if heads is not None:
            learner_over["gain_heads"] = heads
        from iso_mj.experiment.adapt import adapt_env  # value-based learners on Box worlds: DiscretiseActions

        run_cfg = validate_run({**(run or {}), **run_over})
        seed = run_cfg.seed
        env_over = {**(world_options or {}), **env_over}
        probe = make_env(scenario, seed=seed, **env_over)  # fail early on a bad world config
        agents = len(probe.possible_agents)
        _, adapted = adapt_env(algo, probe)
        callbacks = [RichProgress(f"{algo} {scenario} n={agents}", console=console)] if progress else []
        replays = None
        if record_every:
            from iso_mj.viz.replays import EvalReplays

            replays = EvalReplays(lambda: adapt_env(algo, make_env(scenario, seed=seed, **env_over))[0],
                                  out, record_every, seed)
            callbacks.append(replays)
        runner = Runner(lambda i: adapt_env(algo, make_env(scenario, seed=seed, **env_over))[0], algo,
                        run_cfg, learner_over, out=out, callbacks=callbacks, resume=resume,
                        meta={"world": re.sub(r"_v\d+$", "", scenario), "n_agents": agents, "env": env_over, **adapted},
                        force=force)
        summary = runner.run()
    except (ConfigError, CheckpointError, RunFolderError) as error:
        _fail(error)
    except RunError as error:
        _fail(RuntimeError(f"run stopped: {error}"), code=1)
    table = Table(title=f"{algo} on {scenario}, {agents} robots, {summary['env_steps']} env steps (seed {seed})")
    keys = ("tsr", "tsr_sampled", "acr", "acr_sampled", "ce", "cs", "intent_accuracy", "env_steps_per_s")
    for key in keys:
        table.add_column(key, justify="right")
    table.add_row(*("n/a" if summary.get(k) is None else f"{summary[k]:.3g}" for k in keys))
    console.print(table)
    console.print(f"results in {out} (checkpoint {summary['checkpoint']})")
    if replays is not None and replays.written:
        console.print(f"evaluation replays: {', '.join(map(str, replays.written))}")
        console.print(f"open one with: iso-mj replay {replays.written[-1]}")


@app.command("eval")
def eval_command(
    checkpoint: str = typer.Option(..., "--checkpoint", "-c", help="A run's checkpoint.pt (or its run folder)."),
    noise: str = typer.Option("0", "--noise", help="Comma-separated observation-noise sigmas, e.g. 0,0.05,0.1,0.2,0.3."),
    episodes: int = typer.Option(20, "--episodes", "-e", min=1, help="Episodes per sigma (the same seeds for each)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the first episode (episode k uses seed + k), and of the noise."),
    num_envs: int = typer.Option(1, "--num-envs", min=1, help="Worlds stepped together."),
    threads: int = typer.Option(1, "--threads", min=1, help="Rollout worker processes (1: this process)."),
    out: str = typer.Option(None, "--out", "-o", help="Folder for noise.json and noise.png (default: the checkpoint's folder)."),
    scenario: str = typer.Option(None, "--scenario", help="World (default: the one the checkpoint was trained on)."),
    agents: int = typer.Option(None, "--agents", "-n", help="Robots (default: the checkpoint's)."),
    overrides: list[str] = typer.Option(None, "--set", help="World config override key=value (repeatable)."),
) -> None:
    """Evaluate a checkpoint, greedy and sampled, under observation noise (ObservationNoise):
    a table here, noise.json and a PNG of TSR and ACR against sigma."""
    from pathlib import Path

    from iso_mj.config import ConfigError
    from iso_mj.experiment.checkpoints import CheckpointError
    from iso_mj.experiment.evaluation import PAPER_NOISE_CLAIM, noise_sweep, write_noise_report

    try:
        sigmas = [float(x) for x in noise.split(",") if x.strip()]
    except ValueError:
        _fail(ValueError(f"--noise {noise!r}: expected comma-separated numbers, e.g. 0,0.05,0.1"))
    ck = Path(checkpoint)
    folder = Path(out) if out else (ck if ck.is_dir() else ck.parent)
    if not folder.is_dir():
        _fail(FileNotFoundError(f"cannot write the report: folder {folder} does not exist"))
    try:
        with Progress(TextColumn(f"eval {checkpoint}", markup=False), BarColumn(), MofNCompleteColumn(), TextColumn("episodes"),
                      TimeElapsedColumn(), console=console, transient=True) as progress:
            task = progress.add_task("episodes", total=2 * episodes * len(sigmas))
            result = noise_sweep(str(checkpoint), sigmas, episodes, seed, num_envs=num_envs, threads=threads,
                                 world=scenario, n_agents=agents, overrides=parse_overrides(overrides),
                                 on_episode=lambda: progress.advance(task))
        write_noise_report(result, folder / "noise.json", folder / "noise.png")
    except (ConfigError, CheckpointError, ValueError, OSError) as error:
        _fail(error)

    def fmt(x, spec=".3f"):
        return "n/a" if x is None else format(x, spec)

    table = Table(title=f"{result['world']} n={result['n_agents']}: {episodes} episodes per σ (seeds {seed}..{seed + episodes - 1}); "
                        "TSR = greedy actions (the headline), sampled beside it")
    for column in ("σ", "TSR", "TSR sampled", "ACR", "ACR sampled", "TSR drop %", "TSR drop % sampled"):
        table.add_column(column, justify="right")
    for r in result["rows"]:
        table.add_row(f"{r['sigma']:g}", fmt(r["tsr"]), fmt(r["tsr_sampled"]), fmt(r["acr"], ".1f"), fmt(r["acr_sampled"], ".1f"),
                      fmt(r["tsr_drop_percent"], ".1f"), fmt(r["tsr_drop_percent_sampled"], ".1f"))
    console.print(table)
    at = next((r for r in result["rows"] if r["sigma"] == PAPER_NOISE_CLAIM["sigma"]), None)
    if at is not None:
        console.print(f"paper: σ = {PAPER_NOISE_CLAIM['sigma']} costs {PAPER_NOISE_CLAIM['tsr_drop_percent']}% TSR; "
                      f"here: {fmt(at['tsr_drop_percent'], '.1f')} % (greedy), {fmt(at['tsr_drop_percent_sampled'], '.1f')} % (sampled)"
                      + (" (n/a: no success at σ = 0 to lose)" if None in (at["tsr_drop_percent"], at["tsr_drop_percent_sampled"])
                         else "; a negative drop is a gain"))
    console.print(f"wrote {folder / 'noise.json'} and {folder / 'noise.png'}")


@app.command("ablate")
def ablate_command(
    scenario: str = typer.Option("navigation", "--scenario", help="World name."),
    agents: int = typer.Option(4, "--agents", "-n", help="Number of robots."),
    seeds: int = typer.Option(3, "--seeds", min=1, help="Seeds per variant (0 .. seeds-1)."),
    steps: int = typer.Option(200_000, "--steps", min=1, help="Env steps per run."),
    out: str = typer.Option("runs/ablate", "--out", "-o", help="Folder: one run per variant and seed, ablation.{md,json,png}."),
    jobs: int = typer.Option(1, "--jobs", min=1, help="Runs at once, one process each."),
    overrides: list[str] = typer.Option(None, "--set", help="key=value (learner), env.key=value, run.key=value."),
) -> None:
    """The paper's Table 9: complete, w/o GAIN, w/o attention, w/o ISO, w/o AGEA, K = 1; mean ± 95% interval."""
    from tqdm import tqdm

    from iso_mj.config import ConfigError
    from iso_mj.experiment.ablate import VARIANTS, run_ablation
    from iso_mj.experiment.runner import RunError

    try:
        env_over, run_over, learner_over = split_train_overrides(overrides)
        bar = tqdm(total=len(VARIANTS) * seeds, desc=f"ablate {scenario} n={agents}", unit="run")

        def on_run(variant: str, seed: int, summary: dict) -> None:
            bar.set_postfix_str(f"{variant} seed {seed}: TSR {summary.get('tsr')}")
            bar.update()

        try:
            report = run_ablation(scenario, agents, seeds, steps, out, env_overrides=env_over, run_overrides=run_over,
                                  learner_overrides=learner_over, jobs=jobs, on_run=on_run)
        except BaseException:
            bar.leave = False  # wipe the bar before the error line (closed later, it would print below it)
            raise
        finally:
            bar.close()
    except (ConfigError, ValueError, OSError) as error:
        _fail(error)
    except RunError as error:
        _fail(RuntimeError(f"run stopped: {error}"), code=1)
    typer.echo(report["markdown"])
    typer.echo(f"written: {out}/ablation.md, {out}/ablation.json, {out}/ablation.png")


# --------------------------------------------------------------------------- replays (Rerun)


@app.command("record")
@model_options(WorldConfig, param="world_options", **_AGENTS)
def record_command(
    scenario: str = typer.Option("navigation", "--scenario", "-s", help="World: navigation (and any world in the registry)."),
    policy: str = typer.Option("heuristic", "--policy", "-p", help="heuristic | random | noisy[:EPS] | PATH to a training checkpoint"),
    sampled: bool = _sampled_option(),
    episodes: int = typer.Option(2, "--episodes", "-e", min=1, help="Episodes to record."),
    seed: int = typer.Option(0, "--seed", help="Seed of the first episode (episode k uses seed + k)."),
    out: str | None = typer.Option(None, "--out", "-o", help="The .rrd replay to write (its folder must exist); replay.rrd unless only --video is given."),
    video: str | None = typer.Option(None, "--video", help="Write an .mp4 of the episodes too (without --out: instead of the replay), the arena seen from above."),
    camera: bool = typer.Option(False, "--camera", help="Put the same top-down camera images (JPEG) in the replay, at camera/overview."),
    overrides: list[str] = typer.Option(None, "--set", help="Config override key=value (repeatable)."),
    world_options: dict[str, Any] | None = None,  # --agents, if given (filled by model_options)
) -> None:
    """Record episodes of a policy to a Rerun replay (.rrd), off-screen: scene meshes, poses,
    trails, targets, events, rewards and true (and, for a checkpoint, predicted) intents; and/or
    to a video (--video out.mp4). Every output path is checked before anything is written."""
    import contextlib
    import os
    import sys

    replay = out if out is not None else (None if video is not None else "replay.rrd")
    if camera and replay is None:
        _fail(ValueError("--camera puts camera images in the .rrd replay; give --out too, or leave --camera out"))
    render = video is not None or camera
    if render:  # MuJoCo picks its OpenGL back end when first imported: EGL off-screen on Linux
        os.environ.setdefault("MUJOCO_GL", "egl" if sys.platform.startswith("linux") else "enable")
    from iso_mj.config import ConfigError
    from iso_mj.worlds import make_env
    from iso_mj.experiment.policies import checkpoint_env_settings, checkpoint_payload, resolve_policy

    writer = recorder = None
    try:
        checkpoint = checkpoint_payload(policy)  # loaded once: its env settings, then its policy
        env = make_env(scenario, seed=seed, render_mode="rgb_array" if render else None,
                       **{**checkpoint_env_settings(checkpoint, scenario), **(world_options or {}), **parse_overrides(overrides)})
        act = resolve_policy(policy, env, explore=sampled, payload=checkpoint)
        if render:
            env.render()  # no OpenGL back end fails here (RenderError), before any file is made
            from iso_mj.viz.video import VideoFrames, VideoWriter, record_video

            writer = VideoWriter(video, env.metadata["render_fps"]) if video is not None else None
        if replay is not None:
            from iso_mj.viz.rerun import ReplayRecorder, record_episodes

            recorder = ReplayRecorder(replay, env, camera=camera)  # the first file written
    except (ConfigError, ValueError, OSError, RuntimeError) as error:
        _fail(error)
    if recorder is None:
        stats = record_video(writer, env, act, episodes, seed)
    else:
        with recorder, writer or contextlib.nullcontext():
            more = [VideoFrames(writer, env)] if writer is not None else []
            stats = record_episodes(recorder, env, act, episodes, seed, subscribers=more)
    success = sum(s.get("success", 0.0) for s in stats)
    what = (f"{env.name}, {len(env.possible_agents)} robots, {policy} policy{' (sampled)' if sampled else ''}, "
            f"{episodes} episodes, {success:.0f} successful")
    if recorder is not None:
        console.print(f"wrote {recorder.path} ({what}, {recorder.step} env steps{', camera images' if camera else ''})")
        console.print(f"open it with: iso-mj replay {recorder.path}   (or: rerun {recorder.path} on a machine with a display)")
    if writer is not None:
        height, width = writer.size or (0, 0)
        console.print(f"wrote {writer.path} ({what}; {writer.frames} frames of {width} x {height} at {writer.fps:g} fps)")


@app.command("replay")
def replay_command(
    file: str = typer.Argument(..., help="A .rrd replay written by `iso-mj record` or `iso-mj train`."),
) -> None:
    """Open a replay in the Rerun viewer where one can run (listening on 127.0.0.1 only, Rerun's
    analytics off); otherwise say how to open it, touching no network."""
    import subprocess
    from pathlib import Path

    from iso_mj.viz.rerun import VIEWER_BIND, viewer_command, viewer_env

    path = Path(file)
    if not path.is_file():
        _fail(FileNotFoundError(f"no replay file at {file!r}"))
    command = viewer_command(path)
    if command is None:
        console.print(f"no viewer can run here (no display, or no `rerun` binary); to look at {path}:")
        console.print(f"  rerun {path}        on a machine with a display (pip install rerun-sdk)")
        return
    subprocess.Popen(command, start_new_session=True, env=viewer_env())
    console.print(f"opened {path} in the Rerun viewer ({command[0]}, listening on {VIEWER_BIND} only, analytics off)")


# --------------------------------------------------------------------------- learners (issue 13)


def _learner_entries() -> tuple[dict, dict[str, str]]:
    """Every registered learner (modules imported), and the modules that failed to import."""
    import importlib

    from iso_mj.learners.base import _MODULES, LEARNERS

    broken: dict[str, str] = {}
    for name, module in _MODULES.items():
        try:
            importlib.import_module(module)
        except Exception as error:  # a learner being written must not hide the others
            broken[name] = f"{type(error).__name__}: {error}"
    return dict(sorted(LEARNERS.items())), broken


def _fmt_default(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(map(str, value)) + "]"
    return f"{value:g}" if isinstance(value, float) else str(value)


@app.command("algos")
def algos_command(
    name: str = typer.Argument(None, help="A learner: its settings with defaults and descriptions."),
) -> None:
    """List every learner with its capabilities and defaults (how a Box world is adapted, too)."""
    from pydantic_core import PydanticUndefined

    learners, broken = _learner_entries()
    if name is not None:
        if name not in learners:
            known = ", ".join(sorted(set(learners) | set(broken)))
            _fail(ValueError(f"unknown learner {name!r}: {broken[name]}" if name in broken
                             else f"unknown learner {name!r}; known learners: {known}"))
        entry = learners[name]
        table = Table(title=f"{name}: {(entry.config_cls.__doc__ or '').strip().splitlines()[0]}")
        for col in ("setting", "default", "description"):
            table.add_column(col)
        for field, info in entry.config_cls.model_fields.items():
            default = "required" if info.default is PydanticUndefined else _fmt_default(info.get_default(call_default_factory=True))
            table.add_row(field, default, info.description or "")
        console.print(table)
        return
    # The defaults need a wide terminal; in a narrow one they would squeeze every column to
    # nothing, so the table keeps the flags and points at ``iso-mj algos NAME`` instead.
    from iso_mj.experiment.adapt import DISCRETE_DIRECTIONS

    wide = console.width >= 120
    table = Table(title="learners (iso-mj train --algo NAME; iso-mj algos NAME for every setting)",
                  caption=f"Box 'discretised': the runner wraps Box worlds in DiscretiseActions({DISCRETE_DIRECTIONS}), "
                                  "stay and 8 compass directions."
                          + ("" if wide else " Widen the terminal to 120 columns for the defaults."))
    for col in ("learner", "Discrete", "Box", "on-policy", "central critic"):
        table.add_column(col, no_wrap=True)
    if wide:
        table.add_column("defaults", overflow="fold", ratio=1)  # the long column folds; the flags stay readable
    yes = lambda flag: "yes" if flag else "-"  # noqa: E731
    for key, entry in learners.items():
        cls = entry.cls
        box = "yes" if cls.continuous_actions else ("discretised" if cls.discrete_actions else "-")
        row = [key, yes(cls.discrete_actions), box, yes(cls.on_policy), yes(cls.centralised_critic)]
        if wide:
            row.append(", ".join(f"{f}={_fmt_default(i.get_default(call_default_factory=True))}"
                                 for f, i in entry.config_cls.model_fields.items() if i.default is not PydanticUndefined)
                       or "-")
        table.add_row(*row)
    for key, why in sorted(broken.items()):
        table.add_row(key, "?", "?", "?", "?", *([f"does not import: {why}"] if wide else []))
    console.print(table)


if __name__ == "__main__":  # python -m iso_mj.cli
    app(prog_name="iso-mj")
