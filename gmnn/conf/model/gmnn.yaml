# GMNN: Collaborative Contextual Mixing everywhere (docs/models.md). About 3.83 M parameters.
# CCM (levels 16, 32, 48, 64 with weights 0.1..0.4, then PointMixer's inter-set mixing of
# the per-edge terms through the inverse map) in the encoder and decoder blocks, CCM
# aggregation in transition down (FPS /4), transition up through the inverted down map,
# the offsets instance head.
# The variant is a node table, written once in gmnn/models/variants.py (VARIANT_NODES["gmnn"]):
#   model:
#     name: gmnn
#     backbone: {name: unet, enc_blocks: [0, 1, 2, 4, 1], dec_blocks: [1, 1, 1, 2, 0],
#                weights: [0.1, 0.2, 0.3, 0.4], mixer: {name: ccm, value_pos: true},
#                down: {name: mix, value_pos: true}}     # every other value: the signatures'
#     head: {name: linear}
#     instance_head: {name: offsets}                      # radius 0.0175, min_size 60
# Keys set here or on the command line are merged into it node by node (docs/overview.md), e.g.
#   python train.py ++model.backbone.mixer.inter_k=16 '++model.backbone.widths=[16,32,64,128,256]'
# The losses (model.loss, model.instance_loss) are set in conf/train.yaml.
_target_: gmnn.models.GMNN
num_classes: ${oc.select:data.num_classes,16}
in_channels: ${oc.select:data.in_channels,0}   # 0: the normalised (x, y, t) are the only features
object_head: ${oc.select:point_object_head,null}   # conf/train.yaml's point_object_head (data=synthetic's recipe turns it on)
