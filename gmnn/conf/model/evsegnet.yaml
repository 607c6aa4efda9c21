# EV-SegNet-like frame baseline (docs/models.md, "Frame-based baselines"): the 6-channel
# event image of each window + an Xception-style encoder-decoder CNN; each event takes
# the class of its pixel. Default: small enough for CPU training (see the docs for the
# count); the paper-size (~22 M) settings are in the docs.
_target_: gmnn.models.EVSegNet
num_classes: ${oc.select:data.num_classes,16}
in_channels: ${oc.select:data.in_channels,0}   # ignored: the frame uses pix, t and polarity p
width: 346                   # sensor size (pixels)
height: 260
downsample: 1                # 2: frames at half resolution (4x fewer cells; faster on CPU)
encoder: evsegnet6           # a FRAME_ENCODERS name
encoder_args: {log_counts: true}
widths: [16, 32, 64, 128]    # stem, then one encoder stage per further width (/2 each)
blocks: [1, 1, 2]            # residual blocks per stage (the first is strided)
entry_convs: 2               # separable convs in a strided / decoder block
middle_convs: 3              # separable convs in the other blocks (Xception middle flow)
dropout: 0.0
