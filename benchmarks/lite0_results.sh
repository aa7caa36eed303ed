#!/usr/bin/env bash
# The hybrid model's training chain (EfficientNet-Lite0 stem + DeiT-tiny-width blocks, configs/synth_lite0.yaml)
# and its real-footage and synthetic results, from scratch. Steps: data train eval analyze (default: all).
# Usage: benchmarks/lite0_results.sh WORK_DIR [STEP...]
# Every step resumes or skips what is done: rerun after an interruption. Training runs at one thread.
# Status (docs/training.md, "The hybrid chain"): stages 1-7 ran; the bundled bdtrack_lite0 is stage 5's epoch 1
# (128/256 crops), chosen on the realclips val split, shipped without exit gates (--drop-gates).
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
s4=$work/runs/lite0_s4
s5=$work/runs/lite0_s5
s6=$work/runs/lite0_s6
s7=$work/runs/lite0_s7
train_c=$work/synth_train_real1010  # 80 train sequences (seed 1010) whose targets are photo cut-outs (--objects)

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
    # Stages 4-6: photo cut-out targets over photo grounds (benchmarks/real_objects/README.md; apt-get install
    # tuxpaint-stamps-default plasma-workspace-wallpapers mate-backgrounds).
    export REALSYNTH_TMP=$work/realsynth REAL_OBJECTS=$work/real_objects REAL_BACKGROUNDS=$work/real_backgrounds
    mkdir -p "$REALSYNTH_TMP"
    $py benchmarks/real_objects/stamp_stats.py
    $py benchmarks/real_objects/select_stamps.py > "$REALSYNTH_TMP/sel.tsv"
    $py benchmarks/real_objects/build_objects.py
    $py benchmarks/real_objects/build_backgrounds.py
    $bd data synth --out "$train_c" --split train --seed 1010 --sequences 80 --frames 200 --workers 1 --no-progress \
      --objects "$REAL_OBJECTS" --backgrounds "$REAL_BACKGROUNDS"
    # The val split's clip (realclips --split val): opencv-doc's vtest.avi, from the tree unpacked above.
    export BDTRACK_DEB_ROOTS=$work/opencv-doc
    ;;
  train)
    # stage N INIT STOP [OVERRIDE...]: stage N trains runs/lite0_sN with configs/synth_lite0.yaml and the
    # overrides, from INIT's weights (none when empty), until its checkpoints/STOP exists; once the run
    # folder has checkpoints a rerun resumes it. Each stage below was configured for more epochs and
    # stopped by hand at STOP (the next stage starts there), except stage 3, which ran to its end.
    stage() {
      local run=$work/runs/lite0_s$1 init=$2 stop=$3
      shift 3
      [ -f "$run/checkpoints/$stop" ] && return 0
      local start=()
      [ -n "$init" ] && start=(--init-from "$init")
      [ -d "$run/checkpoints" ] && start=(--resume auto)
      echo "stage ${run##*_s}: runs until $run/checkpoints/$stop exists (stop it there with Ctrl-C; a rerun of 'train' resumes)"
      $bd train configs/synth_lite0.yaml "$@" train.progress=false --out "$run" "${start[@]}"
    }
    two="data.datasets=[{name: uav123, root: $train_a}, {name: uav123, root: $train_b}, {name: coco, root: $stills, split: train2017, weight: 2.0}]"
    px256=(model.template_size=128 model.search_size=256 data.template_size=128 data.search_size=256)
    deep=('train.deep_supervision={7: 1.0, 8: 1.0, 9: 1.0, 10: 1.0, 11: 1.0, 12: 1.0}' train.exit_loss=oracle
      train.deem_start_epoch=0)
    # Stage 1: full depth, every block trained (the gates wait for a later stage), 4e-4, on 80 sequences.
    # Configured for 40 epochs, stopped after epoch 5: its real-footage scores showed that synthetic
    # scenes alone do not transfer (docs/training.md), and stage 2 starts from that checkpoint.
    stage 1 "" ckpt_0005_000000.pt "data.datasets=[{name: uav123, root: $train_a}]"
    # Stage 2: half of the pairs from real photographs (still pairs with random part targets), simulated
    # frame borders on half of the crops, 160 synthetic sequences; full depth, 4e-4. Configured for 30
    # epochs, stopped after epoch 8 for a lower learning rate (stage 3 starts from that checkpoint).
    stage 2 "$s1/checkpoints/ckpt_0005_000000.pt" ckpt_0008_000000.pt "$two" data.border_prob=0.5 \
      train.epochs=30 train.lr_drop_epoch=24
    # Stage 3: the same data, 1e-4, x0.1 at epoch 9, 12 epochs (runs to its end).
    stage 3 "$s2/checkpoints/ckpt_0008_000000.pt" ckpt_0012_000000.pt "$two" data.border_prob=0.5 \
      train.epochs=12 train.lr=1e-4 train.lr_drop_epoch=9
    # Session 7: checkpoints chosen on real validation footage (realclips --split val), and the paper's crop
    # sizes. Stages 4-6 branch from stage 2's epoch 4 (stage 3 made the previous bundle). Each ran until it
    # was stopped; every epoch is kept for the choice.
    # Stage 4: two thirds still pairs, the synthetic sequences with photo cut-out targets added, every depth
    # 7-12 deep-supervised and the exit gates trained on the oracle target; 2e-4. Stopped after epoch 3.
    stage 4 "$s2/checkpoints/ckpt_0004_000000.pt" ckpt_0003_000000.pt \
      "data.datasets=[{name: uav123, root: $train_a}, {name: uav123, root: $train_b}, {name: uav123, root: $train_c}, {name: coco, root: $stills, split: train2017, weight: 6.0}]" \
      data.border_prob=0.5 train.epochs=30 train.lr=2e-4 train.lr_drop_epoch=24 train.keep_every_epochs=1 "${deep[@]}"
    # Stage 5: 128/256 crops (8x8 + 16x16 tokens), from stage 4's epoch 3 carried to these sizes; full depth,
    # no deep supervision (a 256 crop costs about four times a 128 one). Stopped after epoch 2.
    init=$work/runs/s4e3_256.safetensors
    [ -f "$s5/checkpoints/ckpt_0002_000000.pt" ] || [ -f "$init" ] ||
      $py benchmarks/resample_model.py "$s4/checkpoints/ckpt_0003_000000.pt" --template-size 128 --search-size 256 \
        --out "$init"
    stage 5 "$init" ckpt_0002_000000.pt "${px256[@]}" \
      "data.datasets=[{name: uav123, root: $train_a}, {name: uav123, root: $train_b}, {name: uav123, root: $train_c, weight: 2.0}, {name: coco, root: $stills, split: train2017, weight: 3.0}]" \
      data.border_prob=0.5 train.epochs=30 train.lr=2e-4 train.lr_drop_epoch=24 train.keep_every_epochs=1 \
      train.checkpoint_every_steps=10
    # Stage 6: stage 5's epoch 2 with the still pairs' size losses off (data.datasets[i].size_loss=false).
    # As it ran, the option did not reach the loader (fixed since): rerun, it trains what this command says.
    # Stopped after epoch 4; it did not beat stage 5 on the val split (docs/training.md).
    stage 6 "$s5/checkpoints/ckpt_0002_000000.pt" ckpt_0004_000000.pt "${px256[@]}" \
      "data.datasets=[{name: uav123, root: $train_a}, {name: uav123, root: $train_b}, {name: uav123, root: $train_c, weight: 2.0}, {name: coco, root: $stills, split: train2017, weight: 4.0, size_loss: false}]" \
      data.border_prob=0.5 train.epochs=30 train.lr=2e-4 train.lr_drop_epoch=24 train.keep_every_epochs=1 \
      train.checkpoint_every_steps=10
    # Stage 7 (session 8): the bundle's checkpoint (stage 5, epoch 1) with every depth 7-12 deep-supervised
    # and the exit gates trained on the oracle target at 128/256, the still pairs without size targets
    # (size_loss=false, which now reaches the loader); 1e-4. Stopped after epoch 3: not better on the val
    # split, and depth 7 was already as good as depth 12 on 96 % of val frames (docs/training.md).
    stage 7 "$s5/checkpoints/ckpt_0001_000000.pt" ckpt_0003_000000.pt "${px256[@]}" \
      "data.datasets=[{name: uav123, root: $train_a}, {name: uav123, root: $train_b}, {name: uav123, root: $train_c, weight: 2.0}, {name: coco, root: $stills, split: train2017, weight: 3.0, size_loss: false}]" \
      data.border_prob=0.5 train.epochs=30 train.lr=1e-4 train.lr_drop_epoch=24 train.keep_every_epochs=1 \
      "${deep[@]}" train.checkpoint_every_steps=10
    # The bundle: stage 5's epoch 1, the best of stages 4-6 on the val split (docs/training.md); the gates were
    # trained at 64/128 only, so they are dropped (full depth).
    $py benchmarks/bundle_model.py "$s1" "$s2" "$s4" "$s5" --checkpoint "$s5/checkpoints/ckpt_0001_000000.pt" \
      --drop-gates --out "$work/bdtrack_lite0.safetensors"
    # Not applied (session 8): the state thresholds calibrated on the val split (bdtrack calibrate --states:
    # lost 0.47, window 8, uncertain 0.64) lowered the val and synthetic AUC with re-detection on
    # (docs/results.md), so the bundle keeps the package's 0.4 / 8 / 0.6.
    ;;
  eval)
    w=$work/bdtrack_lite0.safetensors
    export BDTRACK_DEB_ROOTS=$work/opencv-doc
    # The val split: the bundle with the default tracker and with the size held (what val preferred), and peers.
    $bd eval --dataset realclips --split val --root "$real_root" --weights "$w" --exit-policy full --threads 1 \
      --out "$results/val/lite0_full/realclips" --no-progress
    $bd eval --dataset realclips --split val --root "$real_root" --weights "$w" --exit-policy full --threads 1 \
      -o size_lr=0 -o redetect=false --out "$results/val/lite0_fixed_size/realclips" --no-progress
    for t in correlation opencv:csrt opencv:kcf; do
      $bd eval --dataset realclips --split val --root "$real_root" --tracker $t --threads 1 \
        --out "$results/val/${t#opencv:}/realclips" --no-progress
    done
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
    BDTRACK_DEB_ROOTS=$work/opencv-doc $bd analyze "$results/val" --dataset realclips --root "$real_root" --split val \
      --out "$work/analysis_val"
    $bd analyze "$results/synth" --dataset uav123 --root "$test_root" --out "$work/analysis_synth"
    ;;
  *) echo "unknown step $step" >&2; exit 2 ;;
  esac
done
