#!/usr/bin/env bash
# `make demo`: runs the main job as far as it is built (called after setup).
#
# The full demo (ARCHITECTURE.md §6) synthesizes a hand-cycling session,
# replays it through the real node graph (player -> tracker -> biomech, emg),
# records the outputs, validates them and writes out/demo/. Built so far:
# the session synthesis and the offline musculoskeletal pipeline, which this
# runs on the session's reference C3D and on its ground-truth camera markers.
# The stages that do not exist yet are named; nothing is made up.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
# shellcheck source=/dev/null
source scripts/ros_env.sh
ros_env_workspace
ros_env_isolate

OUT=out/demo
DURATION=${DEMO_DURATION_S:-6}
rm -rf "$OUT"
mkdir -p "$OUT/results"
echo "[demo] synthesizing a ${DURATION} s hand-cycling session (60 RPM, 30 W, easy preset)"
python -m biomech_pipeline.simulate --out "$OUT/session" --duration "$DURATION" --preset easy \
    --seed 1
START_NS=$(python -c "import json, sys; print(json.load(open(sys.argv[1]))['start_ns'])" \
    "$OUT/session/session.json")
echo "[demo] musculoskeletal analysis of the reference C3D (120 Hz, EMG-informed)"
python -m biomech_pipeline.analyze "$OUT/session/reference.c3d" --out "$OUT/results/reference" \
    --start-ns "$START_NS" \
    --mapping "$OUT/session/mapping.yaml" --force-channels Fx,Fy,Fz \
    --mvc-c3d "$OUT/session/mvc_1.c3d" "$OUT/session/mvc_2.c3d" --quiet
echo "[demo] musculoskeletal analysis of the true camera-frame markers of the bag (60 Hz)"
python -m biomech_pipeline.analyze "$OUT/session/session" --out "$OUT/results/camera_truth" \
    --mapping "$OUT/session/mapping.yaml" --markers-topic /ground_truth/markers --quiet
echo "[demo] marker tracking of the RGBD frames (labels of frame 0 from labels.yaml)"
python -m marker_tracker.track "$OUT/session/session" --config "$OUT/session/tracker.yaml" \
    --labels "$OUT/session/labels.yaml" --out "$OUT/results/tracked" --quiet
echo "[demo] musculoskeletal analysis of the tracked markers"
python -m biomech_pipeline.analyze "$OUT/results/tracked" --out "$OUT/results/rgbd" \
    --mapping "$OUT/session/mapping.yaml" --quiet
python scripts/demo_summary.py "$OUT"
