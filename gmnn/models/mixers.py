"""Mixing layers, registered in ``MIXERS``: intra-set, the summary inter-set, CCM (fused and reference).

PointMixer's mixer is in :mod:`gmnn.models.pointmixer_layers`; the inter-set operators
(``edges``, and ``summary`` registered here) in :mod:`gmnn.models.interset`.

Mixer contract (what a plugin registers, see docs/models.md)::

    @MIXERS.register("my_mixer")
    class MyMixer(nn.Module):
        def __init__(self, channels: int, levels: list[int], k: int = 8, norm: str = "batch"): ...
            # channels, levels: given by the backbone; the mixer node's own keys ({name: my_mixer, k: 4})
            # are checked against this signature; the backbone's shared weights,
            # learnable_weights, share_planes and norm come only if the signature names them
            # (gmnn.models.nodes, docs/overview.md)
        k_max: int          # neighbours it reads from the stage's kNN map (0: none)
        def forward(self, x: Tensor [N, channels], nbrs: Neighbourhood) -> Tensor [N, channels]

``nbrs`` is the resolution's shared :class:`~gmnn.models.neighbourhood.Neighbourhood`:
``nbrs.idx`` [N, K >= k_max] sorted kNN (self first), ``nbrs.level(k)``, ``nbrs.rel``,
``nbrs.valid``, ``nbrs.inverse(k)``, ``nbrs.pos``, ``nbrs.batch``.
"""

from __future__ import annotations

from typing import Optional, Sequence

import torch
from torch import nn

from gmnn import ops
from gmnn.models import nodes
from gmnn.models.layers import check_channels, heads_for, row_chunks
from gmnn.models.levels import LevelWeights
from gmnn.models.neighbourhood import Neighbourhood
from gmnn.models.interset import INTER_SETS, EdgeInterSet, inter_name, mix_weighted_edges, project_values
from gmnn.models.registries import MIXERS, SCORING
from gmnn.models.scoring import CCMScore, PairScore, hidden_width

IMPLS = ("fused", "reference", "single")
AGGREGATIONS = ("auto", "gather", "csr", "recompute")
# InverseMixing's sum: csr (no gradients), kernel (CPU, with them), scatter (the tensor form, any device)
INVERSE_HOWS = ("auto", "csr", "kernel", "scatter")
BLOCK_IMPLS = ("auto", "kernel", "ops")   # CCMMixer.block_impl


# -- weighted gather-sum (gmnn.ops.weighted_sums) -------------------------------------------
def _no_grad_needed(*tensors: torch.Tensor) -> bool:
    return not (torch.is_grad_enabled() and any(t.requires_grad for t in tensors))


def aggregate(values: torch.Tensor, idx: torch.Tensor, weights: torch.Tensor, how: str = "auto") -> torch.Tensor:
    """Weighted gather-sum; ``auto``: CSR products when no gradient is needed, else
    ``recompute`` (:func:`gmnn.ops.gather_sum`: CSR forward, its own backward);
    ``gather``: plain autograd through the gather. Under ``torch.compile``, which traces
    neither sparse tensors nor numba, ``auto`` takes the gather-sum's custom op on CPU
    (``IntraSet.compiled_sum``), else the gather."""
    if how == "auto" and torch.compiler.is_compiling():
        # compiled: no sparse tensors; on CPU the gather-sum's custom op (its kernels), else the gather
        how = "recompute" if IntraSet.compiled_sum == "kernel" and ops.weighted_sums_supported(values, weights) \
            else "gather"
    if how == "auto":
        how = "csr" if _no_grad_needed(values, weights) else "recompute"
    if how == "csr":
        return ops.csr_weighted_sum(values, idx, weights)
    if how == "recompute":
        return ops.gather_sum(values, idx, weights)
    return ops.weighted_gather(values, idx, weights)


