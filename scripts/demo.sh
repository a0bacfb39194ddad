#!/usr/bin/env bash
# `make demo` (called after setup): the whole system on a synthetic session.
#
# 1. synthesize a hand-cycling session with ground truth (out/demo/session), its
#    subject scaled away from the generic model;
# 2. scale one model per method: RGBD (the tracker on the camera's 1 s calibration
#    motion; also from its static trial, the paper's way, for the scaling table: one pose
#    keeps each marker's centroid bias in it), minimal and redundant reference marker
#    sets (static.c3d);
# 3. replay the session through the real node graph with the pip-only bring-up
#    (player -> tracker -> biomech, emg; each node its own process; live
#    stamps; the RGBD-scaled model), recording every output (out/demo/results/graph);
# 4. run the pipeline on the reference C3D markers with the minimal and the
#    redundant marker sets (out/demo/results/{minimal,redundant});
# 5. validate the recorded run against the reference, the other runs and the ground
#    truth (out/demo/report: report.md, figures, metrics.json, CSV); print the summary.
# All ROS traffic stays on loopback (LOCALHOST discovery, a random domain).
# Environment: DEMO_DURATION_S (default 8), DEMO_OUT (default out/demo; emptied first),
# DEMO_LOAD (default 0): that many busy processes (`while 1: pass`) run beside the node
# graph of step 3, as other programs on a lab PC would, stopped when it ends.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
# shellcheck source=/dev/null
source scripts/ros_env.sh
ros_env_workspace
ros_env_isolate

OUT=${DEMO_OUT:-out/demo}
DURATION=${DEMO_DURATION_S:-8}
rm -rf "$OUT"
mkdir -p "$OUT/results"
S="$OUT/session"
R="$OUT/results"
echo "[demo] 1/5 synthesizing a ${DURATION} s hand-cycling session (60 RPM, 30 W, easy preset)"
python -m biomech_pipeline.commands.simulate --out "$S" --duration "$DURATION" --preset easy \
    --seed 1 --no-camera-topics \
    --subject-scales thorax=1.04,thorax_depth=0.97,clavicle=1.07,scapula=1.05,humerus=0.96,forearm=1.03
json_field() { python -c "import json, sys; print(json.load(open(sys.argv[1]))[sys.argv[2]])" "$@"; }
START_NS=$(json_field "$S/session.json" start_ns)
CALIPER=$(json_field "$S/session.json" caliper_c7_manubrium_m)
echo "[demo] 2/5 scaling: RGBD calibration motion and static trial (tracked), minimal and redundant reference sets"
for TRIAL in calibration static; do
    python -m marker_tracker.commands.track "$S/${TRIAL}_rgbd" --config "$S/tracker.yaml" \
        --labels "$S/${TRIAL}_labels.yaml" --out "$R/${TRIAL}_rgbd_markers" --quiet
done
python -m biomech_pipeline.commands.scale "$R/calibration_rgbd_markers" --mapping "$S/mapping.yaml" \
    --c7-manubrium "$CALIPER" --out "$R/scaling/rgbd" --quiet
python -m biomech_pipeline.commands.scale "$R/static_rgbd_markers" --mapping "$S/mapping.yaml" \
    --c7-manubrium "$CALIPER" --out "$R/scaling/rgbd_static" --quiet
python -m biomech_pipeline.commands.scale "$S/static.c3d" --mapping "$S/mapping.yaml" \
    --c7-manubrium "$CALIPER" --out "$R/scaling/minimal" --quiet
python -m biomech_pipeline.commands.scale "$S/static.c3d" --mapping "$S/mapping_redundant.yaml" \
    --out "$R/scaling/redundant" --quiet
LOAD=${DEMO_LOAD:-0}
HOGS=()
stop_hogs() { ((${#HOGS[@]})) && kill "${HOGS[@]}" 2>/dev/null; HOGS=(); }
trap stop_hogs EXIT
for ((k = 0; k < LOAD; k++)); do
    python -c 'while 1: pass' &
    HOGS+=($!)
done
echo "[demo] 3/5 replaying it through the node graph (player, tracker, biomech, emg, recorder)" \
    "$( ((LOAD)) && echo "beside $LOAD busy processes")"
python -m rgbd_bringup.commands.bringup --session "$S" --mapping "$R/scaling/rgbd/mapping.yaml" \
    --record "$R/graph" --restamp --fastdds-profile src/rgbd_bringup/config/fastdds_shm_localhost.xml --quiet
stop_hogs
echo "[demo] 4/5 the same pipeline on the reference C3D markers (120 Hz, EMG-informed)"
for SET in minimal redundant; do
    python -m biomech_pipeline.commands.analyze "$S/reference.c3d" --out "$R/$SET" \
        --start-ns "$START_NS" --mapping "$R/scaling/$SET/mapping.yaml" --force-channels Fx,Fy,Fz \
        --mvc-c3d "$S/mvc_1.c3d" "$S/mvc_2.c3d" --quiet
done
echo "[demo] 5/5 validation against the reference, the other runs and the ground truth"
python -m biomech_pipeline.commands.validate "$R/graph" --session "$S" --out "$OUT/report" \
    --run minimal="$R/minimal" --run redundant="$R/redundant" \
    --scaling rgbd="$R/scaling/rgbd" --scaling "rgbd static=$R/scaling/rgbd_static" \
    --scaling minimal="$R/scaling/minimal" --scaling redundant="$R/scaling/redundant" --summary
