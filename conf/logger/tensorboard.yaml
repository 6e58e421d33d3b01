# needs `pip install tensorboard`
defaults:
  - csv
  - _self_
tensorboard:
  _target_: pytorch_lightning.loggers.TensorBoardLogger
  save_dir: ${paths.output_dir}
  name: tb
  version: null
