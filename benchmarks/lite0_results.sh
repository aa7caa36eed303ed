#!/usr/bin/env bash
# The hybrid model's training chain (EfficientNet-Lite0 stem + DeiT-tiny-width blocks, configs/synth_lite0.yaml)
# and its real-footage and synthetic results, from scratch. Steps: data train eval analyze (default: all).
# Usage: benchmarks/lite0_results.sh WORK_DIR [STEP...]
# Every step resumes or skips what is done: rerun after an interruption. Training runs at one thread.
# Status (docs/training.md, "The hybrid chain"): stages 1-3 ran and the bundled bdtrack_lite0 is stage 3's last
# checkpoint, shipped without exit gates (--drop-gates); the gates are the next stage (below).
set -euo pipefail
work=${1:?usage: $0 WORK_DIR [data|train|eval|analyze ...]}
shift
steps=${*:-data train eval analyze}
bd=${BDTRACK:-bdtrack}
py=${PYTHON:-python}
export OMP_NUM_THREADS=1
train_a=$work/synth_train_1000   # 80 train sequences, base photos (no frame of the real-footage clips)
train_b=$work/synth_train_1001   # 80 more (seed 1001), from stage 2 on
stills=$work/stills_real         # still pairs: package, wallpaper and opencv-doc photos, random part targets
test_root=$work/synth_test       # the synthetic test split (100 sequences, seed 2000)
real_root=$work/realclips        # frame cache of the real-footage benchmark
results=$work/results
s1=$work/runs/lite0_s1
s2=$work/runs/lite0_s2
s3=$work/runs/lite0_s3

for step in $steps; do
  case $step in
  data)
    synth() {
      local out=$1 split=$2 seed=$3 n=$4
      $bd data synth --out "$out" --split "$split" --seed "$seed" --sequences "$n" --frames 200 --workers 1 --no-progress
    }
    synth "$train_a" train 1000 80
    synth "$train_b" train 1001 80
    synth "$test_root" test 2000 100
    # The stills' photos: apt-get install plasma-workspace-wallpapers mate-backgrounds; opencv-doc extracted.
    if [ ! -d "$work/opencv-doc" ]; then
      (cd "$work" && apt-get download opencv-doc && dpkg-deb -x opencv-doc_*.deb opencv-doc)
    fi
    $py benchmarks/stills/build_photos.py "$work/photos" --opencv-doc "$work/opencv-doc"
    $bd data stills --out "$stills" --package-photos --photos "$work/photos/backgrounds" \
      --photos "$work/photos/opencv" --boxes-per-image 150 --seed 2
    ;;
  train)
    # Stage 1: full depth, every block trained (the gates wait for a later stage), 4e-4, on 80 sequences.
    # Configured for 40 epochs, stopped after epoch 5: its real-footage scores showed that synthetic
    # scenes alone do not transfer (docs/training.md), and stage 2 starts from that checkpoint.
    if [ ! -f "$s1/checkpoints/ckpt_0005_000000.pt" ]; then
      start=(); [ -d "$s1/checkpoints" ] && start=(--resume auto)
      echo "stage 1: stop it (Ctrl-C) once $s1/checkpoints/ckpt_0005_000000.pt exists, then rerun 'train'"
      $bd train configs/synth_lite0.yaml "data.datasets=[{name: uav123, root: $train_a}]" train.progress=false \
        --out "$s1" "${start[@]}"
    fi
    # Stage 2: half of the pairs from real photographs (still pairs with random part targets), simulated
    # frame borders on half of the crops, 160 synthetic sequences; full depth, 4e-4. Configured for 30
    # epochs, stopped after epoch 8 for a lower learning rate (stage 3 starts from that checkpoint).
    if [ ! -f "$s2/checkpoints/ckpt_0008_000000.pt" ]; then
      start=(--init-from "$s1/checkpoints/ckpt_0005_000000.pt")
      [ -d "$s2/checkpoints" ] && start=(--resume auto)
      echo "stage 2: stop it (Ctrl-C) once $s2/checkpoints/ckpt_0008_000000.pt exists, then rerun 'train'"
      $bd train configs/synth_lite0.yaml \
        "data.datasets=[{name: uav123, root: $train_a}, {name: uav123, root: $train_b}, {name: coco, root: $stills, split: train2017, weight: 2.0}]" \
        data.border_prob=0.5 train.epochs=30 train.lr_drop_epoch=24 train.progress=false --out "$s2" "${start[@]}"
    fi
    # Stage 3: the same data, 1e-4, x0.1 at epoch 9, 12 epochs (runs to its end).
    start=(--init-from "$s2/checkpoints/ckpt_0008_000000.pt")
    [ -d "$s3/checkpoints" ] && start=(--resume auto)
    $bd train configs/synth_lite0.yaml \
      "data.datasets=[{name: uav123, root: $train_a}, {name: uav123, root: $train_b}, {name: coco, root: $stills, split: train2017, weight: 2.0}]" \
      data.border_prob=0.5 train.epochs=12 train.lr=1e-4 train.lr_drop_epoch=9 train.progress=false --out "$s3" "${start[@]}"
    # Next (not run yet): the exit gates, from stage 3's last checkpoint, with deep supervision and the oracle loss:
    #   'train.deep_supervision={7: 1.0, 8: 1.0, 9: 1.0, 10: 1.0, 11: 1.0, 12: 1.0}' train.exit_loss=oracle
    #   train.deem_start_epoch=0 train.lr=1e-4 --init-from $s3/checkpoints/ckpt_0012_000000.pt; then bdtrack calibrate.
    $py benchmarks/bundle_model.py "$s1" "$s2" "$s3" --drop-gates --out "$work/bdtrack_lite0.safetensors"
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
