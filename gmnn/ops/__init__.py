"""Graph operators: registered plugins with interchangeable backends, and the operators that own their autograd.

This package's namespace is the operators' public API; :mod:`gmnn.models` uses nothing else
(``from gmnn import ops``; an import-linter contract in pyproject.toml forbids it the modules
below). See docs/operators.md.

* index maps: :func:`knn`, :func:`knn_levels`, :func:`fps` / :func:`sample`,
  :func:`inverse_map` (:class:`InverseMap`), the registries ``KNN``, ``SAMPLERS``,
  ``INVERSE`` (the model parts' registries, ``MIXERS``, ``SCORING``, ..., are
  :mod:`gmnn.models.registries`');
* sums over the pairs of a map, each a ``torch.autograd.Function`` next to its kernels
  (forward and backward written out; numba on CPU): :func:`gather_sum` and
  :func:`weighted_scatter` (:mod:`~gmnn.ops.weighted_sums`), :func:`fold_level_weights`
  (:mod:`~gmnn.ops.level_fold`), :func:`score_fold_weights` (:mod:`~gmnn.ops.score_fold`), :func:`edge_softmax_sum`
  (:mod:`~gmnn.ops.edge_mix`), a CCM block's whole edge stage :func:`ccm_edges`
  (:mod:`~gmnn.ops.ccm_block`: scores, fold, sum and edges inter-set in one pass), the by-source layout (:mod:`~gmnn.ops.by_source`);
  :func:`weighted_sums_supported` and :func:`edge_softmax_sum_supported` say whether their
  CPU kernels run the given tensors, :func:`edge_softmax_sum_pays` whether that kernel is the
  faster path;
* under CPU autocast the pair sums run in float32 (:func:`float32_under_autocast`, :mod:`~gmnn.ops.amp`);
* the argument checks the operators share (:func:`check_pos`, :func:`check_batch`,
  :func:`check_ratio`).
"""

from gmnn.ops.registries import ALL as REGISTRIES, INVERSE, KNN, SAMPLERS
from gmnn.ops.checks import check_batch, check_pos, check_ratio
from gmnn.ops.knn import knn, knn_levels
from gmnn.ops.sampling import fps, sample
from gmnn.ops.inverse import InverseMap, inverse_map
from gmnn.ops.weighted_sums import (GatherSum, WeightedScatter, csr_heads, csr_index, csr_weighted_sum, gather_sum,
                                    weighted_gather, weighted_scatter)
from gmnn.ops.gather_sum_grad import supported as weighted_sums_supported
from gmnn.ops.level_fold import FoldFast, fold_level_weights, masked_softmax
from gmnn.ops.score_fold import ScoreFold, score_fold_weights
from gmnn.ops.edge_mix import EdgeSoftmaxSum, edge_softmax_sum
from gmnn.ops.edge_mix import pays as edge_softmax_sum_pays
from gmnn.ops.ccm_block import CCMEdges, ccm_edges, locality_order
from gmnn.ops.ccm_block import supported as ccm_edges_supported
from gmnn.ops.edge_mix import supported as edge_softmax_sum_supported
from gmnn.ops.by_source import FromSlots, SourceSlots, ToSlots, contract_by_source, from_slots, source_slots, to_slots
from gmnn.ops.amp import float32_under_autocast

# under CPU autocast (bfloat16) the operators that sum over pairs run in float32 (gmnn.ops.amp)
gather_sum, weighted_scatter, csr_weighted_sum, csr_heads, fold_level_weights, score_fold_weights, \
    edge_softmax_sum, ccm_edges = map(float32_under_autocast, (gather_sum, weighted_scatter, csr_weighted_sum,
                                                               csr_heads, fold_level_weights, score_fold_weights,
                                                               edge_softmax_sum, ccm_edges))

__all__ = [
    "knn", "knn_levels", "fps", "sample", "inverse_map", "InverseMap", "KNN", "SAMPLERS", "INVERSE", "REGISTRIES",
    "check_pos", "check_batch", "check_ratio",
    "gather_sum", "GatherSum", "weighted_scatter", "WeightedScatter", "weighted_gather", "csr_weighted_sum",
    "csr_heads", "csr_index", "weighted_sums_supported",
    "fold_level_weights", "FoldFast", "masked_softmax",
    "score_fold_weights", "ScoreFold",
    "edge_softmax_sum", "EdgeSoftmaxSum", "edge_softmax_sum_supported", "edge_softmax_sum_pays",
    "ccm_edges", "CCMEdges", "ccm_edges_supported", "locality_order",
    "float32_under_autocast",
    "SourceSlots", "source_slots", "ToSlots", "FromSlots", "to_slots", "from_slots", "contract_by_source",
]
