"""The registries of the models' choosable parts, owned by the models layer.

* ``BACKBONES``       a segmentor's backbone (``unet``: gmnn.models.unet)
* ``HEADS``           a segmentor's per-event semantic head (``linear``: gmnn.models.heads)
* ``MIXERS``          whole mixing layers (``nn.Module`` classes) — what users register
* ``SCORING``         per-neighbour score networks (``nn.Module`` classes)
* ``INTER_SETS``      inter-set operators of the CCM mixer (``edges``, ``summary``)
* ``DOWN``, ``UP``    transitions down and up of the U-Net
* ``FRAME_ENCODERS``  event-to-frame encoders of the frame baselines (gmnn.models.frames)
* ``INSTANCE_HEADS``  class-agnostic instance heads (gmnn.models.instance_heads)
* ``OBJECT_HEADS``    object-level classifiers of event groups (gmnn.models.object_heads)

Importing :mod:`gmnn.models` fills them. The operators' backends (``KNN``, ``SAMPLERS``,
``INVERSE``) are :mod:`gmnn.ops`'s. A config chooses an entry by its registered name
(docs/overview.md, "Building a part"); a plugin registers its own the same way and is
named in ``plugins:``.
"""

from gmnn.registry import Registry

BACKBONES = Registry("backbone")
HEADS = Registry("head")
MIXERS = Registry("mixer")
SCORING = Registry("scoring")
INTER_SETS = Registry("inter_set")
DOWN = Registry("transition_down")
UP = Registry("transition_up")
FRAME_ENCODERS = Registry("frame_encoder")
INSTANCE_HEADS = Registry("instance_head")
OBJECT_HEADS = Registry("object_head")

ALL = {r.kind: r for r in (BACKBONES, HEADS, MIXERS, SCORING, INTER_SETS, DOWN, UP, FRAME_ENCODERS, INSTANCE_HEADS,
                           OBJECT_HEADS)}

__all__ = ["BACKBONES", "HEADS", "MIXERS", "SCORING", "INTER_SETS", "DOWN", "UP", "FRAME_ENCODERS", "INSTANCE_HEADS", "OBJECT_HEADS",
           "ALL"]
