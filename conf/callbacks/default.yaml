model_checkpoint:             # the best validation score so far
  _target_: pytorch_lightning.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "best-{step}"
  monitor: ${stage.monitor}
  mode: max
  save_top_k: 1
  save_last: false
last_checkpoint:              # last.ckpt every N steps, at max_steps, at each epoch end, on SIGTERM/SIGINT (atomic)
  _target_: kornia_sobelnet.training.callbacks.LastCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  every_n_train_steps: 50
export_weights:               # sobelnet.pth / desnet.pth (best) and *_last.pth, loadable with from_pretrained
  _target_: kornia_sobelnet.training.callbacks.ExportWeights
  dirpath: ${paths.output_dir}
  filename: ${stage.export}
  monitor: ${stage.monitor}
  mode: max
  every_n_train_steps: 0      # > 0: also <stem>_step<N>.pth snapshots, to choose on the validation benchmark
step_seed:                    # every training step's own draws depend on (seed, step): a resume continues the run
  _target_: kornia_sobelnet.training.callbacks.StepSeed
  seed: ${seed}
