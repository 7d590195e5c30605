"""GAIN: the Group Attention-based Intention recognition Network (paper section 3.2).

Reads top to bottom against the paper:

1. Encoder (3.2.1): a GRU cell shared by all agents,
   ``h_i^t = GRU(o_i^t, h_i^{t-1})``; the hidden state is carried between steps
   and zeroed where an episode starts (``reset_mask`` / ``episode_start``).
2. Dynamic graph (3.2.1): edge scores ``e_ij = a^T tanh(W [h_i || h_j])``,
   computed once per step from the GRU features.  ``W [h_i || h_j]`` is
   computed as ``W_dst h_i + W_src h_j + b``, which is the same linear map.
3. Multi-head graph attention (3.2.2), ``L`` layers, ``K`` heads per layer::

       s_ij^k     = LeakyReLU(a_k^T [W_k h_i || W_k h_j]) + e_ij
       alpha_ij^k = softmax_{j in N(i)} s_ij^k
       m_i        = W_O ||_k sum_j alpha_ij^k W_k h_j
       h_i       <- LayerNorm(h_i + ELU(m_i))

   How ``e_ij`` enters: it is an *additive bias on the attention logits*,
   shared by every head and every layer (the graph of time t), so that
   ``alpha_ij^k`` is proportional to ``exp(LeakyReLU(...)) * exp(e_ij)``: a
   multiplicative gate on each edge that, unlike the GAT score (additive in i
   and j), can express pair functions such as "j is close to i".  Switch it
   off with ``GAINConfig(edge_bias=False)``.  The residual + LayerNorm around
   each layer is ours (the paper gives one layer's formula only).
   The neighbourhood ``N(i)`` always holds ``i`` itself (a self loop), so an
   agent alone still has a well defined softmax.
4. Intention head (3.2.3): ``p_i = softmax(W_intent h_i + b_intent)``.
5. Loss (3.3.1): :func:`intention_loss`.

Masks.  ``mask`` (B, N) is True for agents in play.  Padded or out-of-play
agents are never anyone's neighbour, their inputs are zeroed before the GRU (so
NaN or garbage in their rows cannot leak), and their outputs are defined:
``hidden`` and ``node_features`` zero, ``logits`` zero (so ``probs`` uniform),
attention rows and columns zero.

Attention variants (``GAINConfig.attention``):

``"dense"``         all real agents attend to all real agents; O(N^2) memory;
                    attention returned as a (B, K, N, N) tensor.
``"sparse"``        edges to the ``sparse_k`` nearest agents and/or those within
                    ``sparse_radius`` (by ``positions`` if given, else by GRU
                    feature distance), held as edge lists; softmax and
                    aggregation by ``index_add`` / ``scatter_reduce``; memory
                    O(N k); no N x N tensor is ever built (neighbour search goes
                    by row chunks).  Returns an :class:`EdgeAttention`.
``"hierarchical"``  agents split into ``n_groups`` groups of equal size (by
                    Z-order of positions if given, else by index chunks);
                    attention within each group (edge lists) plus attention
                    between the group summaries (mean-pooled features), whose
                    result is added to every member.  Returns a
                    :class:`HierarchicalAttention`.
``"mlp"``           the "GAIN w/ MLP" ablation: each layer is a residual MLP over
                    the agent's own features; no communication; attention None.

K = 1 (the other ablation) is ``GAINConfig(heads=1)``.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from iso_mj.models.gain_config import AttentionKind, GAINConfig  # apart from torch, for the CLI

__all__ = [
    "GAIN",
    "GAINConfig",
    "GAINOutput",
    "EdgeAttention",
    "HierarchicalAttention",
    "intention_loss",
    "knn_edges",
    "spatial_groups",
]


# ---------------------------------------------------------------------------
# Outputs
# ---------------------------------------------------------------------------


class EdgeAttention(NamedTuple):
    """Attention weights as an edge list (sparse and hierarchical-intra attention).

    Edge e carries agent ``src[e]``'s message to agent ``dst[e]`` in batch row
    ``batch[e]`` with per-head weight ``weights[e, k]`` (for ``forward_sequence``
    the batch row indexes the flattened (B*T) rows).  For each real ``dst`` the
    weights of its edges sum to 1 per head.
    """

    batch: Tensor  # (E,) long
    dst: Tensor  # (E,) long, receiving agent i
    src: Tensor  # (E,) long, neighbour j
    weights: Tensor  # (E, K)
    n_agents: int

    def to_dense(self, batch_size: int) -> Tensor:
        """(B, K, N, N) with zeros off the edges; for tests and small N only."""
        K = self.weights.shape[1]
        out = self.weights.new_zeros(batch_size, K, self.n_agents, self.n_agents)
        out[self.batch, :, self.dst, self.src] = self.weights
        return out


class HierarchicalAttention(NamedTuple):
    """Hierarchical attention of the last layer."""

    intra: EdgeAttention  # within groups
    inter: Tensor  # (B, K, g, g) between group summaries
    groups: Tensor  # (B, N) long group of each agent, -1 for masked agents


Attention = Tensor | EdgeAttention | HierarchicalAttention | None


class GAINOutput(NamedTuple):
    """What GAIN returns; leading dims (B, N) for a step, (B, T, N) for a sequence."""

    probs: Tensor  # (..., N, |I|) intention distribution p_i (uniform for masked agents)
    logits: Tensor  # (..., N, |I|) pre-softmax (zero for masked agents)
    hidden: Tensor  # (..., N, H) GRU state to carry to the next step (zero for masked agents)
    node_features: Tensor  # (..., N, H) features after the graph layers (zero for masked agents)
    attention: Attention  # last layer's attention: see the module docstring


# ---------------------------------------------------------------------------
# Graph construction helpers (no gradients)
# ---------------------------------------------------------------------------


def _row_chunk(batch: int, n: int, budget: int = 1 << 22) -> int:
    return max(1, budget // max(1, batch * n))


@torch.no_grad()
def knn_edges(
    points: Tensor, mask: Tensor, k: int | None, radius: float | None
) -> tuple[Tensor, Tensor, Tensor]:
    """Edges (batch, dst, src) from each real agent to its neighbours, plus a self loop.

    Neighbours of i are the real agents j != i that are within ``radius`` (if
    given) and among the ``k`` nearest (if given); ``points`` (B, N, D) are
    positions or features.  Distances are computed in row chunks of at most
    ~4M entries, so memory is O(chunk * N), never B x N x N.
    """
    B, N, D = points.shape
    pts = points.float()
    chunk = _row_chunk(B, N)
    mode = "donot_use_mm_for_euclid_dist" if D <= 3 else "use_mm_for_euclid_dist_if_necessary"
    bs, ds, ss = [], [], []
    cols = torch.arange(N, device=points.device)
    for r0 in range(0, N, chunk):
        r1 = min(N, r0 + chunk)
        d = torch.cdist(pts[:, r0:r1], pts, compute_mode=mode)  # (B, c, N)
        rows = torch.arange(r0, r1, device=points.device)
        bad = ~mask[:, None, :] | ~mask[:, r0:r1, None] | (rows[:, None] == cols[None, :])[None]
        if radius is not None:
            bad = bad | (d > radius)
        d = d.masked_fill(bad, math.inf)
        if k is not None and k < N - 1:
            vals, idx = d.topk(k, dim=-1, largest=False)  # (B, c, k)
            b, i, slot = torch.nonzero(torch.isfinite(vals), as_tuple=True)
            j = idx[b, i, slot]
        else:
            b, i, j = torch.nonzero(torch.isfinite(d), as_tuple=True)
        bs.append(b)
        ds.append(i + r0)
        ss.append(j)
    sb, si = torch.nonzero(mask, as_tuple=True)  # self loops of real agents
    bs.append(sb)
    ds.append(si)
    ss.append(si)
    return torch.cat(bs), torch.cat(ds), torch.cat(ss)


def _morton(q: Tensor) -> Tensor:
    """Interleave the bits of two 10-bit integer coordinates (..., 2) -> Z-order code."""
    x, y = q[..., 0], q[..., 1]
    code = torch.zeros_like(x)
    for bit in range(10):
        code |= ((x >> bit) & 1) << (2 * bit)
        code |= ((y >> bit) & 1) << (2 * bit + 1)
    return code


@torch.no_grad()
def spatial_groups(positions: Tensor | None, mask: Tensor, n_groups: int) -> Tensor:
    """Group index (B, N) in [0, g) for real agents, -1 for masked ones.

    Real agents are ordered by the Z-order (Morton) code of their positions,
    normalised to the bounding box of the real agents (or by index when
    ``positions`` is None), and cut into ``g`` runs of (almost) equal size:
    spatially coherent groups with at most one agent of size difference.
    """
    B, N = mask.shape
    dev = mask.device
    big = torch.iinfo(torch.long).max
    if positions is None:
        key = torch.arange(N, device=dev).expand(B, N).clone()
    else:
        p = positions[..., :2].float()
        inf = torch.tensor(math.inf, device=dev)
        lo = torch.where(mask[..., None], p, inf).amin(1, keepdim=True)
        hi = torch.where(mask[..., None], p, -inf).amax(1, keepdim=True)
        lo = torch.where(torch.isfinite(lo), lo, torch.zeros_like(lo))
        hi = torch.where(torch.isfinite(hi), hi, torch.ones_like(hi))
        u = ((p - lo) / (hi - lo).clamp_min(1e-9)).clamp(0, 1)
        key = _morton((u * 1023).round().long())
    key = key.masked_fill(~mask, big)
    order = torch.sort(key, dim=1, stable=True).indices
    rank = torch.empty_like(order).scatter_(1, order, torch.arange(N, device=dev).expand(B, N).contiguous())
    n_real = mask.sum(1, keepdim=True).clamp_min(1)
    groups = (rank * n_groups) // n_real
    return groups.masked_fill(~mask, -1)


@torch.no_grad()
def _group_edges(groups: Tensor, n_groups: int) -> tuple[Tensor, Tensor, Tensor]:
    """All (batch, dst, src) pairs of real agents in the same group, self loops included.

    Built through a (B, g, s) block layout, s the largest group: memory O(B N s).
    """
    B, N = groups.shape
    dev = groups.device
    real = groups >= 0
    g_safe = groups.clamp_min(0)
    counts = torch.zeros(B, n_groups, dtype=torch.long, device=dev).scatter_add_(1, g_safe, real.long())
    starts = counts.cumsum(1) - counts
    # Rank of each agent inside its group: position among real agents of the same group, by index.
    onehot_order = torch.argsort(torch.where(real, groups * N + torch.arange(N, device=dev), B * N * n_groups), dim=1)
    pos = torch.empty_like(onehot_order).scatter_(1, onehot_order, torch.arange(N, device=dev).expand(B, N).contiguous())
    slot = pos - starts.gather(1, g_safe)
    s = int(counts.max().item()) if counts.numel() else 0
    block = torch.full((B, n_groups, max(s, 1)), -1, dtype=torch.long, device=dev)
    bi, ai = torch.nonzero(real, as_tuple=True)
    block[bi, groups[bi, ai], slot[bi, ai]] = ai
    valid = (block[..., :, None] >= 0) & (block[..., None, :] >= 0)  # (B, g, s, s)
    b, gi, a, c = torch.nonzero(valid, as_tuple=True)
    return b, block[b, gi, a], block[b, gi, c]


# ---------------------------------------------------------------------------
# Layers
# ---------------------------------------------------------------------------


def _scatter_softmax(logits: Tensor, dst: Tensor, n_nodes: int) -> Tensor:
    """Softmax of (E, K) edge logits over the edges sharing a dst node."""
    K = logits.shape[1]
    idx = dst[:, None].expand(-1, K)
    mx = logits.new_full((n_nodes, K), -math.inf).scatter_reduce(0, idx, logits.detach(), "amax", include_self=True)
    ex = torch.exp(logits - mx[dst])
    denom = logits.new_zeros(n_nodes, K).index_add_(0, dst, ex)
    return ex / denom[dst]


# Edge ops run over chunks of edges so that no temporary holds more than ~2M
# floats: E x H gathers at N = 1000 are hundreds of MB, and (besides memory)
# allocations that large are served by fresh mmaps whose page faults dominate
# the run time.  Only O(E K) and O(M H) tensors are kept for backward.
_EDGE_CHUNK_FLOATS = 1 << 21


def _chunks(n_edges: int, width: int):
    step = max(1, _EDGE_CHUNK_FLOATS // max(1, width))
    for e0 in range(0, n_edges, step):
        yield slice(e0, min(n_edges, e0 + step))


class _EdgeAggregate(torch.autograd.Function):
    """out[i] = sum_{e: dst[e] = i} alpha[e, k] * z[src[e], k]; alpha (E, K), z (M, K, dk)."""

    @staticmethod
    def forward(ctx, alpha: Tensor, z: Tensor, src: Tensor, dst: Tensor) -> Tensor:
        out = torch.zeros_like(z)
        for c in _chunks(src.numel(), z.shape[1] * z.shape[2]):
            out.index_add_(0, dst[c], alpha[c, :, None] * z[src[c]])
        ctx.save_for_backward(alpha, z, src, dst)
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_out: Tensor):
        alpha, z, src, dst = ctx.saved_tensors
        grad_alpha = torch.empty_like(alpha) if ctx.needs_input_grad[0] else None
        grad_z = torch.zeros_like(z) if ctx.needs_input_grad[1] else None
        for c in _chunks(src.numel(), z.shape[1] * z.shape[2]):
            go = grad_out[dst[c]]  # (c, K, dk)
            if grad_alpha is not None:
                grad_alpha[c] = (go * z[src[c]]).sum(-1)
            if grad_z is not None:
                grad_z.index_add_(0, src[c], alpha[c, :, None] * go)
        return grad_alpha, grad_z, None, None


class _EdgeScore(torch.autograd.Function):
    """e[e] = a . tanh(u[dst[e]] + v[src[e]]); u, v (M, D), a (D,) -> (E,)."""

    @staticmethod
    def forward(ctx, u: Tensor, v: Tensor, a: Tensor, src: Tensor, dst: Tensor) -> Tensor:
        e = u.new_empty(src.numel())
        for c in _chunks(src.numel(), u.shape[1]):
            e[c] = torch.tanh(u[dst[c]] + v[src[c]]) @ a
        ctx.save_for_backward(u, v, a, src, dst)
        return e

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_e: Tensor):
        u, v, a, src, dst = ctx.saved_tensors
        gu, gv, ga = torch.zeros_like(u), torch.zeros_like(v), torch.zeros_like(a)
        for c in _chunks(src.numel(), u.shape[1]):
            t = torch.tanh(u[dst[c]] + v[src[c]])  # recomputed, not stored
            ge = grad_e[c, None]
            ga += (ge * t).sum(0)
            g = ge * a * (1 - t * t)
            gu.index_add_(0, dst[c], g)
            gv.index_add_(0, src[c], g)
        return gu, gv, ga, None, None


class MultiHeadGraphAttention(nn.Module):
    """K-head GAT messages (paper eq. in 3.2.2), dense or over an edge list.

    Returns the concatenated head outputs ``||_k sum_j alpha_ij^k W_k h_j``
    (before W_O) and the weights.
    """

    def __init__(self, dim: int, heads: int, leaky_slope: float):
        super().__init__()
        self.heads, self.dk = heads, dim // heads
        self.W = nn.Linear(dim, heads * self.dk, bias=False)  # W_k for all k, stacked
        self.a_dst = nn.Parameter(torch.empty(heads, self.dk))  # a_k, the W_k h_i half
        self.a_src = nn.Parameter(torch.empty(heads, self.dk))  # a_k, the W_k h_j half
        nn.init.xavier_uniform_(self.a_dst)
        nn.init.xavier_uniform_(self.a_src)
        self.slope = leaky_slope

    def dense(self, h: Tensor, adj: Tensor, bias: Tensor | None) -> tuple[Tensor, Tensor]:
        """h (B, N, D), adj (B, N, N) bool [i, j] = j in N(i), bias (B, N, N) or None."""
        B, N, _ = h.shape
        z = self.W(h).view(B, N, self.heads, self.dk)
        s_dst = (z * self.a_dst).sum(-1).transpose(1, 2)  # (B, K, N)
        s_src = (z * self.a_src).sum(-1).transpose(1, 2)
        logits = F.leaky_relu(s_dst[..., :, None] + s_src[..., None, :], self.slope)  # (B, K, N, N)
        if bias is not None:
            logits = logits + bias[:, None]
        logits = logits.masked_fill(~adj[:, None], -math.inf)
        alpha = torch.softmax(logits, dim=-1)
        out = alpha @ z.transpose(1, 2)  # (B, K, N, dk)
        return out.transpose(1, 2).reshape(B, N, -1), alpha

    def edges(self, h: Tensor, dst: Tensor, src: Tensor, bias: Tensor | None) -> tuple[Tensor, Tensor]:
        """h (M, D) flattened nodes, dst/src (E,) node ids, bias (E,) or None."""
        M = h.shape[0]
        z = self.W(h).view(M, self.heads, self.dk)
        s_dst = (z * self.a_dst).sum(-1)  # (M, K)
        s_src = (z * self.a_src).sum(-1)
        logits = F.leaky_relu(s_dst[dst] + s_src[src], self.slope)  # (E, K)
        if bias is not None:
            logits = logits + bias[:, None]
        alpha = _scatter_softmax(logits, dst, M)
        out = _EdgeAggregate.apply(alpha, z, src, dst)
        return out.reshape(M, -1), alpha


class EdgeScorer(nn.Module):
    """Dynamic graph edge score e_ij = a^T tanh(W [h_i || h_j]) (paper 3.2.1)."""

    def __init__(self, dim: int, edge_hidden: int):
        super().__init__()
        self.W_dst = nn.Linear(dim, edge_hidden)  # the h_i columns of W (and W's bias)
        self.W_src = nn.Linear(dim, edge_hidden, bias=False)  # the h_j columns of W
        self.a = nn.Linear(edge_hidden, 1, bias=False)

    def dense(self, h: Tensor) -> Tensor:
        """(B, N, D) -> (B, N, N) with [b, i, j] = e_ij."""
        return self.a(torch.tanh(self.W_dst(h)[:, :, None] + self.W_src(h)[:, None, :])).squeeze(-1)

    def edges(self, h: Tensor, dst: Tensor, src: Tensor) -> Tensor:
        """(M, D) flattened nodes -> (E,) scores of the listed edges."""
        return _EdgeScore.apply(self.W_dst(h), self.W_src(h), self.a.weight[0], src, dst)


class GAINLayer(nn.Module):
    """One layer: h <- LayerNorm(h + ELU(W_O [attention messages] (+ W_up [group messages])))."""

    def __init__(self, cfg: GAINConfig):
        super().__init__()
        H = cfg.hidden
        self.kind = cfg.attention
        self.norm = nn.LayerNorm(H)
        if self.kind == "mlp":
            self.mlp = nn.Sequential(nn.Linear(H, H), nn.ELU(), nn.Linear(H, H))
            return
        self.attn = MultiHeadGraphAttention(H, cfg.heads, cfg.leaky_slope)
        self.W_O = nn.Linear(H, H)
        if self.kind == "hierarchical":
            self.group_attn = MultiHeadGraphAttention(H, cfg.heads, cfg.leaky_slope)
            self.W_up = nn.Linear(H, H, bias=False)

    def forward(self, h: Tensor, graph: dict) -> tuple[Tensor, Attention]:
        B, N, H = h.shape
        if self.kind == "mlp":
            return self.norm(h + self.mlp(h)), None
        if self.kind == "dense":
            msg, alpha = self.attn.dense(h, graph["adj"], graph.get("bias"))
            return self.norm(h + F.elu(self.W_O(msg))), alpha
        # Edge-list attention (sparse, and within groups for hierarchical).
        b, dst, src = graph["edges"]
        flat = h.reshape(B * N, H)
        msg, alpha = self.attn.edges(flat, b * N + dst, b * N + src, graph.get("bias"))
        m = self.W_O(msg).view(B, N, H)
        att: Attention = EdgeAttention(b, dst, src, alpha, N)
        if self.kind == "hierarchical":
            groups, g = graph["groups"], graph["n_groups"]
            real = groups >= 0
            gidx = (torch.arange(B, device=h.device)[:, None] * g + groups.clamp_min(0)).reshape(-1)
            w = real.reshape(-1, 1).to(h.dtype)
            sums = h.new_zeros(B * g, H).index_add_(0, gidx, flat * w)
            cnt = h.new_zeros(B * g, 1).index_add_(0, gidx, w)
            summary = (sums / cnt.clamp_min(1)).view(B, g, H)  # mean-pooled group features
            nonempty = (cnt.view(B, g) > 0)
            gadj = (nonempty[:, :, None] & nonempty[:, None, :]) | torch.eye(g, dtype=torch.bool, device=h.device)
            gmsg, galpha = self.group_attn.dense(summary, gadj, None)  # (B, g, H)
            up = self.W_up(gmsg).reshape(B * g, H)[gidx].view(B, N, H)
            m = m + up * real[..., None]
            att = HierarchicalAttention(att, galpha * nonempty[:, None, :, None], groups)
        return self.norm(h + F.elu(m)), att


# ---------------------------------------------------------------------------
# The network
# ---------------------------------------------------------------------------


class GAIN(nn.Module):
    """GRU encoder + dynamic graph + L multi-head graph attention layers + intention head.

    ``obs_shift`` / ``obs_scale`` buffers normalise observations
    (``(obs - shift) / scale``); the trainer sets them from the training data
    and they travel in the state dict.
    """

    def __init__(self, config: GAINConfig):
        super().__init__()
        if config.obs_dim < 1 or config.n_intents < 1:
            raise ValueError(
                f"GAIN needs obs_dim and n_intents >= 1 (got {config.obs_dim}, {config.n_intents}); "
                "the trainer fills them from the data set"
            )
        self.config = config
        H = config.hidden
        self.register_buffer("obs_shift", torch.zeros(config.obs_dim))
        self.register_buffer("obs_scale", torch.ones(config.obs_dim))
        self.gru = nn.GRUCell(config.obs_dim, H)
        self.edge_scorer = EdgeScorer(H, config.edge_hidden) if config.edge_bias and config.attention != "mlp" else None
        self.layers = nn.ModuleList(GAINLayer(config) for _ in range(config.layers))
        self.intent_head = nn.Linear(H, config.n_intents)

    # -- helpers -----------------------------------------------------------

    def initial_hidden(self, batch: int, n_agents: int) -> Tensor:
        """Zero GRU state (B, N, H) on this model's device and dtype."""
        ref = self.obs_shift
        return torch.zeros(batch, n_agents, self.config.hidden, device=ref.device, dtype=ref.dtype)

    def _encode(self, obs: Tensor, hidden: Tensor, mask: Tensor) -> Tensor:
        B, N, d = obs.shape
        x = (obs - self.obs_shift) / self.obs_scale
        x = torch.where(mask[..., None], x, torch.zeros((), dtype=x.dtype, device=x.device))
        h = self.gru(x.reshape(B * N, d), hidden.reshape(B * N, -1)).view(B, N, -1)
        return torch.where(mask[..., None], h, torch.zeros((), dtype=h.dtype, device=h.device))

    def _graph(self, h: Tensor, mask: Tensor, positions: Tensor | None) -> dict:
        cfg = self.config
        B, N, _ = h.shape
        graph: dict = {}
        if cfg.attention == "mlp":
            return graph
        if cfg.attention == "dense":
            eye = torch.eye(N, dtype=torch.bool, device=h.device)
            graph["adj"] = (mask[:, :, None] & mask[:, None, :]) | eye
            if self.edge_scorer is not None:
                graph["bias"] = self.edge_scorer.dense(h)
            return graph
        if cfg.attention == "sparse":
            pts = positions if positions is not None else h.detach()
            edges = knn_edges(pts, mask, cfg.sparse_k, cfg.sparse_radius)
        else:
            g = cfg.n_groups if cfg.n_groups is not None else max(1, round(math.sqrt(N)))
            g = min(g, N)
            groups = spatial_groups(positions, mask, g)
            edges = _group_edges(groups, g)
            graph["groups"], graph["n_groups"] = groups, g
        graph["edges"] = edges
        if self.edge_scorer is not None:
            b, dst, src = edges
            graph["bias"] = self.edge_scorer.edges(h.reshape(B * N, -1), b * N + dst, b * N + src)
        return graph

    def _propagate(self, h: Tensor, mask: Tensor, positions: Tensor | None):
        graph = self._graph(h, mask, positions)
        att: Attention = None
        x = h
        for layer in self.layers:
            x, att = layer(x, graph)
        m = mask[..., None]
        zero = torch.zeros((), dtype=x.dtype, device=x.device)
        x = torch.where(m, x, zero)
        logits = torch.where(m, self.intent_head(x), zero)
        if isinstance(att, Tensor):  # dense: zero the rows of masked agents
            att = att * mask[:, None, :, None]
        return x, logits, att

    @staticmethod
    def _check(obs: Tensor, mask: Tensor | None, lead: int) -> Tensor:
        if obs.dim() != lead + 1:
            raise ValueError(f"obs must have {lead + 1} dims, got shape {tuple(obs.shape)}")
        if mask is None:
            return torch.ones(obs.shape[:-1], dtype=torch.bool, device=obs.device)
        if mask.shape != obs.shape[:-1]:
            raise ValueError(f"mask shape {tuple(mask.shape)} does not match obs {tuple(obs.shape[:-1])}")
        return mask.bool()

    # -- public API --------------------------------------------------------

    def forward_step(
        self,
        obs: Tensor,
        hidden: Tensor | None = None,
        mask: Tensor | None = None,
        positions: Tensor | None = None,
        reset_mask: Tensor | None = None,
    ) -> GAINOutput:
        """One time step, for acting.

        obs (B, N, d_o); hidden (B, N, H) carried from the previous step (None =
        zeros); mask (B, N) True for agents in play (None = all); positions
        (B, N, 2) for sparse/hierarchical neighbourhoods (None = feature
        distance / index chunks); reset_mask (B,) or (B, N) True where an
        episode starts at this step: the carried hidden is zeroed first.
        """
        mask = self._check(obs, mask, 2)
        B, N, _ = obs.shape
        if hidden is None:
            hidden = self.initial_hidden(B, N)
        if reset_mask is not None:
            r = reset_mask.bool()
            if r.dim() == 1:
                r = r[:, None].expand(B, N)
            hidden = hidden.masked_fill(r[..., None], 0.0)
        h = self._encode(obs, hidden, mask)
        x, logits, att = self._propagate(h, mask, positions)
        return GAINOutput(torch.softmax(logits, -1), logits, h, x, att)

    def forward_sequence(
        self,
        obs: Tensor,
        mask: Tensor | None = None,
        positions: Tensor | None = None,
        episode_start: Tensor | None = None,
        hidden: Tensor | None = None,
    ) -> GAINOutput:
        """A sequence, for training: obs (B, T, N, d_o), mask (B, T, N), positions
        (B, T, N, 2), episode_start (B, T) or (B, T, N) True where an episode
        starts (hidden zeroed before that step), hidden (B, N, H) before t = 0.

        The GRU runs step by step; the graph layers then run on all B*T steps at
        once.  Outputs have leading dims (B, T, N); ``hidden[:, -1]`` is the
        state to carry on.  Dense attention is (B, T, K, N, N); edge lists index
        the flattened B*T rows (row = b*T + t).
        """
        mask = self._check(obs, mask, 3)
        B, T, N, _ = obs.shape
        h = self.initial_hidden(B, N) if hidden is None else hidden
        hs = []
        for t in range(T):
            if episode_start is not None:
                r = episode_start[:, t].bool()
                if r.dim() == 1:
                    r = r[:, None].expand(B, N)
                h = h.masked_fill(r[..., None], 0.0)
            h = self._encode(obs[:, t], h, mask[:, t])
            hs.append(h)
        H = torch.stack(hs, 1)  # (B, T, N, H)
        flat_pos = None if positions is None else positions.reshape(B * T, N, -1)
        x, logits, att = self._propagate(H.reshape(B * T, N, -1), mask.reshape(B * T, N), flat_pos)
        if isinstance(att, Tensor):
            att = att.view(B, T, *att.shape[1:])
        x, logits = x.view(B, T, N, -1), logits.view(B, T, N, -1)
        return GAINOutput(torch.softmax(logits, -1), logits, H, x, att)

    def forward(self, obs: Tensor, *args, **kwargs) -> GAINOutput:
        """forward_step for (B, N, d) input, forward_sequence for (B, T, N, d)."""
        return self.forward_step(obs, *args, **kwargs) if obs.dim() == 3 else self.forward_sequence(obs, *args, **kwargs)

    def loss(self, out: GAINOutput, labels: Tensor, mask: Tensor | None = None, **kw) -> tuple[Tensor, dict]:
        """intention_loss with this model's lambda_kl."""
        if mask is None:
            mask = torch.ones(labels.shape, dtype=torch.bool, device=labels.device)
        return intention_loss(out.logits, labels, mask, self.config.lambda_kl, **kw)


