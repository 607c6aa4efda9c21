"""A user registers a mixer (and a score network) in their own module and picks it from YAML."""

import sys

import hydra
import pytest
import torch

from gmnn.models import GMNN
from gmnn.models.registries import MIXERS, SCORING
from gmnn.registry import import_user_modules

from models_testutil import TINY, batch_of, model_yaml as _yaml


def _drop(name):
    # the test imports the plugin itself: start from a clean registry and module cache
    MIXERS.unregister("mean_mixer")
    SCORING.unregister("distance_score")
    sys.modules.pop(name, None)


def test_plugin_mixer_from_yaml_forward_and_backward():
    _drop("plugin_example")
    assert "mean_mixer" not in MIXERS
    cfg = _yaml("gmnn", **TINY, mixer="mean_mixer", mixer_args={"k": 8})
    import_user_modules(["plugin_example"])     # what the entry point does with the config's plugins
    assert "mean_mixer" in MIXERS
    model = hydra.utils.instantiate(cfg)
    blocks = [m for m in model.modules() if type(m).__name__ == "MeanMixer"]
    n_blocks = sum(GMNN.DEFAULTS["backbone"]["enc_blocks"]) + sum(GMNN.DEFAULTS["backbone"]["dec_blocks"])
    assert len(blocks) == n_blocks
    out = model(batch_of(200, 100))
    out.sum().backward()
    assert all(b.lin.weight.grad is not None and b.lin.weight.grad.abs().sum() > 0 for b in blocks)
    # the rebuilt model (from its primitive config) finds the plugin's mixer again
    again = GMNN(**model.get_config())
    assert sum(type(m).__name__ == "MeanMixer" for m in again.modules()) == len(blocks)


def test_plugin_score_network_inside_ccm():
    _drop("plugin_example")
    import_user_modules(["plugin_example"])
    model = GMNN(**TINY, mixer_args={"score": "distance_score"},
                 down_args={"score": "distance_score"})
    scores = [m for m in model.modules() if type(m).__name__ == "DistanceScore"]
    n_blocks = sum(GMNN.DEFAULTS["backbone"]["enc_blocks"]) + sum(GMNN.DEFAULTS["backbone"]["dec_blocks"])
    assert len(scores) == n_blocks + 4     # blocks + transitions down
    model(batch_of(150)).sum().backward()
    assert all(s.a.grad is not None for s in scores)


def test_model_level_plugins_that_were_not_imported_are_a_clear_error():
    """Plugins are imported once, by the entry point, from the config's top-level list; an
    older model config's own ``plugins`` must already be imported, or the error says where
    to list them."""
    _drop("plugin_example")
    with pytest.raises(ValueError, match=r"model\.plugins: \['plugin_example'\] are not imported.*top-level"):
        GMNN(**TINY, plugins=["plugin_example"])
    import_user_modules(["plugin_example"])
    assert sum(type(m).__name__ == "MeanMixer" for m in GMNN(**TINY, mixer="mean_mixer", plugins=["plugin_example"]).modules())


def test_unknown_plugin_mixer_lists_the_known_ones():
    with pytest.raises(ValueError, match=r"^model\.backbone\.mixer\.name: unknown mixer 'not_registered'; registered mixer names: .*ccm"):
        GMNN(**TINY, mixer="not_registered")


def test_mixer_without_k_max_is_rejected():
    class NoK(torch.nn.Module):
        def __init__(self, channels, levels, **kw):
            super().__init__()

        def forward(self, x, nbrs):
            return x

    MIXERS.register("no_k_mixer", NoK, force=True)
    try:
        with pytest.raises(ValueError, match="k_max"):
            GMNN(**TINY, mixer="no_k_mixer")
    finally:
        MIXERS.unregister("no_k_mixer")
