"""GAINConfig: GAIN's settings, each written once (type, bounds, default, description).

Apart from iso_mj.models.gain (which imports torch) so that the CLI builds `iso-mj gain
train`'s options from it without importing torch; ISO-MAGCG's learner configs take their
GAIN fields from it too (iso_mj.learners.gain_settings).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from iso_mj.config import _Strict

__all__ = ["AttentionKind", "GAINConfig", "GAINTrainingConfig"]

AttentionKind = Literal["dense", "sparse", "hierarchical", "mlp"]


class GAINConfig(_Strict):
    """Hyperparameters of GAIN; defaults from the paper's Table 5 where it gives them.

    The one source of GAIN's settings: ISO-MAGCG's configs take theirs from these fields
    (``iso_mj.learners.gain_settings``) and ``iso-mj gain train`` its options."""

    obs_dim: int = Field(0, ge=0, description="Per-agent observation size d_o. 0 = unset: the trainer fills it from the data set.")
    n_intents: int = Field(0, ge=0, description="Size of the intention space |I|. 0 = unset: the trainer fills it from the data set.")
    hidden: int = Field(128, ge=1, description="GRU and node feature size (Table 5: 128).")
    heads: int = Field(4, ge=1, description="Attention heads K per layer (Table 5: 4; the K = 1 ablation sets 1). Must divide hidden.")
    layers: int = Field(3, ge=1, description="Graph attention layers L (Table 5: 3 network layers).")
    lambda_kl: float = Field(0.1, ge=0, description="Weight of KL(p_i || p_bar) in the intention loss (the paper names lambda, gives no value; 0.1 is ours).")
    attention: AttentionKind = Field("dense", description="dense | sparse | hierarchical | mlp (the GAIN w/ MLP ablation).")
    sparse_k: int | None = Field(8, ge=1, description="Sparse attention: edges to this many nearest other agents (plus self); None = no k limit (radius only).")
    sparse_radius: float | None = Field(None, gt=0, description="Sparse attention: edges only to agents within this distance (plus self); None = no radius (k nearest only).")
    n_groups: int | None = Field(None, ge=1, description="Hierarchical attention: number of groups g; None = round(sqrt(N)) per call, the paper's O(N) choice (4.6.2).")
    leaky_slope: float = Field(0.2, description="Negative slope of the LeakyReLU in the attention scores (GAT's 0.2).")
    edge_bias: bool = Field(True, description="Add the dynamic edge score e_ij = a^T tanh(W[h_i||h_j]) to the attention logits.")
    edge_hidden: int = Field(32, ge=1, description="Output size of W in e_ij (the paper does not give it); dense memory grows as B N^2 edge_hidden.")

    @model_validator(mode="after")
    def _consistent(self) -> "GAINConfig":
        if self.hidden % self.heads:
            raise ValueError(f"GAINConfig.hidden ({self.hidden}) must be divisible by heads ({self.heads})")
        if self.attention == "sparse" and self.sparse_k is None and self.sparse_radius is None:
            raise ValueError("sparse attention needs sparse_k, sparse_radius or both")
        return self

    def to_dict(self) -> dict:
        return self.model_dump()

    @classmethod
    def from_dict(cls, d: dict) -> "GAINConfig":
        """The config saved by `to_dict` (gain.pt); ValueError naming unknown or bad fields."""
        unknown = set(d) - set(cls.model_fields)
        if unknown:
            raise ValueError(f"unknown GAINConfig fields: {sorted(unknown)}")
        return cls(**d)

    def replace(self, **changes: object) -> "GAINConfig":
        """A copy with `changes`, validated again (pydantic's model_copy would not check them)."""
        return type(self)(**{**self.model_dump(), **changes})


class GAINTrainingConfig(_Strict):
    """How ``iso_mj.models.gain_training.train_gain`` trains GAIN on a labelled data set; that
    function's defaults are these (its module docstring says what each does)."""

    epochs: int = Field(50, ge=1, description="Most epochs to train.")
    batch: int = Field(32, ge=1, description="Windows per batch.")
    lr: float = Field(5e-4, ge=0, description="Adam learning rate (Table 5's intent learning rate 5e-4).")
    patience: int = Field(5, ge=1, description="Epochs without a better validation figure before stopping.")
    seed: int = Field(0, description="Seed of the initialisation, the validation split and the batches.")
    window: int = Field(32, ge=1, description="Steps per training window (truncated BPTT).")
    burn_in: int = Field(8, ge=0, description="Earlier steps before a window that warm the GRU up and carry no loss.")
    val_fraction: float = Field(0.2, ge=0, le=1, description="Share of the episodes held out for validation when no validation set is given.")
    grad_clip: float = Field(1.0, ge=0, description="Max gradient norm (0: no clipping).")
    weight_decay: float = Field(0.0, ge=0, description="Decoupled weight decay (AdamW) on the weights; 0 = plain Adam.")
    dropout: float = Field(0.0, ge=0, lt=1, description="Dropout on the node features entering every graph layer after the first and the intention head.")
    label_smoothing: float = Field(0.0, ge=0, lt=1, description="eps of (1 - eps) CE + eps mean_c(-log p_c).")
    obs_noise: float = Field(0.0, ge=0, description="Gaussian noise (in training standard deviations) on every observation feature of a training batch.")
    select: Literal["loss", "accuracy", "macro_f1"] = Field("loss", description="Validation figure that picks the best epoch.")
    min_delta: float = Field(1e-6, description="Smallest improvement of the validation figure that counts.")
    max_seconds: float | None = Field(None, description="Stop after this much training time (the best epoch so far is kept); none = no limit.")
    lr_decay: float = Field(1.0, gt=0, le=1, description="Factor on the learning rate after lr_patience epochs without improvement (1 = off).")
    lr_patience: int = Field(2, ge=0, description="Epochs without improvement before lr_decay applies.")
