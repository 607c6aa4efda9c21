"""The operator registries, one per kind (see docs/operators.md).

* ``KNN``      backends of :func:`gmnn.ops.knn` (``fn(query, source, k, qb, sb) -> idx``)
* ``SAMPLERS`` backends of :func:`gmnn.ops.fps` and cheaper samplers
* ``INVERSE``  inverse index maps of a kNN result and their grouped reductions

The model parts built from them (mixers, score networks, transitions, frame encoders)
have their registries in the models layer, :mod:`gmnn.models.registries`.
"""

from gmnn.registry import Registry

KNN = Registry("knn")
SAMPLERS = Registry("sampler")
INVERSE = Registry("inverse")

ALL = {r.kind: r for r in (KNN, SAMPLERS, INVERSE)}
