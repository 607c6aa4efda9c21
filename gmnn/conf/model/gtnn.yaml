# GTNN-like graph transformer: PyG PointTransformerConv (vector attention) at k = 16,
# FPS + kNN + max-pool down, kNN interpolation (k = 3) up. About 3.97 M parameters
# (close to GMNN for a like-for-like timing; the paper's GTNN has 5.3 M:
# enc_blocks [1, 1, 1, 1, 1] and dec_blocks [1, 1, 1, 1, 1] give 5.1 M).
_target_: gmnn.models.GTNN
num_classes: ${oc.select:data.num_classes,16}
in_channels: ${oc.select:data.in_channels,0}
widths: [32, 64, 128, 256, 512]
enc_blocks: [1, 1, 2, 2, 1]
dec_blocks: [1, 1, 1, 1, 0]
mixer: point_transformer
levels: [16]
share_planes: 8
down: maxpool
up: interpolate
up_args:
  k: 3
ratio: 0.25
sampler: fps
norm: batch                    # node-wise units: batch | layer | none (or one per resolution)
mix_norm: layer                # after aggregation (set-level features): LayerNorm, see docs/models.md
plugins: []
