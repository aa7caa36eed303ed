#!/usr/bin/env bash
# The paper's ablation (baseline, +MBRV, +DEEM, both) from one command: four runs from the same weights, with
# the same seed, data and budget, each DEEM row's exit threshold calibrated on synthetic validation
# sequences, every row scored on the same synthetic test sequences in one table.
#
# Usage: benchmarks/ablation.sh WORK_DIR INIT [STEP...]   steps: data train calibrate eval table (default: all)
#   INIT: a bdtrack_lite0 checkpoint at 64/128 with exit gates (the hybrid chain's stage 2, epoch 4:
#         runs/lite0_s2/checkpoints/ckpt_0004_000000.pt of benchmarks/lite0_results.sh); the rows without
#         DEEM start from the same tensors without the gates.
#   Environment: EPOCHS (2) and SAMPLES (1600 a epoch) set the budget of every row; TEST_SEQUENCES (20);
#   TRAIN_ROOT, VAL_ROOT, TEST_ROOT reuse generated splits instead of making them under WORK_DIR;
#   MAX_DROP (0.6): the calibration's largest AUC loss against full depth, in points; BDTRACK, PYTHON.
# Every step resumes or skips what is done (training with --resume auto, eval skips finished sequences).
#
# Rows (every override on top of configs/synth_lite0.yaml, the lite0 chain's preset):
#   baseline  model.deem=false train.mbrv=false                 full depth, no L_br
#   +MBRV     model.deem=false train.mbrv=true                  full depth, L_br on the template
#   +DEEM     train.mbrv=false, depths 7-12 deep-supervised, oracle exit targets, calibrated dynamic exit
#   both      train.mbrv=true, the same DEEM training and calibration
set -euo pipefail
work=${1:?usage: $0 WORK_DIR INIT [data|train|calibrate|eval|table ...]}
init=${2:?usage: $0 WORK_DIR INIT [STEP...]}
shift 2
steps=${*:-data train calibrate eval table}
bd=${BDTRACK:-bdtrack}
py=${PYTHON:-python}
epochs=${EPOCHS:-2}
samples=${SAMPLES:-1600}
n_test=${TEST_SEQUENCES:-20}
max_drop=${MAX_DROP:-0.6}
train_root=${TRAIN_ROOT:-$work/synth_train}
val_root=${VAL_ROOT:-$work/synth_val}
test_root=${TEST_ROOT:-$work/synth_test$n_test}
preset=$(dirname "$0")/../configs/synth_lite0.yaml
rows="baseline mbrv deem both"
deep="train.deep_supervision={7: 1.0, 8: 1.0, 9: 1.0, 10: 1.0, 11: 1.0, 12: 1.0}"

overrides() {  # the row's training overrides, one per line
  case $1 in
  baseline) printf '%s\n' model.deem=false train.mbrv=false ;;
  mbrv) printf '%s\n' model.deem=false train.mbrv=true ;;
  deem) printf '%s\n' train.mbrv=false "$deep" train.exit_loss=oracle train.deem_start_epoch=0 ;;
  both) printf '%s\n' train.mbrv=true "$deep" train.exit_loss=oracle train.deem_start_epoch=0 ;;
  esac
}
gated() { [ "$1" = deem ] || [ "$1" = both ]; }
weights() { if gated "$1"; then echo "$work/$1_cal.safetensors"; else echo "$work/$1.safetensors"; fi; }

for step in $steps; do
  case $step in
  data)
    synth() {  # synth OUT SPLIT SEED SEQUENCES: skipped when OUT has its sequences
      [ -d "$1/anno" ] && return 0
      $bd data synth --out "$1" --split "$2" --seed "$3" --sequences "$4" --frames 200 --workers 1 --no-progress
    }
    synth "$train_root" train 1000 80
    synth "$val_root" train 1003 10      # train photos, a seed nobody trains on: validation
    synth "$test_root" test 2000 "$n_test"  # the first sequences of the test split (same seed, same files)
    ;;
  train)
    # The rows without gates start from INIT's tensors less the gates (the same numbers everywhere else).
    nogates=$work/init_nogates.safetensors
    [ -f "$nogates" ] || $py - "$init" "$nogates" <<'EOF'
import dataclasses, sys
from bdtrack.models import build_model
from bdtrack.models.checkpoint import load_model, save_model
net = load_model(sys.argv[1])
plain = build_model(dataclasses.replace(net.cfg, deem=False))
state = {k: v for k, v in net.state_dict().items() if not k.startswith("exit_gates.")}
plain.load_state_dict(state, strict=True)
save_model(plain, sys.argv[2], extra_metadata={"source": sys.argv[1], "made_by": "benchmarks/ablation.sh"})
EOF
    for row in $rows; do
      start=(--init-from "$init")
      gated "$row" || start=(--init-from "$nogates")
      [ -d "$work/runs/$row/checkpoints" ] && start=(--resume auto)
      mapfile -t extra < <(overrides "$row")
      $bd train "$preset" "data.datasets=[{name: uav123, root: $train_root}]" \
        train.epochs="$epochs" data.samples_per_epoch="$samples" train.lr=1e-4 train.lr_drop_epoch="$epochs" \
        train.progress=false "${extra[@]}" --out "$work/runs/$row" "${start[@]}"
      $bd export-weights "$work/runs/$row" "$work/$row.safetensors"
    done
    ;;
  calibrate)
    for row in $rows; do
      gated "$row" || continue
      $bd calibrate "$work/$row.safetensors" --dataset uav123 --root "$val_root" --max-drop "$max_drop" \
        --threads 1 --out "$work/${row}_cal.safetensors" | tee "$work/${row}_calibration.txt"
    done
    ;;
  eval)
    for row in $rows; do
      policy=full
      gated "$row" && policy=dynamic
      $bd eval --dataset uav123 --root "$test_root" --weights "$(weights "$row")" --exit-policy $policy \
        --device cpu --threads 1 --no-progress --out "$work/results/$row/uav123"
    done
    ;;
  table)
    $bd analyze "$work/results" --dataset uav123 --root "$test_root" --out "$work/analysis" --no-plots >/dev/null
    $py - "$work/analysis/scores.json" "$epochs" "$samples" <<'EOF'
import json, sys
scores = json.load(open(sys.argv[1]))
names = {"baseline": "baseline", "mbrv": "+MBRV", "deem": "+DEEM", "both": "+MBRV +DEEM"}
print(f"same init, seed 3407, {sys.argv[2]} epochs x {sys.argv[3]} pairs per row; synthetic test sequences")
print("| row | AUC | P@20 | AUC motion blur | mean blocks | FPS (1 thread) |\n|---|---:|---:|---:|---:|---:|")
for key, label in names.items():
    s = scores[key]["uav123"]
    mb = s["attributes"].get("MB", {}).get("auc")
    blocks = s["exits"]["mean"] if s.get("exits") else float("nan")
    mb_text = f"{100 * mb:.1f}" if mb is not None else "-"
    print(f"| {label} | {100 * s['overall']['auc']:.1f} | {100 * s['overall']['precision_20']:.1f} | {mb_text} "
          f"| {blocks:.2f} | {s['speed']['fps']:.1f} |")
EOF
    ;;
  *)
    echo "unknown step $step (data, train, calibrate, eval, table)" >&2
    exit 2
    ;;
  esac
done
