# tensorboard comes with the loggers extra (scripts/setup.sh installs it); with CSV: logger=[csv,tensorboard]
# its settings: gmnn.config.sections.TensorBoardLoggerConfig
tensorboard: {}
