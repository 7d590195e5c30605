"""Neural network modules: GAIN (the intention network) and its supervised trainer."""

from iso_mj.models.gain import (
    GAIN,
    EdgeAttention,
    GAINConfig,
    GAINOutput,
    HierarchicalAttention,
    intention_loss,
)

__all__ = ["GAIN", "GAINConfig", "GAINOutput", "EdgeAttention", "HierarchicalAttention", "intention_loss"]
