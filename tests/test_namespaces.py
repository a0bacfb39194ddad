"""Two stations on one DDS domain: two namespaced graphs side by side, no cross-talk.

Two synthetic sessions (two subjects of different build, two cameras' noise) are replayed
at the same time through two graphs, `bringup --namespace station1` and `--namespace
station2`, on one ROS domain over loopback, each recording its outputs. Each bag must hold
exactly its station's topics, one marker frame per frame of its own session, positions
near its own subject's ground truth and not near the other's. (Their latency side by side
is measured by benchmarks/bench_stations.py, not here.)
"""

import os
import subprocess
import sys

import numpy as np
import pytest
import yaml
from conftest import LOCAL_FASTDDS_PROFILE, claimed_domain, read_markers
from rosbags.highlevel import AnyReader

from biomech_pipeline.model_builder import SegmentScales
from biomech_pipeline.synthetic_session import SessionSettings, write_session
from rgbd_camera.frames import MARKER_DETECTED
from rgbd_camera.typestore import rgbd_typestore

RATE = 0.25  # both graphs track every frame on a 2-core machine (one graph alone: 0.25 too)
MIN_TRACKED_SHARE = 0.9
BIG = SegmentScales(thorax=1.08, clavicle=1.08, scapula=1.08, humerus=1.08, forearm=1.08)
SMALL = SegmentScales(thorax=0.95, clavicle=0.95, scapula=0.95, humerus=0.95, forearm=0.95)
STATIONS = {
    "station1": SessionSettings(
        duration_s=2.0, preset="easy", seed=31, camera_topics=False, subject_scales=BIG
    ),
    "station2": SessionSettings(
        duration_s=2.0, preset="easy", seed=32, camera_topics=False, subject_scales=SMALL
    ),
}
OUTPUTS = (
    "markers",
    "tracker/timing",
    "emg/activation",
    "biomech/joint_states",
    "biomech/kinematics",
    "biomech/joint_torques",
    "biomech/muscle_forces",
    "biomech/timing",
)
OWN_MM = 10.0  # a detected marker's median distance to its own truth stays under this
OTHER_MM = 20.0  # and to the other subject's truth over this (they differ by centimetres)


def bag_topics(bag):
    with AnyReader([bag], default_typestore=rgbd_typestore()) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


@pytest.fixture(scope="module")
def stations(tmp_path_factory):
    """Both graphs run at once on one domain; {station: (session folder, recorded bag)}."""
    runs = {}
    for station, settings in STATIONS.items():
        session = tmp_path_factory.mktemp(f"{station}_session")
        write_session(session, settings, progress=False)
        runs[station] = (session, tmp_path_factory.mktemp(f"{station}_out") / "results")
    with claimed_domain() as domain:
        env = dict(
            os.environ,
            ROS_DOMAIN_ID=str(domain),
            ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
            ROS_PYTHON_CHECK_FIELDS="1",
            PYTHONUNBUFFERED="1",
        )
        processes = {
            station: subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "rgbd_bringup.commands.bringup",
                    "--session",
                    str(session),
                    "--namespace",
                    station,
                    "--record",
                    str(record),
                    "--rate",
                    str(RATE),
                    "--fastdds-profile",
                    str(LOCAL_FASTDDS_PROFILE),
                ],
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
            for station, (session, record) in runs.items()
        }
        outputs = {station: p.communicate(timeout=300)[0] for station, p in processes.items()}
    for station, process in processes.items():
        assert process.returncode == 0, f"{station}:\n{outputs[station][-3000:]}"
    return runs


def truth(session):
    """{frame number: {marker name: position (m)}} of a session's ground truth."""
    table = read_markers(session / "session", "/ground_truth/markers")
    return {n: dict(zip(m.names, m.positions_m, strict=True)) for n, m in table.items()}


def test_each_station_records_exactly_its_own_topics(stations):
    for station, (_, record) in stations.items():
        counts = bag_topics(record)
        assert set(counts) == {f"/{station}/{name}" for name in OUTPUTS}, sorted(counts)
        assert all(counts.values()), counts


def test_each_station_tracks_its_own_session_and_nothing_of_the_other(stations):
    sessions = {station: session for station, (session, _) in stations.items()}
    truths = {station: truth(session) for station, session in sessions.items()}
    for station, (session, record) in stations.items():
        other = next(s for s in stations if s != station)
        labelled = yaml.safe_load((session / "labels.yaml").read_text(encoding="utf-8"))
        expected = [n for n in truths[station] if n > labelled["frame_number"]]
        markers = read_markers(record, f"/{station}/markers")
        assert set(markers) <= set(expected), station  # only its own session's frames
        assert len(markers) >= MIN_TRACKED_SHARE * len(expected), (station, len(markers))
        own, foreign = [], []
        for number, frame in markers.items():
            for name, position, status in zip(
                frame.names, frame.positions_m, frame.status, strict=True
            ):
                if status == MARKER_DETECTED and number in truths[other]:
                    own.append(np.linalg.norm(position - truths[station][number][name]))
                    foreign.append(np.linalg.norm(position - truths[other][number][name]))
        assert own, station
        assert 1000 * np.median(own) < OWN_MM, (station, 1000 * np.median(own))
        assert 1000 * np.median(foreign) > OTHER_MM, (station, 1000 * np.median(foreign))


def test_the_biomech_outputs_of_a_station_come_from_its_own_markers(stations):
    for station, (_, record) in stations.items():
        with AnyReader([record], default_typestore=rgbd_typestore()) as reader:
            frames = {}
            for connection, _, raw in reader.messages():
                msg = reader.deserialize(raw, connection.msgtype)
                if hasattr(msg, "frame_number"):
                    frames.setdefault(connection.topic, set()).add(int(msg.frame_number))
        forces = frames[f"/{station}/biomech/muscle_forces"]
        assert forces and forces <= frames[f"/{station}/markers"], station
