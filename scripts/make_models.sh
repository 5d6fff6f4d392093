#!/usr/bin/env bash
# Regenerate the shipped θ models of the assembly recipes from scratch (docs/assembly.md, "Models").
#
#   scripts/make_models.sh            teach every dataset in the simulated cell, then train both models
#   scripts/make_models.sh --train    train only, from the shipped CSVs (what the provenance test redoes)
#   scripts/make_models.sh --heldout  also teach the held-out test sets and print the evaluation
#   scripts/make_models.sh --phase2   only the phase II models of probe.mode learned (teach + train, below)
#
# Per side (left, right) nine datasets of 24 contacts at 15°: Poses 0/1/2 (sim presets pose0..2) x horn
# offsets ρ = 0.3 / 0.6 / 0.9 mm (the scanner's position error is up to ±1 mm), each at another tool yaw
# (the executor meets the housing at any yaw) and another seed (another housing perturbation), with
# the recipe's scanner calibration error switched off: teaching locates the housing with a calibrated
# scanner, as after `pipeline calibrate-scanner` (docs/learning.md). Run jobs one at a time; the whole
# sequence takes about 4 minutes of one core (OMP_NUM_THREADS=1).
#
# Phase II models (probe.mode learned, issue 14 decision 5): `teach --teach protocol=phase2` runs the
# executor's own phase I and two tilts at known offsets, one row per tilt wrench; per side fifteen datasets
# of 24 points at 15°: Poses 0/1/2 x ρ = 0.3 / 0.5 / 0.75 / 1.0 / 1.25 mm (the benchmark's scanner error
# puts the horn up to 1.4 mm off), each at another tool yaw and seed; trained with gpr on a seeded subsample
# of 360 of the 720 rows (the model file holds rows² floats: 1.5 MB), std calibrated leaving one dataset out.
# About 2 minutes of teaching and 2 of training per side on one core.
set -euo pipefail
cd "$(dirname "$0")/.."
PIPELINE=${PIPELINE:-pipeline}
command -v "$PIPELINE" >/dev/null 2>&1 || PIPELINE=.venv/bin/pipeline
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}

MODELS=recipes/models
TAUGHT=$MODELS/taught
HELDOUT=$MODELS/heldout
CALIBRATED="cell.robot.params.scene.scanner_calibration_error=[0,0,0,0,0,0]"
POSES=(0 1 2)
RHOS_MM=(0.3 0.6 0.9)
HELDOUT_RHOS_MM=(0.2 1.0)
PHASE2=$MODELS/taught_phase2
PHASE2_RHOS_MM=(0.3 0.5 0.75 1.0 1.25)
PHASE2_METHOD=gpr

train_only=0
heldout=0
phase2_only=0
for arg in "$@"; do
  case "$arg" in
    --train) train_only=1 ;;
    --heldout) heldout=1 ;;
    --phase2) phase2_only=1 ;;
    *) echo "usage: $0 [--train] [--heldout] [--phase2]" >&2; exit 2 ;;
  esac
done

phase2_models() {
  if [ "$train_only" = 0 ]; then
    mkdir -p "$PHASE2"
    for s in 0 1; do
      side=$([ $s = 0 ] && echo left || echo right)
      for pose in "${POSES[@]}"; do
        for i in "${!PHASE2_RHOS_MM[@]}"; do
          k=$((pose * 5 + i))
          out="$PHASE2/${side}_pose${pose}_rho${PHASE2_RHOS_MM[$i]}.csv"
          for seed in $((500 + 20 * s + k)) $((1500 + 20 * s + k)) $((2500 + 20 * s + k)); do
            # a guard stop ends a teach run (phase I's force_rate where the rim lands on the hole's edge, 12-15
            # kN/s against 12 kN/s, a few of the 720 landings per side): that dataset is taught again from the
            # start with another seed (another housing perturbation), at most twice
            if teach "$side" "$pose" "${PHASE2_RHOS_MM[$i]}" $((i * 3)) $((k * 24)) "$seed" "$out" \
              --set stages.assemble.params.probe.mode=learned --teach protocol=phase2; then
              break
            fi
            [ "$seed" -lt 2500 ] || exit 1
            echo "make_models: $out stopped with seed $seed; teaching it again with seed $((seed + 1000))" >&2
          done
        done
      done
    done
  fi
  for side in left right; do
    args=()
    for pose in "${POSES[@]}"; do
      for rho in "${PHASE2_RHOS_MM[@]}"; do args+=(--data "$PHASE2/${side}_pose${pose}_rho${rho}.csv"); done
    done
    "$PIPELINE" train "${args[@]}" --method "$PHASE2_METHOD" --param seed=0 --param max_rows=360 \
      --param over_max_rows=subsample --calibrate-std \
      --out "$MODELS/${side}_phase2_${PHASE2_METHOD}.npz"
  done
}