# -- intra-set ------------------------------------------------------------------------------
class IntraSet(nn.Module):
    """Intra-set mixing: u_i = sum_j W_ij * g3(x_j) over the query's neighbours.

    ``impl``: ``fused`` folds every level into one weight per neighbour over one
    sorted map at the largest k (:func:`gmnn.ops.fold_level_weights`); ``reference``
    queries kNN per level and takes each level's softmax separately (same
    parameters, same outputs; the oracle in tests); ``single`` is the plain
    one-level softmax (PointMixer's intra-set). Works for query != source
    (transitions). Without gradients the per-edge score work runs in row chunks
    of about ``chunk_edges`` edges (cache-sized), and ``aggregation`` picks the
    weighted sum (``auto``/``gather``/``csr``).
    """

    # under torch.compile (MixerBlock.compile_from) the weighted sum with gradients: "kernel" the
    # custom op gmnn::gather_sum (CSR forward, numba backward; CPU), "gather" the traced dense gather
    compiled_sum = "kernel"

    def __init__(self, channels: int, levels: Sequence[int], weights: Optional[Sequence[float]] = None,
                 learnable_weights: bool = False, share_planes: int = 8, score: str = "ccm",
                 score_args: Optional[dict] = None, impl: str = "fused", mask_padding: bool = True,
                 chunk_edges: int = 16384, aggregation: str = "auto", value_pos: bool = False):
        super().__init__()
        check_channels("channels", channels)
        if impl not in IMPLS:
            raise ValueError(f"impl: expected one of {IMPLS}, got {impl!r}")
        if aggregation not in AGGREGATIONS:
            raise ValueError(f"aggregation: expected one of {AGGREGATIONS}, got {aggregation!r}")
        self.levels = LevelWeights(levels, weights, learnable_weights)
        if impl == "single" and len(self.levels.unique_levels) != 1:
            raise ValueError(f"levels: the single-level mixer takes one k, got {self.levels.levels}")
        self.impl, self.aggregation = impl, aggregation
        self.heads = heads_for(channels, share_planes)
        args = dict(score_args or {})
        if score == "pointmixer":
            args.setdefault("k", self.levels.k_max)
        self.score = nodes.build(SCORING, "score_args", {"name": score, **args}, channels, self.heads)
        self.value = nn.Linear(channels, channels)  # g3
        if not isinstance(value_pos, bool):
            raise ValueError(f"value_pos: expected true or false, got {value_pos!r}")
        # value_pos: the values carry a linear embedding of the offset, g3(x_j) + D_v (e_i - e_j), as
        # PointMixer's do (the paper's eq. 6 has g3(x_j) alone; off by default)
        self.value_pos = nn.Linear(3, channels, bias=False) if value_pos else None
        self.pos_scale = float(args.get("pos_scale", 10.0))
        self.mask_padding = bool(mask_padding)
        self.chunk_edges = int(chunk_edges)
        # how the ccm score and the level fold run (no config key): "auto" / "torch" the tensor
        # path; "kernel" the gmnn.ops.score_fold_weights kernel (impl fused, score ccm, CPU): the same
        # numbers with nothing per edge saved for backward, but 0.5-0.97x the tensor path's speed
        # at every width on the idle 2-core machine (docs/benchmarks.md), so auto leaves it out
        self.score_impl = "auto"

    @property
    def k_max(self) -> int:
        return self.levels.k_max

    def width(self, nbrs: Neighbourhood) -> int:
        """The slots of ``nbrs`` this layer reads: k_max, or fewer when the slots past them are
        padding in every row (:meth:`Neighbourhood.width`) and masked, so they would add nothing."""
        return nbrs.width(self.k_max) if self.mask_padding else self.k_max

    def _weights(self, s: torch.Tensor, valid: Optional[torch.Tensor], out=None) -> torch.Tensor:
        if self.impl == "single":
            w = ops.masked_softmax(s, valid)
            return w if out is None else out.copy_(w)
        return ops.fold_level_weights(s, *self.levels.clamped(s.shape[2]), valid, out=out)

    def forward(self, x_src: torch.Tensor, x_dst: torch.Tensor, nbrs: Neighbourhood) -> torch.Tensor:
        """u [Nq, C] for the queries of ``nbrs`` (features x_dst) among its sources (x_src)."""
        if self.impl == "reference":
            return self._reference(x_src, x_dst, nbrs)
        w = self.weights(x_src, x_dst, nbrs)
        return self.with_position(aggregate(self.value(x_src), nbrs.level(w.shape[2]), w, self.aggregation), w, nbrs)

    def with_position(self, u: torch.Tensor, w: torch.Tensor, nbrs: Neighbourhood) -> torch.Tensor:
        """u plus sum_j W_ij D_v (e_i - e_j) when ``value_pos`` (else u): the values' position
        term. D_v is linear, so the sum is D_v applied per head to the weighted offsets
        sum_j W_hij (e_i - e_j) [Nq, H, 3]: no per-edge [C] rows."""
        if self.value_pos is None:
            return u
        H, n, k = w.shape
        offsets = torch.bmm(w.permute(1, 0, 2), self.scaled_rel(nbrs, k).to(w.dtype))     # [Nq, H, 3]
        return u + self.position_term(offsets)

    def scaled_rel(self, nbrs: Neighbourhood, k: int) -> torch.Tensor:
        """The offsets e_i - e_j of the first ``k`` slots [Nq, k, 3], as the value embedding reads them."""
        return nbrs.rel[:, :k] * self.pos_scale

    def position_term(self, offsets: torch.Tensor) -> torch.Tensor:
        """[Nq, C]: D_v applied per head to the weighted offsets [Nq, H, 3]."""
        n, H = offsets.shape[:2]
        return torch.einsum("nhd,hcd->nhc", offsets, self.value_pos.weight.view(H, -1, 3)).reshape(n, -1)

    def weights(self, x_src, x_dst, nbrs: Neighbourhood) -> torch.Tensor:
        """W [H, Nq, k]: one weight per (head, query, neighbour slot) with u_i = sum_j W_ij g3(x_j);
        k = :meth:`width` (k_max unless every slot past it is padding).

        ``fused``/``single``: the folded levels over the stage's sorted map; ``reference``:
        each level's own kNN query and softmax, placed on the slots of ``nbrs`` that hold
        the same neighbour (so it checks the prefix property instead of assuming it).
        """
        if self.impl == "reference":
            return self._reference_weights(x_src, x_dst, nbrs)
        k = self.width(nbrs)
        prep = self.score.prepare(x_src, x_dst, nbrs)
        valid = nbrs.valid_or_none(k) if self.mask_padding else None
        if self.score_impl == "kernel":
            pair = self.score.pair
            return ops.score_fold_weights(prep[0], prep[1], pair.out.weight, pair.out.bias, nbrs.level(k),
                                          *self.levels.clamped(k), valid)
        n = nbrs.num_query
        # compiled: one pass (the chunks write into slices of one buffer, which breaks the graph)
        whole = torch.is_grad_enabled() or torch.compiler.is_compiling()
        chunks = [slice(0, n)] if whole else row_chunks(n, k, self.chunk_edges)
        if len(chunks) == 1:
            return self._weights(self.score(prep, nbrs, chunks[0], k), valid)
        w = None  # no autograd here: each chunk writes its rows of one buffer
        for r in chunks:
            s = self.score(prep, nbrs, r, k)
            if w is None:   # float32 at least: under autocast s is bfloat16, the fold float32 (gmnn.ops.amp)
                w = s.new_empty(s.shape[0], n, k, dtype=torch.promote_types(s.dtype, torch.float32))
            self._weights(s, None if valid is None else valid[r], out=w[:, r])
        return w

    def _level_maps(self, nbrs: Neighbourhood):
        src_pos = None if nbrs.self_map else nbrs.source_pos
        src_batch = None if nbrs.self_map else nbrs.source_batch
        for l, k in enumerate(self.levels.levels):
            yield l, Neighbourhood.query(nbrs.pos, nbrs.batch, k, src_pos, src_batch, backend=nbrs.backend)

    def _reference_weights(self, x_src, x_dst, nbrs: Neighbourhood) -> torch.Tensor:
        prep = self.score.prepare(x_src, x_dst, nbrs)
        K = self.k_max
        big = nbrs.level(K)
        big_valid = nbrs.valid[:, :K]
        W = None
        for l, nb in self._level_maps(nbrs):
            a = ops.masked_softmax(self.score(prep, nb, slice(None), nb.k), nb.valid if self.mask_padding else None)
            same = (big.unsqueeze(2) == nb.idx.unsqueeze(1)) & big_valid.unsqueeze(2) & nb.valid.unsqueeze(1)
            term = self.levels.weight[l] * torch.einsum("nKk,hnk->hnK", same.to(a.dtype), a)
            W = term if W is None else W + term
        return W

    def _reference(self, x_src, x_dst, nbrs: Neighbourhood) -> torch.Tensor:
        """Per level: its own kNN query, its own softmax; then the weighted sum."""
        prep = self.score.prepare(x_src, x_dst, nbrs)
        values = self.value(x_src)
        u = None
        for l, nb in self._level_maps(nbrs):
            s = self.score(prep, nb, slice(None), nb.k)
            a = ops.masked_softmax(s, nb.valid if self.mask_padding else None)
            term = self.levels.weight[l] * self.with_position(ops.weighted_gather(values, nb.idx, a), a, nb)
            u = term if u is None else u + term
        return u


