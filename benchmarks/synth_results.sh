#!/usr/bin/env bash
# The README's synthetic-benchmark results, from scratch: generate the splits, train the bundled model and
# its no-L_br twin (same seed, same budget), evaluate them and the OpenCV peers, analyse.
# Usage: benchmarks/synth_results.sh WORK_DIR [STEP...]   steps: data train eval analyze (default: all)
# Every step resumes or skips what is done, so the script can be rerun after an interruption.
set -euo pipefail
work=${1:?usage: $0 WORK_DIR [data|train|eval|analyze ...]}
shift
steps=${*:-data train eval analyze}
bd=${BDTRACK:-bdtrack}
py=${PYTHON:-python}   # the Python that has bdtrack installed
train_root=$work/synth_train
train_root_b=$work/synth_train_b   # 80 more train sequences (seed 1001) for stage 3
train_root_c=$work/synth_train_c   # and 80 more (seed 1002) for stage 5
train_root_d=$work/synth_train_d   # and 80 more (seed 1004) for stage 6
train_root_e=$work/synth_train_e   # and 2 x 80 more (seeds 1005, 1006) with the extended train photos for stage 7
train_root_f=$work/synth_train_f
test_root=$work/synth_test       # 100 test sequences (seed 2000)
test30_root=$work/synth_test30   # their first 30, generated again (identical files): the earlier releases' split
check_root=$work/synth_check   # 10 train-split sequences (seed 1003) nobody trains on: box fit on train photos
results=$work/results

# stage NAME INIT DATASETS [OVERRIDE...]: train runs/NAME_mbrv and its no-L_br twin runs/NAME_nombrv side by
# side (one thread each: train.threads in the preset), each from runs/<INIT with the variant appended to its
# run folder> (none when INIT is empty); a rerun resumes a stage that has checkpoints.
stage() {
  local name=$1 init=$2 datasets=$3
  shift 3
  for variant in mbrv nombrv; do
    local extra=() start=()
    [ "$variant" = nombrv ] && extra=(train.mbrv=false)
    [ -n "$init" ] && start=(--init-from "$work/runs/${init%%/*}_$variant/${init#*/}")
    [ -d "$work/runs/${name}_$variant/checkpoints" ] && start=(--resume auto)
    $bd train synth_bundled "$datasets" train.progress=false "$@" "${extra[@]}" \
      --out "$work/runs/${name}_$variant" "${start[@]}" &
  done
  wait
}

