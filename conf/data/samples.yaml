# The photos shipped in the package: a quick run that works on a fresh install.
# Train on your own photos with data.root=/path/to/folder (searched recursively), e.g. data=coco data.root=...
_target_: kornia_sobelnet.data.datamodule.PairDataModule
root: null                    # null = kornia_sobelnet/assets
crop: [240, 320]
min_size: 0
val_fraction: 0.2             # held out by a hash of each path / video sequence (data/split.py)
val_pairs: 8
train_length: 32              # pairs per epoch (photos are repeated)
batch_size: 4
num_workers: 0
seed: ${seed}                  # validation pairs and the training stream (the split never depends on it)
held_out: null                # a held_out.txt (bench make-val writes one): training refuses files listed there
output_dir: ${paths.output_dir}   # train_files.txt: the files this run trains on
transform:
  perspective: 0.15           # corners move up to +-15% of width/height
  rotation: 90.0              # degrees, [-90, 90]
  scale: [0.85, 1.15]
  brightness: 0.2
  contrast: [0.7, 1.3]
  hue: 0.1
  gamma: 1.0                  # gamma in [1/g, g]; 1 = off
  blur: 0.0                   # Gaussian blur sigma up to this (px); 0 = off
  noise: 0.0                  # Gaussian noise sigma up to this; 0 = off
