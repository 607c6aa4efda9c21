# Config of `python evaluate.py` / `python -m gmnn evaluate` (see docs/evaluation.md).
#   python evaluate.py ckpt=outputs/2025-01-01/12-00-00/checkpoints/last.ckpt
#   python evaluate.py ckpt=[a.ckpt,b.ckpt,c.ckpt] out_dir=reports/compare
#   python evaluate.py ckpt=multirun/2025-01-01/12-00-00          # every run of a sweep
#   python evaluate.py ckpt=x.ckpt data=esd data.root=/path/to/ESD
# Without data=..., each checkpoint's own data config is used (data_root= moves its root).
defaults:
  - gmnn_eval           # the keys, types and defaults: gmnn.config.sections.EvalConfig
  - _self_
  - data: null


hydra:
  run:
    dir: outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}-${run_id:}
  job:
    chdir: false
