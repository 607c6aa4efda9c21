# GTNN-like graph transformer: PyG PointTransformerConv (vector attention) at k = 16,
# FPS + kNN + max-pool down, kNN interpolation (k = 3) up. About 3.97 M parameters
# (close to GMNN for a like-for-like timing; the paper's GTNN has 5.3 M:
# '++model.backbone.enc_blocks=[1,1,1,1,1]' '++model.backbone.dec_blocks=[1,1,1,1,1]' give 5.1 M).
# The variant is a node table, written once in gmnn/models/variants.py (VARIANT_NODES["gtnn"]):
#   backbone: {name: unet, enc_blocks: [1, 1, 2, 2, 1], levels: [16], mixer: {name: point_transformer},
#              down: {name: maxpool}, up: {name: interpolate}}    # interpolate: k = 3
_target_: gmnn.models.GTNN
num_classes: ${oc.select:data.num_classes,16}
in_channels: ${oc.select:data.in_channels,0}
object_head: ${oc.select:point_object_head,null}   # conf/train.yaml's point_object_head (data=synthetic's recipe turns it on)