# -- grouped mixing through an inverse map ---------------------------------------------------
class InverseMixing(nn.Module):
    """Sends each row owner's message to its neighbours, softmax-normalised per receiver.

    For a map ``nbrs`` (rows: owners i, entries: members j), receiver j gets
    sum over (i, slot) in M^-1_j of softmax_{group j}(t_{i, slot}) * msg_i, with
    t_{i, slot} = W ReLU(q(x_i) + D (e_i - e_j)) (:class:`PairScore`) plus an
    optional per-slot log-prior. Receivers in no set get zeros. Padded slots
    go to a sink group (see :meth:`Neighbourhood.inverse`). ``how`` (``auto``: the first
    that applies): ``csr`` sparse products without gradients, ``kernel`` the CPU
    :func:`gmnn.ops.weighted_scatter` with them, ``scatter`` the tensor form
    ([Nq, k, C] rows, then their sum; any device). All three give the same numbers.
    """

    scatter_impl = "auto"   # "torch": auto takes the tensor form with gradients (benchmarks; no config key)

    def __init__(self, channels: int, heads: int, hidden: Optional[int] = None, pos_scale: float = 10.0,
                 slot_prior: Optional[torch.Tensor] = None):
        super().__init__()
        d = hidden_width(channels, hidden)
        self.query = nn.Linear(channels, d)
        self.pair = PairScore(d, heads, pos_scale)
        self.heads = heads
        if slot_prior is not None:
            self.register_buffer("log_prior", slot_prior.clamp_min(1e-12).log(), persistent=False)
        else:
            self.log_prior = None

    def forward(self, owner_x: torch.Tensor, messages: torch.Tensor, nbrs: Neighbourhood,
                k: Optional[int] = None, how: str = "auto") -> torch.Tensor:
        # padded slots go to the inverse map's sink: those past every row's real ones can go
        k = nbrs.width(k)
        nq = nbrs.num_query
        member, owner = self.pair.node_terms(None, nbrs.source_pos, self.query(owner_x), nbrs.pos)
        t = self.pair.scores(member, owner, nbrs.level(k), slice(None))          # [H, Nq, k]
        if self.log_prior is not None:
            prior = self.log_prior[:k]
            if prior.numel() < k:  # a wider map than the levels: extra slots get the last prior
                prior = torch.cat([prior, prior[-1:].expand(k - prior.numel())])
            t = t + prior
        inv = nbrs.inverse(k)
        sorted_map = all(hasattr(inv, a) for a in ("perm", "ptr", "sorted_target"))
        if how == "auto":
            how = "csr" if sorted_map and _no_grad_needed(t, messages) else \
                "kernel" if self.scatter_impl == "auto" and ops.weighted_sums_supported(t, messages) else "scatter"
        if how not in INVERSE_HOWS:
            raise ValueError(f"how: expected one of {INVERSE_HOWS}, got {how!r}")
        if how == "csr":
            return self._csr(t.reshape(t.shape[0], -1), messages, nbrs, inv, k)[: nbrs.num_source]
        a = inv.softmax(t.permute(1, 2, 0))                                     # [Nq, k, H]
        if how == "kernel":   # the same sum without the [Nq, k, C] rows (gmnn.ops.weighted_sums)
            w = a.permute(2, 0, 1).contiguous()
            return ops.weighted_scatter(messages.contiguous(), inv.target.view(nq, k), w, inv.num_source)[: nbrs.num_source]
        vals = (a.unsqueeze(-1) * messages.view(nq, 1, self.heads, -1)).reshape(nq, k, -1)
        return inv.scatter_sum(vals)[: nbrs.num_source]

    @staticmethod
    def _csr(t: torch.Tensor, messages: torch.Tensor, nbrs: Neighbourhood, inv, k: int) -> torch.Tensor:
        """Grouped softmax and sum over the receiver-sorted pairs of the inverse map
        (its ``perm``/``ptr``), head-major, without any [Nq, k, C] tensor.

        exp(t - max_h) per pair (one maximum per head), the un-normalised sum as
        one sparse product per head, then a division by each group's sum. A
        group whose sum underflows (all its scores ~80 below the head's maximum)
        sends the whole call to the exact per-group-maximum version.
        """
        h = t.shape[0]
        key = ("inverse_csr", k)
        if key not in nbrs.cache:
            nbrs.cache[key] = (ops.csr_index(inv.ptr), ops.csr_index(torch.div(inv.perm, k, rounding_mode="floor")))
        crow, col = nbrs.cache[key]
        offsets = inv.ptr.unsqueeze(0).expand(h, -1)
        ts = t.index_select(1, inv.perm)                                        # [H, E] by receiver
        ex = (ts - ts.amax(1, keepdim=True)).exp_()
        den = torch.segment_reduce(ex, "sum", offsets=offsets, axis=1, unsafe=True)   # [H, S]
        tiny = torch.finfo(t.dtype).tiny * 2.0 ** 24
        if bool(((den < tiny) & (inv.counts > 0)).any()):
            gmax = torch.segment_reduce(ts, "max", offsets=offsets, axis=1, unsafe=True)
            ex = (ts - gmax.index_select(1, inv.sorted_target)).exp_()
            den = torch.segment_reduce(ex, "sum", offsets=offsets, axis=1, unsafe=True)
        num = ops.csr_heads(crow, col, ex, messages, crow.numel() - 1)              # [S, C]
        s_, c_all = num.shape
        den = den.clamp_min(tiny).t().unsqueeze(2)                              # empty groups: 0 / tiny = 0
        return (num.view(s_, h, -1) / den).view(s_, c_all)