teach() {  # side pose rho_mm start_deg tool_yaw_deg seed out.csv [more teach options]
  "$PIPELINE" teach "recipes/$1_housing.yaml" --out "$7" --pose "$2" \
    --set "$CALIBRATED" --set "cell.robot.params.scene.housing_pose=pose$2" --set "seed=$6" \
    --teach "offset_mm=$3" --teach n_points=24 --teach spacing_deg=15 --teach "start_deg=$4" \
    --teach "tool_yaw_deg=$5" "${@:8}"
}

data_files() {  # side -> the training CSVs, in training order
  for pose in "${POSES[@]}"; do
    for rho in "${RHOS_MM[@]}"; do
      echo "$TAUGHT/$1_pose${pose}_rho${rho}.csv"
    done
  done
}

if [ "$phase2_only" = 1 ]; then
  phase2_models
  exit 0
fi

if [ "$train_only" = 0 ]; then
  mkdir -p "$TAUGHT"
  for s in 0 1; do
    side=$([ $s = 0 ] && echo left || echo right)
    for pose in "${POSES[@]}"; do
      for i in 0 1 2; do
        k=$((pose * 3 + i))
        teach "$side" "$pose" "${RHOS_MM[$i]}" $((i * 5)) $((k * 40)) $((100 + 20 * s + k)) \
          "$TAUGHT/${side}_pose${pose}_rho${RHOS_MM[$i]}.csv"
      done
    done
  done
fi

for side in left right; do
  args=()
  for f in $(data_files "$side"); do args+=(--data "$f"); done
  # the contact plane z_c is searched within ±20 mm of the horn's bottom (60 mm below the sensor origin):
  # with near-vertical forces a free search drifts to the grid's end and mislabels steeper contacts
  # --calibrate-std: the std is widened until it holds on a dataset left out of the training (the MAD spread
  # of the taught residuals alone was exceeded 2x by 16-19 % of the errors on unseen poses / offsets)
  "$PIPELINE" train "${args[@]}" --method contact_gpr --param z_min_mm=40 --param z_max_mm=80 --param seed=0 \
    --calibrate-std --out "$MODELS/${side}_contact_gpr.npz"
done
# the model both recipes used before (right housing, Pose 0, ρ = 0.6 mm only; issue 6), kept as the baseline
"$PIPELINE" train --data "$MODELS/legacy/right_pose0_rho0.6.csv" --method contact_gpr \
  --out "$MODELS/legacy/right_pose0_contact_gpr.npz"

phase2_models

if [ "$heldout" = 1 ]; then
  mkdir -p "$HELDOUT"
  for s in 0 1; do
    side=$([ $s = 0 ] && echo left || echo right)
    for pose in "${POSES[@]}"; do
      for i in 0 1; do
        k=$((pose * 2 + i))
        teach "$side" "$pose" "${HELDOUT_RHOS_MM[$i]}" 7.5 $((20 + 55 * k)) $((200 + 20 * s + k)) \
          "$HELDOUT/${side}_pose${pose}_rho${HELDOUT_RHOS_MM[$i]}.csv"
      done
    done
  done
fi
if [ "$heldout" = 1 ]; then
  tests=()
  for f in "$HELDOUT"/*.csv; do tests+=(--test "$f"); done
  "$PIPELINE" evaluate --model "left=$MODELS/left_contact_gpr.npz" --model "right=$MODELS/right_contact_gpr.npz" \
    --model "legacy=$MODELS/legacy/right_pose0_contact_gpr.npz" "${tests[@]}" --json "$HELDOUT/scores.json"
fi
