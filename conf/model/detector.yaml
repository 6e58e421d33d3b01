_target_: kornia_sobelnet.training.modules.DetectorModule
_convert_: all               # plain dicts in the checkpoint, so it reloads with torch.load(weights_only=True)
net:
  _target_: kornia_sobelnet.SobelNet
  config: ${arch}             # paper: 5x5, 8 channels, 1.889 GMACs at 640x480; fast: 3x3, 4 channels, 2 convs;
                              # lite: 2 levels on 2x2 cells, 8 channels, 0.138 GMACs
teacher:                      # distillation (not in the paper): a trained SobelNet, e.g. teacher_weights=sobelnet
  _target_: kornia_sobelnet.training.utils.load_teacher
  path: ${teacher_weights}
gaussian_weight: 1.0          # the paper's Gaussian loss (eq. 10)
distill_weight: 1.0           # score_distillation_loss, only when teacher_weights is set
localisation_weight: 0.0      # localisation_loss (not in the paper): sub-pixel agreement of the peaks across the pair
localisation:
  num_features: 256           # peaks per view
  nms_size: 5
  radius: 2.0                 # px: a peak of view 1 this close to a mapped peak of view 0 is its partner
  border: 8
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 3.0e-3
scheduler: null
loss:
  radii: [4, 6, 8]            # eq. (10)
  alpha: 0.1                  # eq. (3) Sobel-edge mask threshold (relative to the max)
  sigma_ratio: 0.5            # Gaussian sigma = sigma_ratio * r (not given in the paper)
  padding: reflect            # window sums at the border: reflect | zeros
  detach_weights: true        # eq. (6) weights carry no gradient
  nms_size: null              # corner-map NMS window; null = 2r+1
  mask_before_nms: true       # NMS on the edge-masked Gaussian score (false: eq. 4's literal order, collapses)
  floor: 1.0e-3               # added to the scores inside the loss (0 = paper; 0 lets the map collapse)
  uniform_weight: 0.5         # share of equal weights mixed into eq. (6) (0 = paper)
val:
  num_features: 300
  nms_size: 5
  score_ratio: 0.0
  threshold: 3.0              # px, repeatability
  border: 8