@INTER_SETS.register("summary")
class InterSet(nn.Module):
    """The summary inter-set operator (``inter: summary``, GMNN's default before ``edges``):
    through the inverse map of the first ``k`` (``inter_k``) neighbours, node j gathers
    g4(u_i) from every set i that contains it, softmax-weighted over that group."""

    def __init__(self, channels: int, heads: int, k: int, hidden: Optional[int] = None, pos_scale: float = 10.0,
                 slot_prior: Optional[torch.Tensor] = None):
        super().__init__()
        self.k = check_channels("inter_k", k)
        self.message = nn.Linear(channels, channels)  # g4
        self.mix = InverseMixing(channels, heads, hidden, pos_scale, slot_prior)

    def forward(self, x: torch.Tensor, u: torch.Tensor, nbrs: Neighbourhood) -> torch.Tensor:
        return self.mix(x, self.message(u), nbrs, self.k)


# -- registered mixers ---------------------------------------------------------------------
@MIXERS.register("ccm")
class CCMMixer(nn.Module):
    """Collaborative Contextual Mixing: multi-level intra-set mixing + inter-set mixing.

    levels/weights: the kNN levels (prefixes of one sorted map) and their
    weights (default proportional to k: the paper's 0.1..0.4 for 16..64),
    fixed unless ``learnable_weights``. ``inter`` (an ``INTER_SETS`` name):

    * ``edges`` (default): PointMixer's inter-set mixing through the inverse map of the
      intra-set's own map (all k_max slots, i.e. the union of the levels): the per-edge
      terms W_ij g3(x_j) whose sum is u_i go back to j, normalised over j's inverse set;
      ``inter_k`` (default null: all k_max) sends only the first inter_k slots' terms;
    * ``summary``: g4(u_i) over the inverse map of the first ``inter_k`` neighbours
      (default the smallest level), the pairs' prior the log of the summed weights of
      the levels holding their slot (0 when inter_k is the smallest level);
    * ``none`` (or false): intra-set only.

    Output: u + v (intra-set + inter-set).
    """

    impl = "fused"
    edge_impl = "auto"  # gmnn.models.interset.mix_weighted_edges's impl (a class attribute: no config key)
    # the edges inter-set's whole edge stage (scores, fold, sum, inter-set): "kernel" one pass of
    # gmnn.ops.ccm_edges where it applies (CPU, eager, fused ccm score); "ops" the operators above
    # (edge_impl); "auto": the kernel where it applies. No config key (benchmarks, switch_ab.py).
    block_impl = "auto"

    def __init__(self, channels: int, levels: Sequence[int],
                 weights: Optional[Sequence[float]] = None, learnable_weights: bool = False,
                 share_planes: int = 8, score: str = "ccm", score_args: Optional[dict] = None,
                 inter="edges", inter_k: Optional[int] = None, inter_hidden: Optional[int] = None,
                 mask_padding: bool = True, chunk_edges: int = 16384, aggregation: str = "auto",
                 impl: Optional[str] = None, norm: str = "batch", value_pos: bool = False):
        super().__init__()
        self.intra = IntraSet(channels, levels, weights, learnable_weights, share_planes, score, score_args,
                              impl or self.impl, mask_padding, chunk_edges, aggregation, value_pos)
        lv = self.intra.levels
        self.inter_name = inter_name(inter)
        self.chunk_edges = int(chunk_edges)
        self.inter_k = None
        if self.inter_name == "none":
            self.inter = None
            return
        cls = INTER_SETS.get(self.inter_name)
        if getattr(cls, "needs_edges", False):
            # null: the intra-set's own k_max neighbours (PointMixer's); a smaller k: only the
            # terms of that prefix of the map go through the inter-set (its inverse map)
            if inter_k is not None:
                self.inter_k = check_channels("inter_k", inter_k)
                if self.inter_k > lv.k_max:
                    raise ValueError(f"inter_k: {self.inter_k} exceeds the largest level {lv.k_max}")
            self.inter = cls(channels, self.intra.heads, **nodes.offered(cls, {"norm": norm}, {}, ()))
            return
        self.inter_k = min(lv.levels) if inter_k is None else check_channels("inter_k", inter_k)
        if self.inter_k > lv.k_max:
            raise ValueError(f"inter_k: {self.inter_k} exceeds the largest level {lv.k_max}")
        pos_scale = float((score_args or {}).get("pos_scale", 10.0))
        with torch.no_grad():
            prior = lv.slot_prior(self.inter_k)
        offer = {"k": self.inter_k, "hidden": inter_hidden, "pos_scale": pos_scale, "slot_prior": prior, "norm": norm}
        self.inter = cls(channels, self.intra.heads, **nodes.offered(cls, offer, {}, ()))

    @property
    def k_max(self) -> int:
        return self.intra.k_max

    def forward(self, x: torch.Tensor, nbrs: Neighbourhood) -> torch.Tensor:
        if self.inter is None:
            return self.intra(x, x, nbrs)
        reference = self.intra.impl == "reference"
        if getattr(self.inter, "needs_edges", False):
            if self._edges_kernel_applies(x):
                return self._edges_kernel(x, nbrs)
            k = self.k_max
            if reference:  # the reference queries its own maps: one per level, one for the union
                nbrs = Neighbourhood.query(nbrs.pos, nbrs.batch, k, backend=nbrs.backend)
            w = self.intra.weights(x, x, nbrs)
            # w may cover fewer slots than k (IntraSet.width: the rest is padding in every row);
            # the inter-set's slots are trimmed alike, the trimmed ones counted in its norm
            width = w.shape[2]
            want = k if self.inter_k is None else self.inter_k
            # the reference keeps the tensor path of the inter-set too (the oracle of the kernel)
            out = mix_weighted_edges(self.inter, self.intra.value(x), nbrs.level(width), w, nbrs, self.chunk_edges,
                                     lambda v, i, a: aggregate(v, i, a, self.intra.aggregation),
                                     impl="torch" if reference else self.edge_impl, inter_k=min(want, width),
                                     repeats=want - min(want, width))
            return self.intra.with_position(out, w, nbrs)  # the inter-set mixes the g3 terms only
        u = self.intra(x, x, nbrs)
        if reference:  # the reference queries its own inter-set map too
            nbrs = Neighbourhood.query(nbrs.pos, nbrs.batch, self.inter_k, backend=nbrs.backend)
        return u + self.inter(x, u, nbrs)

    def _edges_kernel_applies(self, x: torch.Tensor) -> bool:
        if self.block_impl not in BLOCK_IMPLS:
            raise ValueError(f"CCMMixer.block_impl: expected one of {BLOCK_IMPLS}, got {self.block_impl!r}")
        intra = self.intra
        return self.block_impl != "ops" and intra.impl == "fused" and isinstance(intra.score, CCMScore) \
            and intra.aggregation == "auto" and isinstance(self.inter, EdgeInterSet) \
            and not torch.compiler.is_compiling() and ops.ccm_edges_supported(x)

    def _edges_kernel(self, x: torch.Tensor, nbrs: Neighbourhood) -> torch.Tensor:
        """The ``edges`` branch of :meth:`forward` as one pass of :func:`gmnn.ops.ccm_edges`: the
        same numbers; the per-node maps (g1, g3, the inter-set's projection) and the per-edge
        position scores (their norm takes its statistics over every edge) stay torch operators."""
        intra, op = self.intra, self.inter
        k = intra.width(nbrs)
        want = self.k_max if self.inter_k is None else self.inter_k
        kin = min(want, k)
        member, owner = intra.score.prepare(x, x, nbrs)
        ks, lw = intra.levels.clamped(k)
        values = intra.value(x)
        proj = project_values(op, values, intra.heads)
        n = nbrs.num_query
        pos = op.position_scores(-nbrs.rel[:, :kin], want - kin).reshape(n * kin, intra.heads)
        rel = intra.scaled_rel(nbrs, k) if intra.value_pos is not None else None
        pair = intra.score.pair
        u, off, r = ops.ccm_edges(member, owner, pair.out.weight, pair.out.bias, ks, lw, values, proj, pos,
                                  op.score_term.bias, op.value.bias, nbrs.level(k), nbrs.valid_or_none(k), rel,
                                  kin=kin, mask_fold=intra.mask_padding, order=self._row_order(nbrs))
        out = u + op.spread(r)
        return out if off is None else out + intra.position_term(off)

    @staticmethod
    def _row_order(nbrs: Neighbourhood) -> torch.Tensor:
        """The kernel's row order: the queries along a Morton curve (neighbouring rows gather the
        same rows: 1.6-1.8x at the resolutions 0-1 in a one-thread A/B, docs/benchmarks.md), cached."""
        if "locality_order" not in nbrs.cache:
            nbrs.cache["locality_order"] = ops.locality_order(nbrs.pos, nbrs.batch)
        return nbrs.cache["locality_order"]


@MIXERS.register("ccm_reference")
class CCMReferenceMixer(CCMMixer):
    """CCM computed level by level (one kNN query and one softmax per level).

    Same parameters and outputs as ``ccm``; slow; the oracle for the fused one.
    """

    impl = "reference"