for step in $steps; do
  case $step in
  data)
    # synth OUT SPLIT SEED SEQUENCES [FLAG...] (1000 and 2000 are the generator's default train and test seeds)
    synth() {
      local out=$1 split=$2 seed=$3 n=$4
      shift 4
      $bd data synth --out "$out" --split "$split" --seed "$seed" --sequences "$n" --frames 200 --workers 1 \
        --no-progress "$@"
    }
    synth "$train_root" train 1000 80
    synth "$train_root_b" train 1001 80
    synth "$train_root_c" train 1002 80
    synth "$train_root_d" train 1004 80
    synth "$train_root_e" train 1005 80 --photos extended
    synth "$train_root_f" train 1006 80 --photos extended
    synth "$test_root" test 2000 100
    synth "$test30_root" test 2000 30
    synth "$check_root" train 1003 10
    ;;
  train)
    # Each list is the one before with one more train folder.
    one="data.datasets=[{name: uav123, root: $train_root}]"
    both="${one%]}, {name: uav123, root: $train_root_b}]"
    three="${both%]}, {name: uav123, root: $train_root_c}]"
    four="${three%]}, {name: uav123, root: $train_root_d}]"
    six="${four%]}, {name: uav123, root: $train_root_e}, {name: uav123, root: $train_root_f}]"
    # Stage 1: the preset on the first 80 sequences.
    stage synth "" "$one"
    # Stage 2: 8 more epochs from stage 1's weights, fresh optimiser, 2e-4, x0.1 at epoch 6.
    stage synth2 synth/checkpoints/ckpt_0016_000000.pt "$one" train.epochs=8 train.lr=2e-4 train.lr_drop_epoch=6
    # Stage 3: 48 more epochs on both train folders (160 sequences), fresh optimiser, 2e-4, x0.1 at epoch 40.
    stage synth3 synth2/checkpoints/ckpt_0008_000000.pt "$both" train.epochs=48 train.lr=2e-4 train.lr_drop_epoch=40
    # Stage 4: 16 more epochs, both train folders, fresh optimiser, 1e-4, x0.1 at epoch 12.
    stage synth4 synth3/checkpoints/ckpt_0048_000000.pt "$both" train.epochs=16 train.lr=1e-4 train.lr_drop_epoch=12
    # Stage 5: 32 more epochs on all three train folders (240 sequences), fresh optimiser, 1e-4, x0.1 at 26.
    stage synth5 synth4/checkpoints/ckpt_0016_000000.pt "$three" train.epochs=32 train.lr=1e-4 train.lr_drop_epoch=26
    # Stage 6: 24 more epochs on all four train folders (320 sequences), fresh optimiser, 1e-4, x0.1 at 19.
    stage synth6 synth5/checkpoints/ckpt_0032_000000.pt "$four" train.epochs=24 train.lr=1e-4 train.lr_drop_epoch=19
    # Stage 7: 32 more epochs on six train folders (480 sequences; the last 160 with the extended photos),
    # fresh optimiser, 1e-4, x0.1 at 26.
    stage synth7 synth6/checkpoints/ckpt_0024_000000.pt "$six" train.epochs=32 train.lr=1e-4 train.lr_drop_epoch=26
    for variant in mbrv nombrv; do
      suffix=""
      [ "$variant" = nombrv ] && suffix=_nombrv
      runs=()
      for name in synth synth2 synth3 synth4 synth5 synth6 synth7; do runs+=("$work/runs/${name}_$variant"); done
      $py benchmarks/bundle_model.py "${runs[@]}" --out "$work/bdtrack_synth$suffix.safetensors"
    done
    ;;
  eval)
    # eval skips sequences that already have results: results of other weights would be mixed in. So the
    # BDTrack results are dropped when the weights they came from (recorded beside them) have changed.
    weights_id=$({ cat "$work/bdtrack_synth.safetensors" "$work/bdtrack_synth_nombrv.safetensors" || true; } | sha1sum | cut -c1-40)
    if [ "$(cat "$results/.weights.sha1" 2>/dev/null)" != "$weights_id" ]; then
      rm -rf "$results"/BDTrack-* "$work/results_check"
      mkdir -p "$results"
      echo "$weights_id" > "$results/.weights.sha1"
    fi
    # Dynamic and full side by side, one thread each, so their FPS compare.
    for policy in dynamic full; do
      $bd eval --dataset uav123 --root "$test_root" --weights "$work/bdtrack_synth.safetensors" \
        --exit-policy $policy --device cpu --threads 1 --no-progress --out "$results/BDTrack-$policy/uav123" &
    done
    wait
    $bd eval --dataset uav123 --root "$test_root" --weights "$work/bdtrack_synth_nombrv.safetensors" \
      --device cpu --threads 1 --no-progress --out "$results/BDTrack-noLbr-dynamic/uav123"
    # OpenCV 5.1's legacy Boosting segfaults on 26 of the first 30 sequences (docs/evaluation.md): left out.
    for peer in kcf csrt mil mosse medianflow tld; do
      $bd eval --dataset uav123 --root "$test_root" --tracker opencv:$peer --threads 1 --no-progress \
        --out "$results/OpenCV-$peer/uav123"
    done
    $bd eval --dataset uav123 --root "$check_root" --weights "$work/bdtrack_synth.safetensors" --device cpu \
      --threads 2 --no-progress --out "$work/results_check/BDTrack-dynamic/uav123"
    ;;
  analyze)
    $bd analyze "$results" --dataset uav123 --root "$test_root" --out "$work/analysis" --cle-sequence synth_test_0001
    # The same results scored on the first 30 sequences only (the other 70 result files are not read).
    $bd analyze "$results" --dataset uav123 --root "$test30_root" --out "$work/analysis30" --no-plots
    for scores in "$work/analysis" "$work/analysis30"; do
      for other in OpenCV-csrt BDTrack-noLbr-dynamic BDTrack-full; do
        $py benchmarks/paired_bootstrap.py "$scores/scores.json" BDTrack-dynamic $other
      done
    done
    $py benchmarks/box_fit.py --dataset uav123 --root "$test_root" "$results/BDTrack-dynamic/uav123" \
      "$results/OpenCV-csrt/uav123"
    $py benchmarks/box_fit.py --dataset uav123 --root "$check_root" "$work/results_check/BDTrack-dynamic/uav123"
    ;;
  *)
    echo "unknown step $step (data, train, eval, analyze)" >&2
    exit 2
    ;;
  esac
done
