"""IPPO: MAPPO with decentralised values, V(o_i, id_i) on each agent's own observation
(de Witt et al. 2020; parameter sharing as in Yu et al. 2022).

Everything else (shared actor, GAE, clipping, value normalisation, Box and Discrete
actions, the rollout and its checkpoint state) is MAPPO's code in ``mappo.py``; this
file only swaps the value's input.  Its evaluation return is the independent reference
R_indep of the CE metric (``experiment.metrics.independent_result_path``).
"""

from __future__ import annotations

from typing import ClassVar

from torch import Tensor

from iso_mj.learners.base import register
from iso_mj.learners.mappo import MAPPO, MAPPOConfig

__all__ = ["IPPO", "IPPOConfig"]


class IPPOConfig(MAPPOConfig):
    """IPPO hyperparameters: MAPPO's fields and defaults (Table 6 sizes); the value reads the agent's own observation."""


@register("ippo", IPPOConfig)
class IPPO(MAPPO):
    """MAPPO with V(o_i, id_i) in place of V(s, id_i)."""

    centralised_critic: ClassVar[bool] = False

    def _critic_dim(self) -> int:
        return self.spec.obs_dim + self._eye.shape[1]

    def _critic_in(self, obs: Tensor, state: Tensor) -> Tensor:
        return self._actor_in(obs)
