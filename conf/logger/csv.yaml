csv:
  _target_: pytorch_lightning.loggers.CSVLogger
  save_dir: ${paths.output_dir}
  name: logs
  version: null              # logs/version_N/: a resumed run adds a version, never overwrites the last
