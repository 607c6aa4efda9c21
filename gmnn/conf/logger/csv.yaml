# CSV metrics in <output_dir>/csv/version_*/metrics.csv (no extra package needed);
# its settings: gmnn.config.sections.CSVLoggerConfig
csv: {}
