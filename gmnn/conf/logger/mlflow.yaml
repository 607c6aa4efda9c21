# mlflow-skinny comes with the loggers extra; runs go to a local file store ./mlruns unless
# tracking_uri (or MLFLOW_TRACKING_URI) names a server or database (gmnn.training.train.allow_mlflow_file_store)
mlflow:
  _target_: lightning.pytorch.loggers.MLFlowLogger
  experiment_name: gmnn
  tracking_uri: ${oc.env:MLFLOW_TRACKING_URI,file:./mlruns}
