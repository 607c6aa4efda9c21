# tensorboard comes with the loggers extra (scripts/setup.sh installs it); with CSV: logger=[csv,tensorboard]
tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  save_dir: ${output_dir}
  name: tensorboard
  default_hp_metric: false
