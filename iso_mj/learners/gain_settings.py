"""GAIN's settings as ISO-MAGCG's configs see them, taken from ``GAINConfig``'s own fields.

GAINConfig (iso_mj.models.gain) holds each of GAIN's settings once: type, bounds, default,
description. A learner config that builds a GAIN derives from ``GAINSettings``, whose
fields are those of GAINConfig under the learner's names (``gain_hidden`` is GAINConfig's
``hidden``, ...), generated here, so that no default is written twice. The names are the
ones run configs, checkpoints, ``--set`` and the ablations have always used.
"""

from __future__ import annotations

import copy
from typing import Any

from pydantic import ValidationError, create_model, model_validator

from iso_mj.learners.base import LearnerConfig
from iso_mj.models.gain_config import GAINConfig

__all__ = ["GAIN_SETTINGS", "GAINSettings"]

# learner config field -> GAINConfig field. Only these five are a learner's (the rest, such
# as sparse attention, keep GAINConfig's defaults); adding one here adds the field.
GAIN_SETTINGS: dict[str, str] = {
    "gain_hidden": "hidden", "gain_heads": "heads", "gain_layers": "layers",
    "gain_attention": "attention", "lambda_kl": "lambda_kl",
}


class _GAINSettingsBase(LearnerConfig):
    def gain_config(self, obs_dim: int = 0, n_intents: int = 0) -> GAINConfig:
        """The GAINConfig these settings describe, for observations of `obs_dim` and `n_intents` intents."""
        values = {g: getattr(self, name) for name, g in GAIN_SETTINGS.items()}
        return GAINConfig(obs_dim=obs_dim, n_intents=n_intents, **values)

    @model_validator(mode="after")
    def _gain_builds(self) -> "_GAINSettingsBase":
        if getattr(self, "gain", True):  # with GAIN switched off its sizes are unused
            try:
                self.gain_config()
            except ValidationError as error:
                shown = ", ".join(f"{name}={getattr(self, name)!r}" for name in GAIN_SETTINGS)
                why = "; ".join(e["msg"].removeprefix("Value error, ") for e in error.errors())
                raise ValueError(f"GAIN settings ({shown}): {why}") from None
        return self


def _fields() -> dict[str, Any]:
    return {name: (GAINConfig.model_fields[g].annotation, copy.deepcopy(GAINConfig.model_fields[g]))
            for name, g in GAIN_SETTINGS.items()}


GAINSettings = create_model(
    "GAINSettings", __base__=_GAINSettingsBase, __module__=__name__,
    __doc__="GAIN's sizes and loss weight, under a learner's names; see the module docstring.", **_fields(),
)
