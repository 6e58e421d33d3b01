# python train.py stage=detector | stage=descriptor  [data.root=/path/to/photos] [trainer=gpu|ddp] [key=value ...]
defaults:
  - data: samples
  - trainer: cpu
  - logger: csv
  - stage: detector           # after data: a stage may adjust the data (the descriptor stage drops rotation)
  - _self_

seed: 0
name: default                 # run name: outputs go to runs/<stage>/<name>
ckpt_path: auto               # auto: resume runs/<stage>/<name>/checkpoints/last.ckpt if present; last; null; PATH
arch: paper                   # named architecture of both networks: paper | fast | lite (docs/training.md)
teacher_weights: null         # detector stage: SobelNet to distil from (sobelnet = the packaged paper network),
                              # or a peer's keypoint score map: aliked-n16 | aliked-t16 (docs/training.md)
detector_weights: null        # descriptor stage: SobelNet weights (default: the packaged ones of ${arch})

paths:
  output_dir: runs/${stage.name}/${name}

hydra:
  run:
    dir: ${paths.output_dir}
  sweep:
    dir: multirun/${stage.name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
