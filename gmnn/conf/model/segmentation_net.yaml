# The generic per-event segmentation network (gmnn/models/segmentation.py): input
# features + U-Net of mixers + head, built from registered parts. Every argument and its
# default is here, once; a variant (gmnn, pointmixer, gtnn) is a config that starts from
# this one (`defaults: [segmentation_net]`) and sets what makes it that variant.
# Every key is a primitive: the checkpoint stores them and rebuilds the model from them.
_target_: gmnn.models.SegmentationNet
name: segmentation_net         # the variant's name (reports, checkpoint checks)
num_classes: ${oc.select:data.num_classes,16}
in_channels: ${oc.select:data.in_channels,0}   # 0: the normalised (x, y, t) are the only features
widths: [32, 64, 128, 256, 512]
enc_blocks: [0, 1, 1, 1, 1]    # encoder: MLP + 4 x (transition down + blocks)
dec_blocks: [1, 1, 1, 1, 0]    # decoder: MLP + 4 x (transition up + blocks)
mixer: ccm                     # a MIXERS name (ccm, ccm_reference, pointmixer, point_transformer, a plugin's)
mixer_args: {}                 # the mixer's arguments (e.g. score, inter, inter_k of ccm)
stage_levels: null             # null: levels at every resolution (or one level list per resolution)
levels: [16, 32, 48, 64]       # kNN levels: prefixes of one sorted query at the largest k
weights: null                  # null: proportional to k
learnable_weights: false
share_planes: 8                # one score per group of 8 channels (heads = C / 8)
down: mix                      # a DOWN name: mix (FPS + kNN rows of the fine map + CCM aggregation), symmetric, maxpool
down_args: {}                  # levels / weights here would fix the down transitions' own
up: reuse                      # an UP name: reuse (the matching down map, inverted, no new kNN), symmetric, interpolate
up_args: {}                    # levels / weights here: the up prior's own
mid: mlp                       # the MLP between encoder and decoder (global: PointMixer's)
ratio: 0.25
sampler: fps                   # or a SAMPLERS name (random, voxel, ...)
sampler_backend: auto
knn_backend: auto
norm: batch                    # node-wise units: batch | layer | none (or one per resolution)
mix_norm: layer                # after aggregation (set-level features): LayerNorm, see docs/models.md
head_hidden: null
head_dropout: 0.0
# class-agnostic instance head on the backbone (gmnn/models/instance_heads.py, docs/models.md):
# null (none: instance ids come from connected components of the predicted object events), or
# {name: offsets, radius: 0.0175, min_size: 60} (gmnn.yaml's) | {name: embedding, dim: 4, radius: 1.0, ...}
instance_head: null
