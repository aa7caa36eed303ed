# BDTrack-DeiT with OSTrack-CE's candidate elimination (a departure: the paper has none): in blocks 4, 7
# and 10 the 30 % of the running search tokens that the template centre attends to least are dropped
# (256 -> 180 -> 126 -> 89), 2.20 instead of 2.85 GMACs at full depth. Otherwise the paper's recipe. One GPU:
#   bdtrack train bdtrack_deit_tiny_ce --pretrained deit_tiny_patch16_224.pth --out runs/bdtrack_deit_tiny_ce
# Data roots: $BDTRACK_DATA/<dataset folder>, or data.datasets with explicit roots.
name: bdtrack_deit_tiny_ce
model:
  name: bdtrack_deit_tiny_ce
  backbone: deit_tiny
  embed_dim: 192
  depth: 12
  num_heads: 3
  template_size: 128
  search_size: 256
  pos_embed_init: zero
  deem: true
  n_enf: 7            # [choice] blocks before the first exit gate
  exit_eps: 0.05
  exit_lambda: 1.0    # [choice] λ
  ce_blocks: [4, 7, 10]  # OSTrack-CE's blocks (1-based)
  ce_keep_ratio: 0.7
data:
  datasets:           # 1:1:1:1
    - {name: lasot, split: train}
    - {name: got10k, split: vottrain}
    - {name: coco, split: train2017}
    - {name: trackingnet, split: TRAIN_0-11}
  samples_per_epoch: 60000
  max_gap: 200
  template_size: 128
  search_size: 256
  search_center_jitter: 3.0
  search_scale_jitter: 0.25
  num_workers: 8
train:
  epochs: 300
  batch_size: 32
  lr: 4.0e-4
  backbone_lr_mult: 0.1
  weight_decay: 1.0e-4
  lr_drop_epoch: 240
  grad_clip: 0.1
  mbrv: true
  br_weight: 1.0e-4   # ρ
  spar_weight: 1.0e+3 # γ
  spar_target: 0.4    # [choice] τ
  # Exit training (docs/method.md, "Training the exit gates"): every depth 7..12 trained (deep
  # supervision), the gates on a per-sample target (is the IoU here within exit_delta of full depth?),
  # L_br at every supervised depth. The paper's recipe: exit_loss: paper, deep_supervision: {}.
  deep_supervision: {7: 1.0, 8: 1.0, 9: 1.0, 10: 1.0, 11: 1.0, 12: 1.0}
  exit_loss: oracle
  exit_delta: 0.05
  br_depths: every
  amp: none
  seed: 3407
  checkpoint_every_epochs: 1
  checkpoint_every_steps: 500
  keep_last: 3
  keep_every_epochs: 40
