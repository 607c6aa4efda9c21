# GMNN: Collaborative Contextual Mixing everywhere (docs/models.md). About 3.83 M parameters.
# CCM (levels 16, 32, 48, 64 with weights 0.1..0.4, then PointMixer's inter-set mixing of
# the per-edge terms through the inverse map) in the encoder and decoder blocks, CCM
# aggregation in transition down (FPS /4), transition up through the inverted down map.
# Every other argument as in segmentation_net.yaml.
defaults:
  - segmentation_net
  - _self_
name: gmnn
enc_blocks: [0, 1, 2, 4, 1]
dec_blocks: [1, 1, 1, 2, 0]
weights: [0.1, 0.2, 0.3, 0.4]
mixer_args:
  score: ccm                   # a SCORING name
  inter: edges                 # inter-set: PointMixer's, the intra-set's per-edge terms through the
                               # inverse map (summary: g4(u) over the inter_k map; none)
  inter_k: null                # edges: the slots whose terms the inter-set takes (null: all, the
                               # paper's reading; 16: the CPU configuration); summary: its map
                               # (null: the smallest level)
  value_pos: true              # values g3(x_j) + D_v(e_i - e_j), a linear position embedding as in
                               # PointMixer's code (false: eq. 6 as printed, g3(x_j) alone; docs/models.md)
down_args:
  value_pos: true              # the same in the transitions down
instance_head:                 # the offsets head (docs/models.md, "Instance heads"); null: none
  name: offsets
  radius: 0.0175               # grouping radius in normalised (x / W, y / H); picked on val, 3 seeds (docs/models.md)
  min_size: 60                 # smaller groups join the nearest bigger one
