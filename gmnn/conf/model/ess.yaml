# ESS-like frame baseline (docs/models.md, "Frame-based baselines"): a voxel grid of the
# window + an E2VID-style recurrent encoder (ConvLSTM per level) run over the bins in
# time order, and a decoder to per-pixel classes; each event takes its pixel's class.
# ESS's unsupervised domain adaptation is out of scope. Small CPU default; paper-size
# (~17 M) settings are in the docs.
_target_: gmnn.models.ESS
num_classes: ${oc.select:data.num_classes,16}
in_channels: ${oc.select:data.in_channels,0}   # ignored: the voxel grid uses t and polarity p
width: 346
height: 260
downsample: 1                # 2: frames at half resolution
encoder: voxel
encoder_args: {bins: 5, normalize: true}   # bilinear in time, signed by polarity
base: 8                      # widths base * (1, 2, 4, 8)
levels: 3                    # strided conv + ConvLSTM levels
res_blocks: 2
bins_per_step: 1             # bins fed per recurrent step
norm: batch                  # batch | none
dropout: 0.0
