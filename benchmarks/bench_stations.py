"""Benchmark: several stations side by side on one DDS domain, each a namespaced graph.

For each station count (default 1, then 2), as many synthetic sessions (different subjects
and seeds) are replayed at the same time, each through its own graph
(`rgbd_bringup.commands.bringup --session S --namespace stationK --record R --restamp`), on one ROS
domain over loopback. From every station's recorded bag: the latency of its markers and
muscle forces (the recorder's receive time minus the frame's stamp, which the player set to
its playback time) and the share of the session's frames after the labelled one that it
tracked. Several runs; median
and p95 ms over every frame of every station. One station is the baseline the others are
read against: on a machine with fewer cores than stations x 2, the graphs share the CPU.

Usage (environment sourced):
    python benchmarks/bench_stations.py [--stations 1,2] [--runs 3] [--duration 6] [--rate 1]
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml
from machine import describe

WORKSPACE = Path(__file__).resolve().parents[1]
LOCAL_PROFILE = WORKSPACE / "src" / "rgbd_bringup" / "config" / "fastdds_shm_localhost.xml"
MEASURED = ("markers", "biomech/muscle_forces")
RATE_HZ = 60.0  # the synthetic camera's


def subject(index: int) -> object:
    """A subject per station: every segment 0.96, 1.04, 0.98 or 1.02 of the default model."""
    from biomech_pipeline.model_builder import SegmentScales

    factor = (0.96, 1.04, 0.98, 1.02)[index % 4]
    return SegmentScales(
        thorax=factor, clavicle=factor, scapula=factor, humerus=factor, forearm=factor
    )


def latencies_ms(bag: Path, topic: str) -> np.ndarray:
    """Receive time minus stamp (ms) of every message of `topic` in `bag`."""
    from rosbags.highlevel import AnyReader

    from rgbd_camera import conversions as conv
    from rgbd_camera.typestore import rgbd_typestore

    values = []
    with AnyReader([bag], default_typestore=rgbd_typestore()) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        for connection, time_ns, raw in reader.messages(connections=connections):
            stamp = conv.stamp_from_msg(reader.deserialize(raw, connection.msgtype))
            values.append((time_ns - stamp) / 1e6)
    return np.array(values)


def run_stations(sessions: list[Path], rate: float, domain: int) -> list[dict[str, np.ndarray]]:
    """All `sessions` at once, one namespaced graph each; per station {topic: latencies}."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    with tempfile.TemporaryDirectory() as folder:
        records = [Path(folder) / f"station{k + 1}" for k in range(len(sessions))]
        processes = [
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "rgbd_bringup.commands.bringup",
                    "--session",
                    str(session),
                    "--namespace",
                    record.name,
                    "--record",
                    str(record),
                    "--restamp",
                    "--rate",
                    str(rate),
                    "--quiet",
                    "--fastdds-profile",
                    str(LOCAL_PROFILE),
                ],
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
            for session, record in zip(sessions, records, strict=True)
        ]
        outputs = [p.communicate(timeout=900)[0] for p in processes]
        for process, output in zip(processes, outputs, strict=True):
            if process.returncode != 0:
                raise RuntimeError(f"a station's bring-up failed:\n{output[-3000:]}")
        return [{t: latencies_ms(r, f"/{r.name}/{t}") for t in MEASURED} for r in records]


def main() -> None:
    """Run and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stations", default="1,2", help="station counts to run, e.g. 1,2,3")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--duration", type=float, default=6.0, help="session length (s)")
    parser.add_argument("--rate", type=float, default=1.0, help="replay speed factor")
    args = parser.parse_args()
    counts = [int(n) for n in args.stations.split(",")]
    from biomech_pipeline.synthetic_session import SessionSettings, write_session

    print(describe())
    print(
        f"sessions: {args.duration} s easy, 848x480 @ 60 Hz, replayed at {args.rate}x;"
        f" {args.runs} runs per station count\n"
    )
    print(
        f"{'stations':>8s} {'topic':24s} {'n':>6s} {'median ms':>10s} {'p95 ms':>8s}"
        f" {'tracked (worst station)':>24s}"
    )
    with tempfile.TemporaryDirectory() as folder:
        sessions = []
        for k in range(max(counts)):
            session = Path(folder) / f"session{k + 1}"
            write_session(
                session,
                SessionSettings(
                    duration_s=args.duration,
                    preset="easy",
                    seed=40 + k,
                    camera_topics=False,
                    subject_scales=subject(k),
                ),
                progress=False,
            )
            sessions.append(session)
        frames = round(args.duration * RATE_HZ)
        labelled = [
            yaml.safe_load((s / "labels.yaml").read_text(encoding="utf-8"))["frame_number"]
            for s in sessions
        ]
        for count in counts:
            merged: dict[str, list[np.ndarray]] = {t: [] for t in MEASURED}
            worst = 1.0
            for _ in range(args.runs):
                stations = run_stations(sessions[:count], args.rate, random.randint(1, 100))
                for station, first in zip(stations, labelled, strict=False):
                    for topic, values in station.items():
                        merged[topic].append(values)
                    worst = min(worst, station["markers"].size / (frames - first - 1))
            for topic, parts in merged.items():
                v = np.concatenate(parts)
                print(
                    f"{count:8d} {topic:24s} {v.size:6d} {np.median(v):10.2f}"
                    f" {np.percentile(v, 95):8.2f} {100 * worst:23.0f}%"
                )


if __name__ == "__main__":
    main()
