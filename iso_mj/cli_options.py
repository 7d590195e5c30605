"""CLI options generated from the pydantic config models, so that no option re-types a field.

    @app.command("train")
    @model_options(RunConfig, param="run", names={"steps": ("--steps",)})
    def train(..., run: dict) -> None:      # run == the options the user gave, by field name

Each generated option takes its name from the field (``eval_every`` -> ``--eval-every``,
or the declarations in `names`), its type from the annotation, its help from the field's
description and the default it shows from the model. Its value is None unless given, and
only given options reach the command (``run`` above), so the model's default applies by
being left alone, and a YAML scenario or a preset below it is never overridden by an option
the user did not type. Bounds are checked by the model, not here, so an error names the
field and what it allows (``ConfigError``), as a ``--set`` error does.

Fields whose type has no CLI form (tuples, nested models) are left to ``--set key=value``.
"""

from __future__ import annotations

import functools
import inspect
import types
import typing
from typing import Any, Callable, Iterable, Literal, Mapping, Optional, Union

import typer
from pydantic import BaseModel
from rich.markup import escape
from pydantic_core import PydanticUndefined

__all__ = ["cli_type", "default_text", "model_options"]

_SCALARS = (int, float, str, bool)


def cli_type(annotation: Any) -> Any | None:
    """The type typer parses for a field of type `annotation` (None inside an Optional is
    dropped; a Literal of strings is a str, its choices said in the help), or None where the
    CLI has no form for it."""
    origin = typing.get_origin(annotation)
    if origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return cli_type(args[0]) if len(args) == 1 else None
    if origin is Literal:  # parsed as str and checked by the model: its error is one line naming the choices
        return str if all(isinstance(a, str) for a in typing.get_args(annotation)) else None
    return annotation if annotation in _SCALARS else None


def _choices(annotation: Any) -> tuple[str, ...]:
    """The values of a Literal (inside an Optional too), else ()."""
    if typing.get_origin(annotation) in (Union, types.UnionType):
        return next((c for c in map(_choices, typing.get_args(annotation)) if c), ())
    return typing.get_args(annotation) if typing.get_origin(annotation) is Literal else ()


def default_text(model: type[BaseModel], name: str) -> str:
    """The model's default of field `name` as the help shows it."""
    info = model.model_fields[name]
    if info.default is PydanticUndefined and info.default_factory is None:
        return "required"
    value = info.get_default(call_default_factory=True)
    return "none" if value is None else str(value)


def model_options(
    model: type[BaseModel],
    *,
    param: str,
    only: Iterable[str] | None = None,
    exclude: Iterable[str] = (),
    names: Mapping[str, tuple[str, ...]] | None = None,
    defaults: Mapping[str, str] | None = None,
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """A decorator adding one option per field of `model` (those in `only`, less `exclude`)
    to a typer command, which gets the options given as a dict in its parameter `param`.
    `names` replaces a field's declarations (``{"n_agents": ("--agents", "-n")}``, old
    spellings kept as aliases); `defaults` replaces the default the help shows (where a
    world's YAML, not the model, decides)."""
    names, defaults = dict(names or {}), dict(defaults or {})
    keep = list(only) if only is not None else list(model.model_fields)
    fields = [f for f in keep if f not in set(exclude)]
    unknown = [f for f in [*fields, *names, *defaults] if f not in model.model_fields]
    if unknown:
        raise ValueError(f"{model.__name__} has no fields {unknown}")

    def decorate(command: Callable[..., Any]) -> Callable[..., Any]:
        signature = inspect.signature(command)
        if param not in signature.parameters:
            raise TypeError(f"{command.__name__} needs a parameter {param!r} for the {model.__name__} options")
        options = []
        generated: dict[str, str] = {}  # python parameter -> field
        for field in fields:
            info = model.model_fields[field]
            typ = cli_type(info.annotation)
            if typ is None:
                continue  # no CLI form: --set
            flag = "--" + field.replace("_", "-")
            decls = names.get(field, (f"{flag}/--no-{field.replace('_', '-')}",) if typ is bool else (flag,))
            help_text = info.description or ""
            choices = _choices(info.annotation)
            if choices and not all(c in help_text for c in choices):
                help_text += " One of: " + ", ".join(choices) + "."
            # Typer renders help as Rich markup: a description's "[s, o_i]" or "W[h_i||h_j]" would be
            # read as a style tag and vanish, so the text is escaped.
            option = typer.Option(None, *decls, help=escape(help_text),
                                  show_default=defaults.get(field, default_text(model, field)))
            key = f"{param}__{field}"
            generated[key] = field
            options.append(inspect.Parameter(key, inspect.Parameter.KEYWORD_ONLY, default=option,
                                             annotation=Optional[typ]))

        @functools.wraps(command)
        def wrapper(**kwargs: Any) -> Any:
            given = {generated[k]: kwargs.pop(k) for k in list(kwargs) if k in generated}
            kwargs[param] = {k: v for k, v in given.items() if v is not None}
            return command(**kwargs)

        params = [p for n, p in signature.parameters.items() if n != param]
        params = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in params] + options
        wrapper.__signature__ = signature.replace(parameters=params)
        return wrapper

    return decorate
