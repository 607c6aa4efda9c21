# CSV metrics in <output_dir>/csv/version_*/metrics.csv (no extra package needed)
csv:
  _target_: lightning.pytorch.loggers.CSVLogger
  save_dir: ${output_dir}
  name: csv
