# A model that trains on a laptop-class CPU in minutes to hours: the DeiT-tiny architecture (d 192,
# 12 blocks, 3 heads, DEEM and MBRV on) at half the crop sides (template 64 px → 16 tokens, search
# 128 px → 64 tokens, 8×8 score map), fewer pairs per epoch, bf16 autocast, from scratch (no ImageNet
# weights exist on this machine, so the backbone trains at the full learning rate: backbone_lr_mult 1).
# Data: a UAV123-layout tree (e.g. the synthetic train split), root = $BDTRACK_DATA/UAV123 or
#   bdtrack train cpu_small 'data.datasets=[{name: uav123, root: /path/to/synth_train}]' --out runs/cpu_small
name: cpu_small
model:
  name: cpu_small
  backbone: deit_tiny
  embed_dim: 192
  depth: 12
  num_heads: 3
  template_size: 64
  search_size: 128
  deem: true
  n_enf: 7
  exit_lambda: 1.0
data:
  datasets:
    - {name: uav123, split: UAV123}
  samples_per_epoch: 1600
  template_size: 64
  search_size: 128
  num_workers: 1
train:
  epochs: 30
  batch_size: 16
  lr: 4.0e-4
  backbone_lr_mult: 1.0
  weight_decay: 1.0e-4
  lr_drop_epoch: 24
  grad_clip: 0.1
  mbrv: true
  br_weight: 1.0e-4
  spar_weight: 1.0e+3
  spar_target: 0.4
  # Exit training (docs/method.md, "Training the exit gates"): every depth 7..12 trained (deep
  # supervision), the gates on a per-sample target (is the IoU here within exit_delta of full depth?),
  # L_br at every supervised depth. The paper's recipe: exit_loss: paper, deep_supervision: {}. On a
  # tight CPU budget fewer heads, e.g. {7: 1.0, 9: 1.0, 12: 1.0}: gates at depths without a head learn "go on".
  deep_supervision: {7: 1.0, 8: 1.0, 9: 1.0, 10: 1.0, 11: 1.0, 12: 1.0}
  exit_loss: oracle
  exit_delta: 0.05
  br_depths: every
  amp: bf16
  device: cpu
  checkpoint_every_epochs: 1
  checkpoint_every_steps: 25
  keep_last: 3
  keep_every_epochs: 10
  log_every_steps: 10
