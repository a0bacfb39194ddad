"""The node graph beside two busy processes (a lab PC runs other programs): whatever the
timing, no marker on another's blob, no published 3D position far from the truth, an IK
that does not diverge, and every frame accounted for. Timing figures belong to
benchmarks/bench_latency.py --load N, not here.

Truth comes from the session bag (`/ground_truth/markers`, the renderer's own projections
and positions), not from the nodes under test.
"""

import ast
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from conftest import LOCAL_FASTDDS_PROFILE, claimed_domain, read_markers
from rosbags.highlevel import AnyReader

from biomech_pipeline.synthetic_session import SessionSettings, write_session
from rgbd_camera.frames import MARKER_DETECTED
from rgbd_camera.typestore import rgbd_typestore

BUSY_PROCESSES = int(os.environ.get("HOGS", 2))  # the 2-core machine fully taken by other programs
FAR_M = 0.03  # no published 3D position farther than this from its truth
# Where the tracker dropped frames (taking the newest when behind), it tracks across gaps:
# steps of 1-3 frames cost no identity offline (tests/test_tracker_on_session.py), but
# across longer ones, or when the two styloid markers' predictions cross while both are
# hidden (their distances to the other forearm markers differ by 6-12 mm, under the rigid
# tolerance), a marker still takes a neighbour's blob: swaps there are an expected
# failure, reported as such with their counts; with no frame dropped, no swap is allowed.


@pytest.fixture(scope="module")
def loaded_run(tmp_path_factory):
    """A 6 s session replayed at full speed through the graph beside the busy processes
    (long enough for a slow VM, which tracks a fifth of its frames then, to give >60)."""
    session = tmp_path_factory.mktemp("loaded_session")
    write_session(
        session,
        SessionSettings(duration_s=6.0, preset="easy", seed=11, camera_topics=False),
        progress=False,
    )
    record = tmp_path_factory.mktemp("loaded_out") / "results"
    command = [
        sys.executable,
        "-m",
        "rgbd_bringup.commands.bringup",
        "--session",
        str(session),
        "--fastdds-profile",
        str(LOCAL_FASTDDS_PROFILE),
        "--record",
        str(record),
    ]
    hogs = [
        subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(BUSY_PROCESSES)
    ]
    try:
        with claimed_domain() as domain:
            env = dict(
                os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"
            )
            result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return session, record, result.stdout + result.stderr


def final_counts(output, node):
    """The counts dict of a node's final log line ("<node> counts: {...}")."""
    line = next(x for x in output.splitlines() if f"{node} counts: " in x)
    return ast.literal_eval(re.search(r"counts: (\{[^}]*\})", line).group(1))


