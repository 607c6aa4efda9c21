# GTNN-like graph transformer: PyG PointTransformerConv (vector attention) at k = 16,
# FPS + kNN + max-pool down, kNN interpolation (k = 3) up. About 3.97 M parameters
# (close to GMNN for a like-for-like timing; the paper's GTNN has 5.3 M:
# enc_blocks [1, 1, 1, 1, 1] and dec_blocks [1, 1, 1, 1, 1] give 5.1 M).
# Every other argument as in segmentation_net.yaml.
defaults:
  - segmentation_net
  - _self_
name: gtnn
enc_blocks: [1, 1, 2, 2, 1]
mixer: point_transformer
levels: [16]
down: maxpool
up: interpolate
up_args:
  k: 3
