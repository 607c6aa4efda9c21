# Config of `python predict.py` (docs/predict.md):
#   python predict.py ckpt=outputs/.../checkpoints/last.ckpt input=recording.h5
#   python predict.py ckpt=... input=folder/ output=preds/ format=csv overwrite=true
#   python predict.py ckpt=... input=rec.h5 device=cuda stride_ms=50 plots=true
ckpt: ???               # checkpoint written by train.py
input: ???              # a recording of any format read_events knows, an ESD condition folder, or a folder of recordings
output: null            # null: <input stem>.pred.<format> beside the input (a folder input: <folder>_pred/)
format: null            # h5 | csv | npz; null: from output's suffix, else h5
overwrite: false        # replace an existing output
device: cpu             # cpu | cuda | cuda:N | auto
window_ms: null         # T; null: the checkpoint's data config
stride_ms: null         # null: the checkpoint's (default T); < T gives overlapping windows
n_max: null             # graph nodes per window; null: the checkpoint's
subsample: null         # which n_max events of a fuller window: recent | uniform; null: the checkpoint's
batch_size: 8           # windows per forward pass
rule: latest            # which window labels an event: latest | mean (docs/predict.md)
chunk_size: 250000      # events read per HDF5 slice (bounded memory); 0: read whole
probs: false            # also write the class probabilities of every event
rescale: false          # accept a recording from another sensor size (normalise by its own size)
sensor_size: null       # [W, H] for files that do not say (default 346 x 260)
progress: true          # tqdm bar with events per second
threads: null           # torch CPU threads; null: torch's default (all cores). On a busy CPU, 1 is steadier
plugins: []             # modules to import first (a checkpoint's own plugin list is never imported unasked)
plots: false            # also draw window_<k>.png, window_<k>_3d.html and stream.gif
plots_dir: null         # null: <output stem>_plots/ beside the output
plot_window: null       # window to draw; null: the middle one
plot_max_points: 50000  # events in the 3-D view / the animation at most
plot_frames: 40         # frames of the animation

defaults:
  - _self_
  - override hydra/job_logging: stdout

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
