"""Models: GMNN (Collaborative Contextual Mixing), PointMixer and GTNN-like variants.

Importing this package registers the score networks (``SCORING``: ccm), the mixers
(``MIXERS``: ccm, ccm_reference, pointmixer, point_transformer), the inter-set
operators (``INTER_SETS``: edges, summary) and the transitions (``DOWN``, ``UP``).
See docs/models.md.
"""

from gmnn.ops import fold_level_weights, masked_softmax  # moved to gmnn.ops; kept importable from here
from gmnn.models import scoring as _scoring  # noqa: F401  (registers score networks)
from gmnn.models import mixers as _mixers  # noqa: F401  (registers mixers)
from gmnn.models import pointmixer_layers as _pointmixer_layers  # noqa: F401  (registers PointMixer's layers)
from gmnn.models.gtnn import PointTransformerMixer
from gmnn.models.frames import ESS, EVSegNet  # frame-based baselines (registers FRAME_ENCODERS)
from gmnn.models.heads import SegmentationHead
from gmnn.models.levels import LevelWeights
from gmnn.models.interset import INTER_SETS, EdgeInterSet
from gmnn.models.mixers import CCMMixer, CCMReferenceMixer, InterSet, IntraSet
from gmnn.models.pointmixer_layers import PointMixerMixer, SymmetricDown, SymmetricUp
from gmnn.models.neighbourhood import Neighbourhood
from gmnn.models.segmentation import SegmentationNet
from gmnn.models.summary import count_parameters, parameter_breakdown, format_breakdown
from gmnn.models.transitions import DOWN, UP
from gmnn.models.unet import UNet
from gmnn.models.variants import (GMNN, GTNN, VARIANT_NODES, PointMixerNet, build_model, build_variant,
                                  check_model_config, stored_config, variant_config)
from gmnn.models.convert import upgrade_stored

VARIANTS = {"gmnn": GMNN, "pointmixer": PointMixerNet, "gtnn": GTNN, "evsegnet": EVSegNet, "ess": ESS}

# what a config or a checkpoint may build (gmnn.models.build_model): the segmentor, the frame
# models, and the variant builders (conf/model/<variant>.yaml names them; checkpoints that name
# gmnn.models.GMNN, written before the variants became configs, go through gmnn.models.convert)
from gmnn.registry import MODELS  # noqa: E402

for _name, _cls in {**VARIANTS, "segmentation_net": SegmentationNet}.items():
    MODELS.register(_name, _cls)

__all__ = [
    "GMNN", "PointMixerNet", "GTNN", "EVSegNet", "ESS", "SegmentationNet", "UNet", "SegmentationHead", "VARIANTS",
    "build_variant", "variant_config", "VARIANT_NODES", "build_model", "check_model_config", "stored_config",
    "upgrade_stored",
    "CCMMixer", "CCMReferenceMixer", "PointMixerMixer", "PointTransformerMixer", "IntraSet", "InterSet",
    "EdgeInterSet", "INTER_SETS", "SymmetricDown", "SymmetricUp",
    "LevelWeights", "fold_level_weights", "masked_softmax", "Neighbourhood", "DOWN", "UP",
    "count_parameters", "parameter_breakdown", "format_breakdown",
]
