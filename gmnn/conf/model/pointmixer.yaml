# PointMixer (Choe et al., ECCV 2022) as its public segmentation code builds it
# (docs/models.md, "PointMixer"): intra-set, inter-set and hierarchical mixing with
# symmetric transitions. About 6.42 M parameters. Every other argument as in
# segmentation_net.yaml (norm batch: PointMixer's BatchNorm for node-wise units and
# per-edge MLPs; mix_norm layer where PointMixer has BatchNorm, see docs/models.md).
defaults:
  - segmentation_net
  - _self_
name: pointmixer
enc_blocks: [1, 2, 3, 5, 2]    # PointMixer's blocks (2, 3, 4, 6, 3), each stage's first being its transition
dec_blocks: [1, 1, 1, 1, 1]    # one block after each decoder transition
mixer: pointmixer
levels: [16]
stage_levels: [[8], [16], [16], [16], [16]]   # PointMixer's nsample: k = 8 at full resolution, 16 below
mixer_args:
  inter: edges                 # PointMixer's inter-set layer (none: its NoInterSetLayer)
down: symmetric                # FPS /4 + each kept node's kNN among the fine nodes, softmax over the set
up: symmetric                  # each coarse node's kNN among the fine nodes, softmax over the inverse set
mid: global                    # PointMixer's first decoder transition: [x; Linear(mean of the graph)]
