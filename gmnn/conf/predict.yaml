# Config of `python predict.py` (docs/predict.md):
#   python predict.py ckpt=outputs/.../checkpoints/last.ckpt input=recording.h5
#   python predict.py ckpt=... input=folder/ output=preds/ format=csv overwrite=true
#   python predict.py ckpt=... input=rec.h5 device=cuda stride_ms=50 plots=true
defaults:
  - gmnn_predict        # the 24 keys, their types and defaults: gmnn.config.predict.PredictConfig
  - _self_
  - override hydra/job_logging: stdout

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
