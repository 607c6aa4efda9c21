# The generic per-event segmentor (gmnn/models/segmentation.py): a backbone, a semantic head,
# an optional instance head and the losses, each a node {name: <registered name>, ...its
# arguments} (docs/overview.md, "Building a part"). Every value not set is its part's
# signature default: backbone {name: unet} (widths [32, 64, 128, 256, 512], levels
# [16, 32, 48, 64], mixer {name: ccm}, down {name: mix}, up {name: reuse}), head {name: linear},
# no instance head. The variants (gmnn, pointmixer, gtnn) are node tables over these defaults
# (gmnn/models/variants.py). A checkpoint stores the whole node config and rebuilds the model from it.
_target_: gmnn.models.SegmentationNet
name: segmentation_net         # the variant's name (reports, checkpoint checks)
num_classes: ${oc.select:data.num_classes,16}
in_channels: ${oc.select:data.in_channels,0}   # 0: the normalised (x, y, t) are the only features
object_head: ${oc.select:point_object_head,null}   # conf/train.yaml's point_object_head (data=synthetic's recipe turns it on)
backbone:
  name: unet                   # a BACKBONES name
head:
  name: linear                 # a HEADS name: Linear-norm-ReLU, dropout, Linear (hidden, dropout)
instance_head: null            # an INSTANCE_HEADS node ({name: offsets, radius: 0.0175, min_size: 60} | {name: embedding, dim: 4, ...})
