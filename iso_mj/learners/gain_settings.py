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

from pydantic import Field, ValidationError, create_model, model_validator

from iso_mj.learners.base import LearnerConfig
from iso_mj.models.gain_config import GAINConfig

__all__ = ["GAIN_SETTINGS", "GAINSettings", "ISOSettings"]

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


class ISOSettings(GAINSettings):
    """What both ISO-MAGCG configs share (the on-policy default and Algorithm 1's replay
    core): GAIN's settings, the paper's switches (the ablations) and AGEA's constants.
    Each config adds its own nets, rates and the fields whose defaults differ (agea_beta)."""

    lr_intent: float = Field(5e-4, gt=0, description="GAIN learning rate (Table 5).")
    alpha1: float = Field(1.0, ge=0, description="Weight of L_intent in GAIN's loss (the paper names it, gives no value).")
    alpha2: float = Field(1.0, ge=0, description="Weight of the value (critic) loss in GAIN's loss: co-evolution; "
                          "unused with iso=False (the paper names it, gives no value).")
    gain: bool = Field(True, description="Use GAIN intentions (False = the 'w/o GAIN' ablation).")
    iso: bool = Field(True, description="The value (critic) loss reaches GAIN (False = 'w/o ISO': GAIN trained by L_intent alone).")
    agea: bool = Field(True, description="AGEA contribution weights w = softmax(c / tau) (False = uniform, 'w/o AGEA').")
    fallback_intents: int = Field(4, ge=1, description="|I| when the env gives no intention labels (GAIN then learns from the value loss and KL).")
    agea_tau: float = Field(1.0, gt=0, description="AGEA temperature tau (paper: 1.0).")
    agea_mu: float = Field(0.1, ge=0, description="Weight mu of AGEA's proximal term mu/2 KL(pi || pi_hat).")
    agea_eps: float = Field(1e-2, gt=0, description="Spreads of contributions below eps * mean|V(N)| count as noise (agea.contributions).")
