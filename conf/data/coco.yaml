# The paper's training set: COCO-2017 train images whose sides are both >= 480 px (plus TUM frames if you have them).
# python train.py stage=detector data=coco data.root=/data/coco/train2017 trainer=gpu
defaults:
  - samples
  - _self_
root: null                    # required: data.root=/path/to/photos
require_root: true
min_size: 480
crop: [480, 480]
val_fraction: 0.03
val_pairs: 256
train_length: null
batch_size: 8
num_workers: 8
