#!/usr/bin/env bash
# Road 3 (docs/training.md, session 15): the matching head on similarity maps of the frozen Lite0 stem.
# Usage: benchmarks/matching_results.sh WORK_DIR [train|eval ...] (default: both). WORK_DIR holds the data of
# benchmarks/lite0_results.sh's `data` step (synth_train_1000, stills_real, opencv-doc) and a realclips cache.
# Every run resumes from its checkpoint.pt when rerun. Training runs at one thread.
set -euo pipefail
work=${1:?usage: $0 WORK_DIR [train|eval ...]}
shift
steps=${*:-train eval}
py=${PYTHON:-python}
export OMP_NUM_THREADS=1 BDTRACK_DEB_ROOTS=${BDTRACK_DEB_ROOTS:-$work/opencv-doc}
data=(--data "uav123=$work/synth_train_1000")
scales=(--scales 0.7,0.8,0.9,1.0,1.1,1.25,1.4)
common=(--batch 32 --threads 1 --bf16-stem)
for step in $steps; do
  case $step in
  train)
    # a: the 1.0 kernel only (stopped by hand after step 550); b: seven kernel scales; c: b + 1,500 steps.
    [ -f "$work/runs/match_a/matching.pt" ] || [ -f "$work/runs/match_a/checkpoint.pt" ] ||
      $py benchmarks/matching_train.py "$work/runs/match_a" "${data[@]}" --data "coco=$work/stills_real:train2017:1.0" \
        --steps 1500 "${common[@]}"
    $py benchmarks/matching_train.py "$work/runs/match_b" "${data[@]}" --data "coco=$work/stills_real:train2017:1.0" \
      --steps 1500 "${common[@]}" "${scales[@]}"
    $py benchmarks/matching_train.py "$work/runs/match_c" --init "$work/runs/match_b/matching.pt" "${data[@]}" \
      --data "coco=$work/stills_real:train2017:2.0" --steps 1500 --lr 5e-4 --seed 1 "${common[@]}" "${scales[@]}"
    ;;
  eval)
    for run in match_b match_c; do
      for split in val real; do
        $py benchmarks/matching_eval.py --weights "$work/runs/$run/matching.pt" --realclips "$work/realclips" \
          --split "$split" --variant held:size_lr=0 --variant lr01:size_lr=0.1 --variant lr02:size_lr=0.2 \
          --variant lr05:size_lr=0.5 --out "$work/results_matching/$run/$split"
      done
      $py benchmarks/matching_eval.py --weights "$work/runs/$run/matching.pt" --realclips "$work/realclips" \
        --split real --open-loop-size 0.2
    done
    ;;
  *) echo "unknown step $step" >&2; exit 2 ;;
  esac
done
