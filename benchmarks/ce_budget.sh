#!/usr/bin/env bash
# Candidate elimination against the same budget without it (issue #17): the hybrid network (ImageNet
# EfficientNet-Lite0 stem, frozen, under 12 DeiT-tiny-width blocks from scratch; configs/synth_lite0.yaml)
# at 128/256 px trained twice from the same initial weights, data, seed and budget, once as it is and once
# with OSTrack-CE's elimination in blocks 4, 7 and 10 (keep ratio 0.7, no ramp of the ratio), then both
# scored on the first 20 sequences of the synthetic test split, one pass at full depth.
# Usage: benchmarks/ce_budget.sh WORK_DIR STEP [ARM...]   steps: data, train ARM..., eval ARM...
#   arms: plain, ce. Each train arm runs at one thread: run the two arms as two processes side by side.
# A rerun resumes a run (its checkpoints) and skips data that is there. Results: docs/results.md.
set -euo pipefail
work=${1:?usage: $0 WORK_DIR data|train|eval [ARM...]}
step=${2:?usage: $0 WORK_DIR data|train|eval [ARM...]}
shift 2
bd=${BDTRACK:-bdtrack}
export OMP_NUM_THREADS=1
train_root=$work/synth_train_1000 # 80 train sequences (seed 1000), 200 frames each
test_root=$work/synth_test20      # the first 20 sequences of the synthetic test split (seed 2000)
# The budget: 4 epochs of 1,600 pairs, 4e-4, x0.1 for the last; fp32 (train.amp=none), which every CPU runs
# at speed (bf16 autocast is emulated on a CPU without bf16 units).
common=(model.template_size=128 model.search_size=256 data.template_size=128 data.search_size=256
  "data.datasets=[{name: uav123, root: $train_root}]" train.epochs=4 train.lr=4e-4 train.lr_drop_epoch=3
  train.amp=none train.keep_every_epochs=1 train.checkpoint_every_steps=10 train.progress=false)
arm_overrides() {
  case $1 in
  plain) ;;
  ce) echo "model.ce_blocks=[4,7,10] model.ce_keep_ratio=0.7" ;;
  *) echo "unknown arm $1 (plain, ce)" >&2; exit 2 ;;
  esac
}
case $step in
data)
  [ -f "$train_root/.done" ] || {
    $bd data synth --out "$train_root" --split train --seed 1000 --sequences 80 --frames 200 --workers 1 --no-progress
    touch "$train_root/.done"
  }
  [ -f "$test_root/.done" ] || {
    $bd data synth --out "$test_root" --split test --seed 2000 --sequences 20 --frames 200 --workers 1 --no-progress
    touch "$test_root/.done"
  }
  ;;
train)
  for arm in "$@"; do
    run=$work/runs/ce_budget_$arm
    start=()
    [ -d "$run/checkpoints" ] && start=(--resume auto)
    # shellcheck disable=SC2046 # the arm's overrides are separate words
    $bd train configs/synth_lite0.yaml "${common[@]}" $(arm_overrides "$arm") --out "$run" "${start[@]}"
  done
  ;;
eval)
  for arm in "$@"; do
    run=$work/runs/ce_budget_$arm
    $bd eval --dataset uav123 --root "$test_root" --weights "$run/checkpoints/ckpt_0004_000000.pt" \
      --exit-policy full --backend openvino --threads 1 -o redetect=false --no-progress \
      --out "$work/results/ce_budget_$arm/uav123"
  done
  ;;
*) echo "unknown step $step (data, train, eval)" >&2; exit 2 ;;
esac
