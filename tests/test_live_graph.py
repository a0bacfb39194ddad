"""The live system for a minute: the camera test double -> tracker -> biomech, emg -> recorder.

`python -m rgbd_bringup.commands.bringup --live` with the camera node as a camera
test double (`--camera-source synthetic --camera-path SESSION_BAG`: a recorded
session's frames looped at 60 Hz, stamped when published), and the lab's EMG
and force-sensor drivers played by `rgbd_camera player` (the session's
`/emg/raw` and `/pedal/wrench`, looped, restamped). It runs for 60 s, then gets
Ctrl-C. Expected counts come from the nodes' own final counts and from the
camera's published count, not from the code under test's outputs.
"""

from __future__ import annotations

import re
import shlex
import sys
import time

import pytest
from conftest import (
    LOCAL_FASTDDS_PROFILE,
    WORKSPACE,
    Server,
    claimed_domain,
    installed_executable,
    ros_processes,
)
from rosbags.highlevel import AnyReader

from biomech_pipeline.synthetic_session import SessionSettings, write_session
from rgbd_camera.topics import SESSION_OUTPUTS, in_root
from rgbd_camera.typestore import rgbd_typestore

RUN_S = 60.0
# A D455 rate that a slow 2-core VM holds with the whole graph beside the camera: this test
# checks what the live graph does, not how fast (at 60 Hz one VM with 20 % of its CPU taken
# by its host tracked 29 % of the frames; speed is bench_latency's, docs/performance.md)
CAMERA_HZ = 15.0
# The camera double must hold its rate (a 2-core machine running five nodes beside it)...
MIN_RATE_SHARE = 0.9
# ...and the tracker must track this share of its frames after the labelled one.
MIN_TRACKED_SHARE = 0.9


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """4 s: four whole crank cycles, so the looped motion has no jump at the seam."""
    out = tmp_path_factory.mktemp("live_session")
    write_session(
        out,
        SessionSettings(duration_s=4.0, preset="easy", seed=5, camera_topics=False),
        progress=False,
    )
    return out


def final_counts(output: str, node: str) -> dict[str, int]:
    """The `{...}` counts a node logs at shutdown (`[node]: node counts: {...}`)."""
    found = re.search(rf"\[{node}\]: {node} counts: (\{{[^}}]*\}})", output)
    assert found, f"no final counts of {node}:\n{output[-3000:]}"
    return {k: int(v) for k, v in re.findall(r"'(\w+)': (\d+)", found.group(1))}


@pytest.fixture(scope="module")
def live_run(session, tmp_path_factory):
    """One minute of the live graph: (exit code, bring-up output, recording, labelled frame
    number, ROS domain)."""
    with claimed_domain() as domain:
        return one_minute(session, tmp_path_factory, domain)


def one_minute(session, tmp_path_factory, domain):
    """The live run of `live_run` on `domain`."""
    import os

    env = dict(
        os.environ,
        ROS_DOMAIN_ID=str(domain),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_PYTHON_CHECK_FIELDS="1",
        PYTHONUNBUFFERED="1",
        FASTRTPS_DEFAULT_PROFILES_FILE=str(LOCAL_FASTDDS_PROFILE),
    )
    record = tmp_path_factory.mktemp("live_out") / "results"
    bringup = Server(
        "exec "
        + shlex.join(
            [
                sys.executable,
                "-m",
                "rgbd_bringup.commands.bringup",
                "--live",
                "--tracker-config",
                str(session / "tracker.yaml"),
                "--labels",
                str(session / "labels.yaml"),
                "--mapping",
                str(session / "mapping.yaml"),
                "--camera-source",
                "synthetic",
                "--camera-path",
                str(session / "session"),
                "--camera-rate",
                str(CAMERA_HZ),
                "--record",
                str(record),
            ]
        ),
        WORKSPACE,
        env,
    )
    drivers = None
    try:
        bringup.wait_for(r"\[camera\]: camera source synthetic", 120.0)
        player = installed_executable("rgbd_camera", "player")
        drivers = Server(
            "exec "
            + shlex.join(
                [
                    str(player),
                    "--ros-args",
                    "-p",
                    f"bag:={session / 'session'}",
                    "-p",
                    "topics:=[/emg/raw,/pedal/wrench]",
                    "-p",
                    "loop:=true",
                    "-p",
                    "restamp:=true",
                ]
            ),
            WORKSPACE,
            env,
        )
        time.sleep(RUN_S)
    finally:
        if drivers is not None:
            drivers.interrupt()
        code = bringup.interrupt(timeout_s=90.0)
    labels = (session / "labels.yaml").read_text(encoding="utf-8")
    labelled = int(re.search(r"frame_number: (\d+)", labels).group(1))
    return code, bringup.output, record, labelled, domain


def recorded(record):
    """{topic: [message]} of the recording."""
    out = {}
    with AnyReader([record], default_typestore=rgbd_typestore()) as reader:
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            out.setdefault(connection.topic, []).append(msg)
    return out


