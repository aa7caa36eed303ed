#!/usr/bin/env bash
# The real-video issue's two roads to real-image features, and the from-scratch DeiT, trained on one budget:
# the same data (stage 5's mixture of the hybrid chain: 240 synthetic sequences and the still pairs), the same
# 128/256 crops, the same 6,400 pairs (4 epochs of 1,600; the learning rate ×0.1 for the last), the same
# seed, one thread each.
#   hybrid:         the EfficientNet-Lite0 stem (ImageNet, frozen) under DeiT-tiny-width blocks from scratch
#   deit_distilled: DeiT-tiny from the distilled student (bdtrack distill: road 2), backbone at 0.1 × lr
#   deit_scratch:   DeiT-tiny from random weights (what the first bundled model was)
# Usage: benchmarks/roads.sh WORK_DIR ROAD...   (WORK_DIR as benchmarks/lite0_results.sh's, with
# runs/distill_s1/deit_tiny_lite0.pth from: bdtrack distill --photos WORK/stills_real/images
# --objects WORK/real_objects --out WORK/runs/distill_s1 --steps 5000 --threads 1 --seed 0)
# A rerun resumes a road's run. Status and results: docs/training.md, "Two roads, one budget".
set -euo pipefail
work=${1:?usage: $0 WORK_DIR ROAD...}
shift
bd=${BDTRACK:-bdtrack}
export OMP_NUM_THREADS=1
data="data.datasets=[{name: uav123, root: $work/synth_train_1000}, {name: uav123, root: $work/synth_train_1001}, {name: uav123, root: $work/synth_train_real1010, weight: 2.0}, {name: coco, root: $work/stills_real, split: train2017, weight: 3.0}]"
common=(model.template_size=128 model.search_size=256 data.template_size=128 data.search_size=256 "$data"
  data.border_prob=0.5 train.epochs=4 train.lr=4e-4 train.lr_drop_epoch=3 train.keep_every_epochs=1
  train.checkpoint_every_steps=10 train.progress=false)
deit=(model.backbone=deit_tiny model.stem=patch)
for road in "$@"; do
  run=$work/runs/road_$road
  start=()
  [ -d "$run/checkpoints" ] && start=(--resume auto)
  case $road in
  hybrid) $bd train configs/synth_lite0.yaml "${common[@]}" --out "$run" "${start[@]}" ;;
  deit_scratch) $bd train configs/synth_lite0.yaml "${common[@]}" "${deit[@]}" --out "$run" "${start[@]}" ;;
  deit_distilled)
    $bd train configs/synth_lite0.yaml "${common[@]}" "${deit[@]}" model.pos_embed_init=interpolate \
      train.backbone_lr_mult=0.1 --pretrained "$work/runs/distill_s1/deit_tiny_lite0.pth" --out "$run" "${start[@]}"
    ;;
  *) echo "unknown road $road (hybrid, deit_distilled, deit_scratch)" >&2; exit 2 ;;
  esac
done
