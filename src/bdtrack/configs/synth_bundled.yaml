# The first model bundled with the package (bdtrack_synth, no longer shipped: docs/models/bdtrack_synth.md): BDTrack with the
# DeiT-tiny architecture (d 192, 12 blocks, 3 heads; DEEM with n_enf 7, MBRV on), trained from scratch on
# the synthetic UAV train split on a 2-core CPU. Half-size crops (template 64 px, search 128 px) are what
# one CPU session can train; everything else is the paper's recipe scaled to the budget.
#   bdtrack data synth --out SYNTH_TRAIN --split train --sequences 80 --frames 200
#   bdtrack train synth_bundled 'data.datasets=[{name: uav123, root: SYNTH_TRAIN}]' --out RUN
# then five continuation stages (--init-from, overrides of epochs and lr; from stage 3 on also on more
# train sequences of other seeds): the commands are in docs/models/bdtrack_synth.md and
# benchmarks/synth_results.sh.
# The MBRV ablation is the same chain with train.mbrv=false (same seed, same budget).
# The bundled weights predate the exit training below: they were trained with the paper's exit loss, so
# add 'train.exit_loss=paper' 'train.deep_supervision={}' to reproduce them.
name: synth_bundled
model:
  name: bdtrack_synth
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
  max_gap: 100
  template_size: 64
  search_size: 128
  num_workers: 1
train:
  epochs: 16
  batch_size: 16
  lr: 4.0e-4
  backbone_lr_mult: 1.0
  weight_decay: 1.0e-4
  lr_drop_epoch: 13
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
  threads: 1
  checkpoint_every_epochs: 1
  checkpoint_every_steps: 25
  keep_last: 3
  keep_every_epochs: 4
  log_every_steps: 10
