# Lightning callbacks of a run (docs/training.md): best (by val/miou) and last, whose
# settings are gmnn.config.sections.CallbacksConfig's defaults. Drop one with
# callbacks.best=null; add one of your own with +callbacks.<name>={_target_:...};
# callbacks=early_stopping adds early stopping. A ModelCheckpoint with dirpath null writes
# into <output_dir>/checkpoints.
{}
