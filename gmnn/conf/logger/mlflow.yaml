# mlflow-skinny comes with the loggers extra; runs go to a local file store ./mlruns unless
# tracking_uri (or MLFLOW_TRACKING_URI) names a server or database (gmnn.training.train.allow_mlflow_file_store);
# its settings: gmnn.config.sections.MLFlowLoggerConfig
mlflow: {}
