"""Graph operators as registered plugins with interchangeable backends.

Public, stable functions: :func:`knn`, :func:`knn_levels`, :func:`fps`,
:func:`inverse_map`, and the registries ``KNN``, ``SAMPLERS``, ``INVERSE`` (the model
parts' registries, ``MIXERS``, ``SCORING``, ..., are :mod:`gmnn.models.registries`').
See docs/operators.md.
"""

from gmnn.ops.registries import ALL as REGISTRIES, INVERSE, KNN, SAMPLERS
from gmnn.ops.knn import knn, knn_levels
from gmnn.ops.sampling import fps
from gmnn.ops.inverse import InverseMap, inverse_map

__all__ = ["knn", "knn_levels", "fps", "inverse_map", "InverseMap", "KNN", "SAMPLERS", "INVERSE", "REGISTRIES"]
