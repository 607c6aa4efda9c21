# PointMixer (Choe et al., ECCV 2022) as its public segmentation code builds it
# (docs/models.md, "PointMixer"): intra-set, inter-set and hierarchical mixing with
# symmetric transitions. About 6.42 M parameters.
# The variant is a node table, written once in gmnn/models/variants.py (VARIANT_NODES["pointmixer"]):
#   backbone: {name: unet, enc_blocks: [1, 2, 3, 5, 2], dec_blocks: [1, 1, 1, 1, 1], levels: [16],
#              stage_levels: [[8], [16], [16], [16], [16]],   # PointMixer's nsample: k = 8 at full resolution
#              mixer: {name: pointmixer},                     # inter: edges (none: its NoInterSetLayer)
#              down: {name: symmetric}, up: {name: symmetric},
#              mid: global}                                   # [x; Linear(mean of the graph)]
# norm batch (PointMixer's BatchNorm for node-wise units and per-edge MLPs), mix_norm layer where
# PointMixer has BatchNorm (docs/models.md). Override node by node: ++model.backbone.mixer.inter=none
_target_: gmnn.models.PointMixerNet
num_classes: ${oc.select:data.num_classes,16}
in_channels: ${oc.select:data.in_channels,0}
object_head: ${oc.select:point_object_head,null}   # conf/train.yaml's point_object_head (data=synthetic's recipe turns it on)
