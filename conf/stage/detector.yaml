# @package _global_
# Stage 1: SobelNet with the Gaussian loss (paper Sec. III.C, IV.B).
defaults:
  - /model: detector
  - /callbacks: default

stage:
  name: detector
  monitor: val/rep
  export: sobelnet.pth
