# @package _global_
# MLflow tracking, opt-in: clo ... +tracking=mlflow (pip install -e '.[tracking]'). After each job,
# a Hydra callback logs the finished run directory as an MLflow run: the composed config (params and
# config.json), Train and Validation success per generation, Test success, LLM usage, the selected
# policy and the videos. Default store: file:<sweep or run dir>/mlruns (mlflow ui --backend-store-uri it);
# hydra.callbacks.mlflow.tracking_uri=... names another (a server, a database).
hydra:
  callbacks:
    mlflow:
      _target_: clo.tracking.mlflow_callback.MlflowCallback
      tracking_uri: null
      experiment: null   # default: the run's experiment (smoke, table1_source, ...)