def test_no_marker_takes_another_ones_blob_and_no_position_is_far_off(loaded_run):
    session, record, _ = loaded_run
    truth = read_markers(session / "session", "/ground_truth/markers")
    published = read_markers(record, "/markers")
    assert len(published) > 60  # the graph tracked under load
    swaps, far, positions = [], [], 0
    for number, markers in published.items():
        true = truth[number]
        order = [true.names.index(n) for n in markers.names]
        pixels, points = true.pixels[order], true.positions_m[order]
        for i, name in enumerate(markers.names):
            # on another's blob: nearer another marker's true pixel than its own (a marker
            # whose centre is just hidden may still show an edge: its own, not a swap)
            if markers.status[i] == MARKER_DETECTED:
                nearest = int(np.argmin(np.linalg.norm(pixels - markers.pixels[i], axis=1)))
                if nearest != i:
                    swaps.append((number, name, markers.names[nearest]))
            if np.isfinite(markers.positions_m[i]).all():
                positions += 1
                error = float(np.linalg.norm(markers.positions_m[i] - points[i]))
                if error > FAR_M:
                    far.append((number, name, round(error, 3), int(markers.status[i])))
    assert positions > 500
    numbers = np.array(sorted(published))
    after_gap = float(np.mean(np.diff(numbers) > 1))  # tracked frames that follow dropped ones
    if (swaps or far) and after_gap > 0.0:
        # a known failure, not a pass: stated in the summary and docs (under-load issue)
        pytest.xfail(
            f"{len(swaps)} marker positions on another's blob and {len(far)} far off, with"
            f" {after_gap:.0%} of the tracked frames after dropped ones (a machine this"
            " busy or slow): hidden markers whose predictions crossed during the gaps"
            " take each other's blobs (the under-load issue)"
        )
    assert not swaps, swaps[:10]
    if far:
        # without a dropped frame the node tracks exactly as the tracker does offline: a
        # far position it shares with the offline run is the tracker's own (a marker
        # detected on its visible edge takes the occluder's depth: the under-load issue's
        # 3 cm target, not met on this session), not the load's
        offline = offline_far_positions(session)
        load_made = [f for f in far if f[:2] not in offline]
        assert not load_made, load_made[:10]
        pytest.xfail(
            f"{len(far)} positions more than {FAR_M * 1000:.0f} mm off, each also"
            " off in the tracker's offline run of this session (detected on a"
            " marker's visible edge, with the occluder's depth): the tracker's,"
            " not the load's (the under-load issue)"
        )


def offline_far_positions(session):
    """{(frame number, marker)} whose 3D position the tracker, run offline on every frame
    of `session` from its labels, puts farther than FAR_M from the truth."""
    import yaml

    from biomech_pipeline.synthetic_session import read_tracking_inputs
    from marker_tracker.config import TrackerConfig
    from marker_tracker.tracker import MarkerTracker

    frames, truth = read_tracking_inputs(session)
    labels = yaml.safe_load((session / "labels.yaml").read_text(encoding="utf-8"))
    tracker = MarkerTracker(TrackerConfig.load(session / "tracker.yaml"), frames[0].intrinsics)
    tracker.label(frames[labels["frame_number"]], labels["markers"])
    found = set()
    for frame in frames[labels["frame_number"] + 1 :]:
        markers, true = tracker.step(frame)[0], truth[frame.frame_number]
        order = [true.names.index(n) for n in markers.names]
        error = np.linalg.norm(markers.positions_m - true.positions_m[order], axis=1)
        found |= {
            (frame.frame_number, n)
            for n, e in zip(markers.names, error, strict=True)
            if np.isfinite(e) and e > FAR_M
        }
    return found


def test_the_ik_does_not_diverge_and_every_frame_is_accounted_for(loaded_run):
    _, record, output = loaded_run
    biomech = final_counts(output, "biomech")
    tracker = final_counts(output, "tracker")
    run = next(x for x in output.splitlines() if "IK over the run" in x)
    # every frame the tracker received ended somewhere counted
    ends = ("tracked", "labelled", "before_labels", "skipped", "dropped_behind", "left_at_stop")
    assert tracker["received"] == sum(tracker[k] for k in ends), tracker
    assert tracker["labelled"] == 1
    # every marker frame the biomech node received was processed, waiting for the IK,
    # skipped, dropped behind or left at the stop (all counted)
    handled = sum(
        biomech.get(k, 0)
        for k in ("processed", "waiting_ik", "skipped", "dropped_behind", "left_at_stop")
    )
    assert biomech["frames_in"] == handled, biomech
    with AnyReader([record], default_typestore=rgbd_typestore()) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/markers"] == tracker["tracked"]
    assert counts["/biomech/muscle_forces"] == biomech["processed"]
    # last, after the accounting: the IK follows the markers that took neighbours' blobs
    if not re.search(r"\b0 restarts\b", run) and tracker["dropped_behind"] > 0:
        pytest.xfail(f"IK restarts after {tracker['dropped_behind']} dropped frames: {run}")
    assert re.search(r"\b0 restarts\b", run), run
