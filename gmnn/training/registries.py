"""The registries of training's choosable parts (docs/overview.md, "Building a part").

A config chooses each with a node ``{name: <registered name>, ...its arguments}``:

* ``OPTIMIZERS``  ``optimizer: {name: adamw, lr: 0.003}``: ``cls(params, **args)`` (torch's)
* ``SCHEDULERS``  ``scheduler: {name: warmup_cosine, warmup: 0.05}``: ``fn(optimizer, total, **args)``
  returning the scheduler; ``fn.interval`` is where Lightning steps it (step or epoch)
* ``LOSSES``      ``loss: {name: focal, gamma: 2.0}``: ``fn(logits, target, weight, ignore_index, **args)``
* ``INSTANCE_LOSSES``  ``instance_loss: {name: null, weight: 1.0}``: ``fn(raw, pos, instance, batch, head, **args)``
  (gmnn.training.instance_losses; null: the instance head's own)
* ``OBJECT_LOSSES``  ``object_loss: {name: mean_logits, weight: 0.0}``: ``fn(logits, target, instance, batch, **args)``
  (gmnn.training.object_losses; one term per ground-truth object)

A plugin registers its own the same way (``@OPTIMIZERS.register("lion")``) and is named
in ``plugins:``. Filled by :mod:`gmnn.training.optim`, :mod:`gmnn.training.losses` and
:mod:`gmnn.training.instance_losses` and
:mod:`gmnn.training.object_losses`.
"""

from gmnn.registry import Registry

OPTIMIZERS = Registry("optimizer")
SCHEDULERS = Registry("scheduler")
LOSSES = Registry("loss")
INSTANCE_LOSSES = Registry("instance_loss")
OBJECT_LOSSES = Registry("object_loss")

__all__ = ["OPTIMIZERS", "SCHEDULERS", "LOSSES", "INSTANCE_LOSSES", "OBJECT_LOSSES"]
