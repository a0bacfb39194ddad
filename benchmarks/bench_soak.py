"""Soak benchmark: the live graph recording everything for minutes, messages sent against
written, and the memory of every node at the start and at the end.

Brings the live graph up (`rgbd_bringup.commands.bringup --live`: the camera node as a
synthetic camera looping a recorded session's frames at 60 Hz, the tracker, biomech, EMG
and recorder nodes) with a player looping the session's EMG and force topics, for
--minutes, then stops it with SIGINT as Ctrl-C does. Messages sent per topic come from
the publishing nodes' final counts (camera published, tracker tracked, biomech processed:
one per output topic, EMG published); written, from the recorded bag. Memory: each
node's resident set (VmRSS, /proc) 30 s after the start and just before the stop. All
traffic on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a random domain).

Usage (environment sourced): python benchmarks/bench_soak.py [--minutes 10]
"""

from __future__ import annotations

import argparse
import ast
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from machine import describe

WORKSPACE = Path(__file__).resolve().parents[1]
LOCAL_PROFILE = WORKSPACE / "src" / "rgbd_bringup" / "config" / "fastdds_shm_localhost.xml"
PER_FRAME_TOPICS = (
    "/biomech/joint_states",
    "/biomech/kinematics",
    "/biomech/joint_torques",
    "/biomech/muscle_forces",
    "/biomech/timing",
)


def node_memory_kb(parent: int) -> dict[str, int]:
    """VmRSS (kB) of every child process of `parent`, by the executable it runs."""
    memory = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) != parent:
                continue
            command = (stat.parent / "cmdline").read_bytes().split(b"\0")
            status = (stat.parent / "status").read_text()
        except (OSError, IndexError, ValueError):
            continue
        name = Path(command[1].decode() if len(command) > 1 else command[0].decode()).name
        rss = re.search(r"VmRSS:\s+(\d+)", status)
        if rss:
            memory[name] = int(rss.group(1))
    return memory


def final_counts(output: str, prefix: str) -> dict:
    """The dict of a node's final log line "<prefix>: {...}"."""
    line = next(x for x in output.splitlines() if f"{prefix}: {{" in x)
    return ast.literal_eval(re.search(re.escape(prefix) + r": (\{[^}]*\})", line).group(1))


def main() -> None:
    """Run the soak and print sent / written per topic and the memory table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    args = parser.parse_args()
    from rosbags.highlevel import AnyReader

    from biomech_pipeline.synthetic_session import SessionSettings, write_session
    from rgbd_camera.typestore import rgbd_typestore

    print(describe())
    with tempfile.TemporaryDirectory() as folder:
        session = Path(folder) / "session"
        write_session(
            session,
            SessionSettings(duration_s=8.0, preset="easy", seed=5, camera_topics=False),
            progress=False,
        )
        record = Path(folder) / "soak"
        env = dict(
            os.environ,
            ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
            ROS_DOMAIN_ID=str(random.randint(101, 200)),
            PYTHONUNBUFFERED="1",
            FASTRTPS_DEFAULT_PROFILES_FILE=str(LOCAL_PROFILE),
        )
        bringup = subprocess.Popen(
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
                "--record",
                str(record),
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        lines: list[str] = []  # read all along: a full pipe would stall the graph
        reader = threading.Thread(
            target=lambda: lines.extend(iter(bringup.stdout.readline, "")), daemon=True
        )
        reader.start()
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and not any(
            "camera source synthetic" in x for x in list(lines)
        ):
            time.sleep(0.2)
        player = WORKSPACE / "install" / "rgbd_camera" / "lib" / "rgbd_camera" / "player"
        drivers = subprocess.Popen(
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
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        time.sleep(30.0)
        start = node_memory_kb(bringup.pid)
        time.sleep(max(args.minutes * 60.0 - 30.0, 0.0))
        end = node_memory_kb(bringup.pid)
        drivers.send_signal(signal.SIGINT)
        drivers.wait(timeout=60)
        bringup.send_signal(signal.SIGINT)
        bringup.wait(timeout=180)
        reader.join(timeout=10)
        output = "".join(lines)
        with AnyReader([record], default_typestore=rgbd_typestore()) as reader:
            written = {c.topic: c.msgcount for c in reader.connections}
    camera = final_counts(output, "camera counts")
    tracker = final_counts(output, "tracker counts")
    biomech = final_counts(output, "biomech counts")
    emg = final_counts(output, "emg counts")
    sent = {
        "/markers": tracker["tracked"],
        "/tracker/timing": tracker["tracked"],
        "/emg/activation": emg["published"],
        **{t: biomech["processed"] for t in PER_FRAME_TOPICS},
    }
    print(
        f"soak: {args.minutes:g} min, camera published {camera['published']} frames;"
        f" tracker received {tracker['received']}, tracked {tracker['tracked']}, dropped"
        f" behind {tracker['dropped_behind']}\n"
    )
    print(f"{'topic':28s} {'sent':>8s} {'written':>8s} {'lost':>6s}")
    for topic, count in sent.items():
        print(
            f"{topic:28s} {count:8d} {written.get(topic, 0):8d} {count - written.get(topic, 0):6d}"
        )
    print(f"\n{'node':12s} {'RSS at 30 s (MB)':>18s} {'at the end (MB)':>16s} {'growth':>8s}")
    for name, kb in sorted(start.items()):
        if name in end:
            growth = 100.0 * (end[name] - kb) / kb
            print(f"{name:12s} {kb / 1024:18.1f} {end[name] / 1024:16.1f} {growth:7.1f} %")


if __name__ == "__main__":
    main()
