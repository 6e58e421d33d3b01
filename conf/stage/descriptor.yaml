# @package _global_
# Stage 2: DesNet with circle loss on keypoint candidates, SobelNet frozen (paper Sec. III.D, IV.C).
defaults:
  - /model: descriptor
  - /callbacks: default

stage:
  name: descriptor
  monitor: val/mma3
  export: desnet.pth

data:
  transform:
    rotation: 0.0             # the paper trains DesNet without rotation; set 90 for rotation-robust descriptors (Fig. 5)
