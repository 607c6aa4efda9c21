# Lightning callbacks of a run: name -> {_target_: ..., ...} (docs/training.md). Add one with
# +callbacks.<name>={_target_:...}, drop one with ~callbacks.<name>; callbacks=early_stopping
# adds early stopping. A ModelCheckpoint with dirpath null writes into <output_dir>/checkpoints.
best:                      # the best epoch by the monitored metric (evaluation scores this one)
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: null
  filename: best-{epoch:03d}
  monitor: val/miou
  mode: max
  save_top_k: 1
  save_last: false
  auto_insert_metric_name: false
last:                      # the latest epoch, always (Lightning's save_last only follows top-k saves)
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: null
  filename: last
  monitor: null
  save_top_k: 1
  save_last: false
  enable_version_counter: false
