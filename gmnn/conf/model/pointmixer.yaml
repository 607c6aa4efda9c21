# PointMixer (Choe et al., ECCV 2022) as its public segmentation code builds it
# (docs/models.md, "PointMixer"): intra-set, inter-set and hierarchical mixing with
# symmetric transitions. About 6.42 M parameters.
_target_: gmnn.models.PointMixerNet
num_classes: ${oc.select:data.num_classes,16}
in_channels: ${oc.select:data.in_channels,0}
widths: [32, 64, 128, 256, 512]
enc_blocks: [1, 2, 3, 5, 2]    # PointMixer's blocks (2, 3, 4, 6, 3), each stage's first being its transition
dec_blocks: [1, 1, 1, 1, 1]    # one block after each decoder transition
mixer: pointmixer
levels: [16]
stage_levels: [[8], [16], [16], [16], [16]]   # PointMixer's nsample: k = 8 at full resolution, 16 below
share_planes: 8
mixer_args:
  inter: edges                 # PointMixer's inter-set layer (none: its NoInterSetLayer)
down: symmetric                # FPS /4 + each kept node's kNN among the fine nodes, softmax over the set
down_args: {}
up: symmetric                  # each coarse node's kNN among the fine nodes, softmax over the inverse set
up_args: {}
mid: global                    # PointMixer's first decoder transition: [x; Linear(mean of the graph)]
ratio: 0.25
sampler: fps
norm: batch                    # node-wise units and per-edge MLPs (PointMixer: BatchNorm)
mix_norm: layer                # after aggregation (PointMixer: BatchNorm; see docs/models.md, Normalisation)
plugins: []
