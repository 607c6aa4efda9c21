"""Score networks: one score per (query, neighbour, head), registered in ``SCORING``.

Contract of a score network (what a plugin registers)::

    @SCORING.register("my_score")
    class MyScore(nn.Module):
        def __init__(self, channels: int, heads: int, hidden: int = 8): ...   # + the keys of score_args
        def prepare(self, x_src, x_dst, nbrs):     # per-node terms, computed once per node
            ...
        def forward(self, prep, nbrs, rows, k):
            # scores of the first k neighbours of the query rows ``rows`` (a slice):
            # nbrs.idx[rows, :k], nbrs.rel[rows, :k] (e_i - e_j), nbrs.valid[rows, :k] ...
            return scores                             # [heads, n, k] (head-major)

``prepare`` runs once per layer call (``x_src`` [Ns, C] are the neighbours'
features, ``x_dst`` [Nq, C] the queries'; the same tensor for a self map);
``forward`` may run on row chunks (inference), so rows must be independent.
Scores are head-major ([heads, n, k]): each head's weights are then one
contiguous block, which is what the sparse products of the aggregation read.
"""

from __future__ import annotations

from typing import Optional

import torch
from torch import nn

from gmnn.models.layers import check_channels
from gmnn.models.registries import SCORING


def hidden_width(channels: int, hidden: Optional[int]) -> int:
    """Default width of per-edge hidden features: max(8, C / 4)."""
    if hidden is None:
        return max(8, channels // 4)
    return check_channels("hidden", hidden)


class PairScore(nn.Module):
    """s_ij = W2 ReLU(a_j + b_i + D (e_i - e_j)) + c: a two-layer MLP on [node terms; delta(e_i - e_j)].

    The MLP's first layer is linear in its inputs, so it splits into per-node
    terms: a_j - D e_j for the neighbour and b_i + D e_i for the query, each
    computed once per node; per edge only a gather, an add, the ReLU and the
    last layer (width ``heads``) remain. ``pos_scale`` multiplies the
    normalised positions so that neighbour offsets are O(1) at the finest
    levels (it only rescales the initialisation of D).
    """

    def __init__(self, hidden: int, heads: int, pos_scale: float = 10.0):
        super().__init__()
        self.delta = nn.Linear(3, hidden, bias=False)
        self.out = nn.Linear(hidden, check_channels("heads", heads))
        self.pos_scale = float(pos_scale)

    def node_terms(self, member_term, member_pos, owner_term, owner_pos):
        """(member [Ns, d], owner [Nq, d]) per-node terms; ``*_term`` may be None."""
        m = -self.delta(member_pos * self.pos_scale)
        o = self.delta(owner_pos * self.pos_scale)
        if member_term is not None:
            m = m + member_term
        if owner_term is not None:
            o = o + owner_term
        return m, o

    def scores(self, member, owner, idx: torch.Tensor, rows) -> torch.Tensor:
        """[H, n, k] scores of the pairs (row owner i, member idx[i, s])."""
        n, k = idx.shape
        h = member.index_select(0, idx.reshape(-1)).view(n, k, -1) + owner[rows].unsqueeze(1)
        h = torch.relu_(h).view(n * k, -1)
        # W h^T: a transposed operand costs nothing in the GEMM and yields head-major scores
        return torch.addmm(self.out.bias.unsqueeze(1), self.out.weight, h.t()).view(-1, n, k)


@SCORING.register("ccm")
class CCMScore(nn.Module):
    """The CCM score s_ij = g2([g1(x_j); delta(e_i - e_j)]), shared across levels.

    g2 is a two-layer MLP (hidden width ``hidden``, default max(8, C/4)) on the
    concatenation of g1(x_j) (linear, per node) and the linear relative-position
    encoding delta; see :class:`PairScore` for how it runs in per-node terms.
    Nothing depends on k, so one network serves every level.
    """

    def __init__(self, channels: int, heads: int, hidden: Optional[int] = None, pos_scale: float = 10.0):
        super().__init__()
        d = hidden_width(channels, hidden)
        self.g1 = nn.Linear(check_channels("channels", channels), d)
        self.pair = PairScore(d, heads, pos_scale)

    def prepare(self, x_src, x_dst, nbrs):
        return self.pair.node_terms(self.g1(x_src), nbrs.source_pos, None, nbrs.pos)

    def forward(self, prep, nbrs, rows, k):
        return self.pair.scores(prep[0], prep[1], nbrs.idx[rows, :k], rows)
