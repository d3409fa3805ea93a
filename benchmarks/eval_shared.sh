#!/usr/bin/env bash
# `salientvo eval` over the four shared real sequences (../shared/data/sequences: TartanAir
# hospital P000, KITTI 06 frames 0-50, EuRoC V1_01_easy first 95 frames, TUM fr3
# long_office_household 17 frames), each passed as one sequence folder (--root), with
#   * the odometry: $WEIGHTS if set, else the preset's default (the shipped model for the cpu
#     preset; a seeded random network for a preset without shipped weights), and
#   * the constant-pose baseline (every frame at the identity), scored by the same code;
# then prints one markdown table of both (benchmarks/eval_shared_table.py).
#
#   benchmarks/eval_shared.sh [OUT_DIR]        (default out/eval_shared)
#   WEIGHTS=weights.safetensors TRIALS=3 PRESET=cpu benchmarks/eval_shared.sh
#
# Finished runs are kept (an interrupted run resumes); a changed setting needs a new OUT_DIR.
set -euo pipefail
cd "$(dirname "$0")/.."

DATA=${DATA:-../shared/data/sequences}
OUT=${1:-out/eval_shared}
TRIALS=${TRIALS:-3}
PRESET=${PRESET:-cpu}
weights=()
if [[ -n "${WEIGHTS:-}" ]]; then weights=(--weights "$WEIGHTS"); fi

if [[ ! -d "$DATA" ]]; then
    echo "eval_shared.sh: $DATA not found (the shared real sequences); set DATA=..." >&2
    exit 2
fi

# dataset  sequence folder (as --root)                    results name
SEQUENCES=(
    "tartanair tartanair_hospital_p000                    tartanair_hospital_p000"
    "kitti     kitti_odometry_06_first51/sequences/06     kitti_06_first51"
    "euroc     euroc_v1_01_easy_first95                   euroc_v1_01_easy_first95"
    "tum       tum_fr3_long_office_household_17           tum_fr3_long_office_household_17"
)

for entry in "${SEQUENCES[@]}"; do
    read -r dataset folder name <<<"$entry"
    salientvo eval --dataset "$dataset" --root "$DATA/$folder" --trials "$TRIALS" \
        --preset "$PRESET" "${weights[@]}" --out "$OUT/odometry/$name"
    salientvo eval --dataset "$dataset" --root "$DATA/$folder" --method constant-pose \
        --out "$OUT/constant-pose/$name"
done

python benchmarks/eval_shared_table.py "$OUT"
