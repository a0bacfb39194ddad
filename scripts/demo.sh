#!/usr/bin/env bash
# `make demo` (called after setup): the whole system on a synthetic session.
#
# 1. synthesize a hand-cycling session with ground truth (out/demo/session);
# 2. replay it through the real node graph with the pip-only bring-up
#    (player -> tracker -> biomech, emg; each node its own process; live
#    stamps), recording every output (out/demo/results/graph);
# 3. run the pipeline on the reference C3D markers (out/demo/results/reference);
# 4. validate the recorded run against the reference and the ground truth
#    (out/demo/report: report.md, figures, metrics.json, CSV) and print the summary.
# All ROS traffic stays on loopback (LOCALHOST discovery, a random domain).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
# shellcheck source=/dev/null
source scripts/ros_env.sh
ros_env_workspace
ros_env_isolate

OUT=out/demo
DURATION=${DEMO_DURATION_S:-8}
rm -rf "$OUT"
mkdir -p "$OUT/results"
echo "[demo] 1/4 synthesizing a ${DURATION} s hand-cycling session (60 RPM, 30 W, easy preset)"
python -m biomech_pipeline.simulate --out "$OUT/session" --duration "$DURATION" --preset easy \
    --seed 1 --no-camera-topics
echo "[demo] 2/4 replaying it through the node graph (player, tracker, biomech, emg, recorder)"
python -m biomech_pipeline.bringup --session "$OUT/session" --record "$OUT/results/graph" \
    --restamp --fastdds-profile config/fastdds_shm_localhost.xml --quiet
START_NS=$(python -c "import json, sys; print(json.load(open(sys.argv[1]))['start_ns'])" \
    "$OUT/session/session.json")
echo "[demo] 3/4 the same pipeline on the reference C3D markers (120 Hz, EMG-informed)"
python -m biomech_pipeline.analyze "$OUT/session/reference.c3d" --out "$OUT/results/reference" \
    --start-ns "$START_NS" --mapping "$OUT/session/mapping.yaml" --force-channels Fx,Fy,Fz \
    --mvc-c3d "$OUT/session/mvc_1.c3d" "$OUT/session/mvc_2.c3d" --quiet
echo "[demo] 4/4 validation against the reference and the ground truth"
python -m biomech_pipeline.validate "$OUT/results/graph" --session "$OUT/session" \
    --out "$OUT/report" --reference-results "$OUT/results/reference" --summary