def test_the_live_graph_stops_cleanly_on_ctrl_c(live_run):
    code, output, _, _, domain = live_run
    assert code == 0, output[-4000:]
    for node in ("camera", "tracker", "biomech", "emg"):
        final_counts(output, node)  # every node reached its shutdown
    assert "closed " in output  # the recorder closed its bag
    assert not ros_processes(domain)


def test_the_camera_test_double_holds_the_camera_rate(live_run):
    _, output, _, _, _ = live_run
    published = final_counts(output, "camera")["published"]
    assert published >= MIN_RATE_SHARE * RUN_S * CAMERA_HZ, published


def test_every_tracked_frame_is_recorded_and_counts_add_up(live_run):
    _, output, record, labelled, _ = live_run
    camera, tracker = final_counts(output, "camera"), final_counts(output, "tracker")
    outputs = recorded(record)
    assert set(outputs) == {in_root(t) for t in SESSION_OUTPUTS}, sorted(outputs)
    markers = outputs["/markers"]
    # the tracker received what the camera published, but for frames lost in transit
    assert tracker["received"] + tracker["camera_gaps"] >= camera["published"] - 5
    assert len(markers) == tracker["tracked"]  # the recorder lost nothing
    assert len(outputs["/tracker/timing"]) == len(markers)
    after_labels = camera["published"] - labelled - 1
    assert len(markers) >= MIN_TRACKED_SHARE * after_labels, (len(markers), after_labels)
    numbers = [int(m.frame_number) for m in markers]
    assert numbers == sorted(set(numbers))  # one output per frame, in order, across the loops
    assert numbers[-1] > 4 * 60  # tracking went on past the first pass of the 4 s session


def test_biomech_and_emg_outputs_follow(live_run):
    _, output, record, _, _ = live_run
    biomech, emg = final_counts(output, "biomech"), final_counts(output, "emg")
    outputs = recorded(record)
    for topic in (
        "/biomech/joint_states",
        "/biomech/kinematics",
        "/biomech/joint_torques",
        "/biomech/muscle_forces",
        "/biomech/timing",
    ):
        assert len(outputs[topic]) == biomech["processed"], topic
    # every marker frame reached the node, and each is accounted for: the IK starts at once,
    # frames the pipeline fell too far behind to work on are dropped and counted
    assert biomech["frames_in"] >= len(outputs["/markers"]) - 3
    assert biomech["frames_in"] == sum(
        biomech[k] for k in ("processed", "waiting_ik", "skipped", "dropped_behind", "left_at_stop")
    )
    assert biomech["waiting_ik"] <= 3 and biomech["skipped"] == 0
    assert biomech["dropped_behind"] <= 0.02 * biomech["frames_in"], biomech
    assert len(outputs["/emg/activation"]) == emg["published"] > 0
    # the IK's state every 10 s, and over the run at shutdown
    periods = re.findall(r"\[biomech\]: IK over (\d+) frames: marker residual ([\d.]+) mm", output)
    assert len(periods) >= 4 and all(float(mm) < 20.0 for _, mm in periods), periods
    assert sum(int(n) for n, _ in periods) <= biomech["processed"]
    assert re.search(r"IK over the run: marker residual [\d.]+ mm median", output)
    for msg in outputs["/biomech/muscle_forces"]:
        assert all(0.0 <= a <= 1.0 for a in msg.activation)


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--camera-source", "realsense"], "--live needs --tracker-config"),
        (["--tracker-config", "missing.yaml"], "not found: --tracker-config missing.yaml"),
        (["--tracker-config", "{tracker}", "--labels", "nolabels.yaml"], "--labels nolabels.yaml"),
        (["--tracker-config", "{tracker}", "--camera-source", "kinect"], "camera: source 'kinect'"),
        (["--tracker-config", "{tracker}", "--camera-source", "folder"], "needs 'path'"),
        (["--tracker-config", "{tracker}", "--camera-path", "{tracker}"], "takes no 'path'"),
    ],
)
def test_live_arguments_are_checked_before_any_node_starts(session, arguments, message, ros_env):
    import subprocess

    arguments = [a.format(tracker=session / "tracker.yaml") for a in arguments]
    result = subprocess.run(
        [sys.executable, "-m", "rgbd_bringup.commands.bringup", "--live", *arguments],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2, result.stderr
    assert message in result.stderr
    assert "[biomech]" not in result.stdout  # no node was started


def test_parameter_values_reach_rcl_as_typed_and_unset_ones_not_at_all():
    from rgbd_bringup.graph import NodeSpec, ros_value

    assert ros_value("") == "''" and ros_value("true") == "'true'" and ros_value("1") == "'1'"
    assert ros_value("it's") == "'it''s'"  # YAML's quote escape
    assert ros_value(["/a", "b"]) == "['/a','b']" and ros_value(True) == "true"
    assert ros_value(2.5) == "2.5" and ros_value(3) == "3"
    command = NodeSpec("rgbd_camera", "camera", {"source": "realsense", "path": None}).command()
    assert "source:='realsense'" in command
    assert not any(part.startswith("path:=") for part in command)
