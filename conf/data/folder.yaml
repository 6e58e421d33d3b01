# Any folder of photos: python train.py data=folder data.root=/path/to/photos
defaults:
  - samples
  - _self_
root: null                    # required: data.root=/path/to/photos
require_root: true
min_size: 240
val_fraction: 0.05
val_pairs: 64
train_length: null            # one pair per photo per epoch
num_workers: 2