# ---------------------------------------------------------------------------
# Loss (paper 3.3.1)
# ---------------------------------------------------------------------------


def intention_loss(
    logits: Tensor,
    labels: Tensor,
    mask: Tensor,
    lambda_kl: float,
    reduction: Literal["mean", "sum"] = "mean",
) -> tuple[Tensor, dict]:
    """L_intent = sum_i CE(y_i, p_i) + lambda * KL(p_i || p_bar), batched.

    logits (..., N, C), labels (..., N) int (-1 = no label), mask (..., N) bool.
    Every leading index s (a batch row, or a (batch, time) pair) is one team
    at one step.  With R_s the real agents (mask) of row s and L_s those of
    them with a label >= 0:

        p_bar_s = (1/|R_s|) sum_{i in R_s} p_si             (mean over real agents)
        KL_si   = sum_c p_sic (log p_sic - log p_bar_sc)

    reduction "mean" (default):
        loss = sum_s sum_{i in L_s} CE_si / max(1, sum_s |L_s|)
             + lambda * sum_s sum_{i in R_s} KL_si / max(1, sum_s |R_s|)
      i.e. the paper's per-step sum over agents, averaged per agent so that
      lambda and the learning rate do not depend on the team size.
    reduction "sum": the paper's sum over agents, averaged over the rows s
      that hold at least one real agent:
        loss = (1/S') sum_s [ sum_{i in L_s} CE_si + lambda sum_{i in R_s} KL_si ].

    Masked agents are excluded everywhere (CE, KL and p_bar); unlabelled real
    agents (-1) are left out of CE but still count in p_bar and the KL term,
    which needs no label.  p_bar is not detached.  Returns (loss, stats) with
    stats {"ce", "kl"} (per-agent means, floats) and counts.
    """
    C = logits.shape[-1]
    N = logits.shape[-2]
    lg = logits.reshape(-1, N, C)
    y = labels.reshape(-1, N)
    m = mask.reshape(-1, N).bool()
    lab = m & (y >= 0)
    logp = torch.log_softmax(lg, -1)
    ce = -logp.gather(-1, y.clamp_min(0)[..., None]).squeeze(-1)  # (S, N)
    ce = torch.where(lab, ce, torch.zeros((), dtype=ce.dtype, device=ce.device))
    p = logp.exp()
    w = m.to(p.dtype)[..., None]
    n_real = m.sum(-1, keepdim=True).clamp_min(1).to(p.dtype)  # (S, 1)
    p_bar = (p * w).sum(1) / n_real  # (S, C)
    log_pbar = torch.log(p_bar.clamp_min(1e-12))
    kl = (p * (logp - log_pbar[:, None, :])).sum(-1)
    kl = torch.where(m, kl, torch.zeros((), dtype=kl.dtype, device=kl.device))
    n_lab, n_r = int(lab.sum()), int(m.sum())
    ce_sum, kl_sum = ce.sum(), kl.sum()
    if reduction == "mean":
        loss = ce_sum / max(1, n_lab) + lambda_kl * kl_sum / max(1, n_r)
    elif reduction == "sum":
        rows = max(1, int(m.any(-1).sum()))
        loss = (ce_sum + lambda_kl * kl_sum) / rows
    else:
        raise ValueError(f"reduction must be 'mean' or 'sum', got {reduction!r}")
    stats = {
        "ce": float(ce_sum.detach()) / max(1, n_lab),
        "kl": float(kl_sum.detach()) / max(1, n_r),
        "n_labelled": n_lab,
        "n_real": n_r,
    }
    return loss, stats
