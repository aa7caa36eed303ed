#!/usr/bin/env bash
# The hybrid bundled model (EfficientNet-Lite0 stem + DeiT-tiny-width blocks, configs/synth_lite0.yaml)
# and its real-footage and synthetic results, from scratch. Steps: data train eval analyze (default: all).
# Usage: benchmarks/lite0_results.sh WORK_DIR [STEP...]
# Every step resumes or skips what is done: rerun after an interruption.
set -euo pipefail
work=${1:?usage: $0 WORK_DIR [data|train|eval|analyze ...]}
shift
steps=${*:-data train eval analyze}
bd=${BDTRACK:-bdtrack}
export OMP_NUM_THREADS=1
train_a=$work/synth_train_1000   # 80 train sequences, base photos (no frame of the real-footage clips)
train_b=$work/synth_train_1001   # 80 more (seed 1001), from stage 2 on
val=$work/synth_val_1003         # 10 train-split sequences nobody trains on: DEEM calibration, tracker defaults
test_root=$work/synth_test       # the synthetic test split (100 sequences, seed 2000)
real_root=$work/realclips        # frame cache of the real-footage benchmark
results=$work/results

for step in $steps; do
  case $step in
  data)
    synth() {
      local out=$1 split=$2 seed=$3 n=$4
      $bd data synth --out "$out" --split "$split" --seed "$seed" --sequences "$n" --frames 200 --workers 1 --no-progress
    }
    synth "$train_a" train 1000 80
    synth "$train_b" train 1001 80
    synth "$val" train 1003 10
    synth "$test_root" test 2000 100
    ;;
  train)
    # Stage 1: full depth, every block trained (the gates wait for stage 2), 4e-4, on 80 sequences.
    # It was stopped after epoch S1_EPOCHS of its 40 (see the model card); stage 2 starts from that checkpoint.
    s1_epochs=${S1_EPOCHS:-20}
    start=(); [ -d "$work/runs/lite0_s1/checkpoints" ] && start=(--resume auto)
    if [ ! -f "$work/runs/lite0_s1/checkpoints/ckpt_$(printf %04d "$s1_epochs")_000000.pt" ]; then
      echo "stage 1 runs until ckpt_$(printf %04d "$s1_epochs")_000000.pt exists; stop it then and rerun 'train'"
      $bd train configs/synth_lite0.yaml "data.datasets=[{name: uav123, root: $train_a}]" train.progress=false \
        --out "$work/runs/lite0_s1" "${start[@]}"
    fi
    # Stage 2: deep supervision at depths 7..12, the exit gates trained on the per-sample oracle target
    # (exit_loss oracle), MBRV at every supervised depth, 1e-4, on 160 sequences.
    start=(--init-from "$work/runs/lite0_s1/checkpoints/ckpt_$(printf %04d "$s1_epochs")_000000.pt")
    [ -d "$work/runs/lite0_s2/checkpoints" ] && start=(--resume auto)
    $bd train configs/synth_lite0.yaml "data.datasets=[{name: uav123, root: $train_a}, {name: uav123, root: $train_b}]" \
      train.progress=false train.epochs=${S2_EPOCHS:-12} train.lr=1e-4 train.lr_drop_epoch=${S2_DROP:-9} \
      train.deem_start_epoch=0 'train.deep_supervision={7: 1.0, 8: 1.0, 9: 1.0, 10: 1.0, 11: 1.0, 12: 1.0}' \
      train.exit_loss=oracle train.exit_delta=0.05 train.br_depths=every \
      --out "$work/runs/lite0_s2" "${start[@]}"
    python benchmarks/bundle_model.py "$work/runs/lite0_s1" "$work/runs/lite0_s2" --out "$work/bdtrack_lite0.safetensors"
    ;;
  eval)
    w=$work/bdtrack_lite0.safetensors
    for policy in dynamic full; do
      $bd eval --dataset realclips --split all --root "$real_root" --weights "$w" --exit-policy $policy \
        --threads 1 --out "$results/real/lite0_$policy/realclips" --no-progress
      $bd eval --dataset uav123 --root "$test_root" --weights "$w" --exit-policy $policy \
        --threads 1 --out "$results/synth/lite0_$policy/uav123" --no-progress
    done
    for t in correlation opencv:csrt opencv:kcf; do
      n=${t#opencv:}
      $bd eval --dataset realclips --split all --root "$real_root" --tracker $t --threads 1 \
        --out "$results/real/$n/realclips" --no-progress
      $bd eval --dataset uav123 --root "$test_root" --tracker $t --threads 1 --out "$results/synth/$n/uav123" --no-progress
    done
    ;;
  analyze)
    $bd analyze "$results/real" --dataset realclips --root "$real_root" --split real --out "$work/analysis_real"
    $bd analyze "$results/synth" --dataset uav123 --root "$test_root" --out "$work/analysis_synth"
    ;;
  *) echo "unknown step $step" >&2; exit 2 ;;
  esac
done
