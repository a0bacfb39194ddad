"""Benchmark: end-to-end latency through the real node graph, with and without the Fast DDS
shared-memory profile.

Synthesizes a session, brings the graph up (`rgbd_bringup.commands.bringup`:
player -> tracker -> biomech, emg) with the player restamping every message
with its playback time, and measures in a probe node (this process) the
delay from a frame's stamp to the arrival of: the frame itself
(`/camera/rgbd`: RGBD transport), its `/markers`, and its
`/biomech/muscle_forces`. Several runs per configuration; median and p95 ms.
All traffic stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a
random ROS_DOMAIN_ID; the profile's UDP transport is restricted to 127.0.0.1).

Also the CPU time of every node per camera frame, two ways, median over the runs:
- while frames flow (what a frame costs): the probe reads each node's CPU time (user +
  system, /proc) at the 60th camera frame it receives and every 30 frames after; the
  CPU used between the first and the last reading over the camera frames between them
  (frame numbers), so the first second (first frames, the IK's start) and the stop
  (draining, DDS and interpreter teardown) are left out;
- over the whole run: bring-up's `CPU s per node` line once the graph is up (start-up
  left out), divided by the session's frames; this includes the first second and the
  stop, fixed costs a longer session spreads thinner.

`--load N` runs N busy processes (`while 1: pass`) beside the graph, as other
programs on a lab PC would (started before each bring-up, stopped after it).

Usage (environment sourced):
    python benchmarks/bench_latency.py [--runs 2] [--duration 6] [--load N]
"""

from __future__ import annotations

import argparse
import os
import random
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from machine import describe

WORKSPACE = Path(__file__).resolve().parents[1]
PROFILES = {
    "shared memory (rgbd_bringup's config/fastdds_shm_localhost.xml)": WORKSPACE
    / "src/rgbd_bringup/config/fastdds_shm_localhost.xml",
    "Fast DDS defaults": None,
}
TOPICS = {
    "/camera/rgbd": "rgbd_msgs/msg/RGBD",
    "/markers": "rgbd_msgs/msg/MarkerArray",
    "/biomech/muscle_forces": "rgbd_msgs/msg/MuscleForces",
}


def busy_processes(count: int) -> list[subprocess.Popen]:
    """`count` processes that keep one core each busy (stop them with `kill()`)."""
    return [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(count)]


def probe_run(
    session: Path,
    profile: Path | None,
    domain: int,
    load: int = 0,
    bringup_args: tuple[str, ...] = (),
    probe_args: tuple[str, ...] = (),
) -> tuple[dict[str, list[float]], dict[str, float], float]:
    """One bring-up (beside `load` busy processes, with `bringup_args`): latencies (ms) per
    topic measured in a child probe process (`probe_args`: `--scene` also subscribes to the
    3D scene, as RViz would), CPU s per node once the graph was up, and how long it was up
    (s)."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    if profile is not None:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "latency.npz"
        probe = subprocess.Popen(
            [sys.executable, __file__, "--probe", str(out), *probe_args], env=env
        )
        time.sleep(2.0)  # the probe subscribes before the player starts
        bringup = [
            sys.executable,
            "-m",
            "rgbd_bringup.commands.bringup",
            "--session",
            str(session),
            "--restamp",
            "--quiet",
            *bringup_args,
        ]
        bringup += ["--fastdds-profile", str(profile)] if profile else ["--no-fastdds-profile"]
        hogs = busy_processes(load)
        try:
            result = subprocess.run(bringup, env=env, capture_output=True, text=True, timeout=600)
        finally:
            for hog in hogs:
                hog.kill()
                hog.wait()
        if result.returncode != 0:
            probe.kill()
            raise RuntimeError(f"bring-up failed:\n{result.stderr[-3000:]}")
        probe.send_signal(2)
        probe.wait(timeout=30)
        data = np.load(out)
        latencies = {topic: data[topic.strip("/").replace("/", "_")].tolist() for topic in TOPICS}
        line = next(x for x in result.stdout.splitlines() if "CPU s per node" in x)
        used = (part.split() for part in line.split("running): ")[1].split(", "))
        cpu = {name: float(seconds.split("+")[1]) for name, seconds in used}
        readings = data["cpu_readings"]  # rows: camera frame number, then CPU s per node
        names = [str(n) for n in data["cpu_names"]]
        if len(readings) >= 2:
            frames = readings[-1, 0] - readings[0, 0]
            for i, name in enumerate(names):
                cpu[f"steady {name}"] = float(readings[-1, i + 1] - readings[0, i + 1]) / frames
        up = next(x for x in result.stdout.splitlines() if x.startswith("bringup: graph up"))
        return latencies, cpu, float(up.split()[-2])


def probe(out: Path, scene: bool = False) -> None:
    """Child process: subscribe, record (receive time - stamp) per topic until Ctrl-C;
    `scene`: also subscribe to `/biomech/scene` (the biomech node builds it only then)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import qos_profile_sensor_data

    from rgbd_bringup.supervisor import node_processes, process_cpu_s
    from rgbd_camera.conversions import RclpyBackend, stamp_and_number_from_cdr
    from rgbd_camera.ros_node import keep_frames_in_heap

    keep_frames_in_heap()  # as the workspace's nodes do (a subscriber of 2 MB frames)
    rclpy.init()
    node = rclpy.create_node("latency_probe")
    latencies: dict[str, list[float]] = {t: [] for t in TOPICS}
    backend = RclpyBackend()

    domain = os.environ.get("ROS_DOMAIN_ID", "0")
    pids: dict[str, int] = {}
    readings: list[list[float]] = []  # camera frame number, then CPU s per node of `pids`

    def read_cpu(raw: bytes) -> None:
        """At the 60th frame and every 30th after, each node's CPU time so far."""
        count = len(latencies["/camera/rgbd"])
        if count < 60 or count % 30:
            return
        if not pids:  # {executable: pid}; their argv runs .../lib/<package>/<executable>
            for pid, argv in node_processes(domain).items():
                paths = [a.split("/") for a in argv[:2]]
                pids.update({parts[-1]: pid for parts in paths if parts[-3:-2] == ["lib"]})
        used = [process_cpu_s(pid) for pid in pids.values()]
        if None not in used:  # all still running
            readings.append([stamp_and_number_from_cdr(raw)[1], *used])

    def recorder(topic: str) -> Callable[[bytes], None]:
        def record(raw: bytes) -> None:  # the header stamp follows the 4-byte CDR header
            sec, nanosec = struct.unpack_from("<iI", raw, 4)
            latencies[topic].append((time.time_ns() - sec * 1_000_000_000 - nanosec) / 1e6)
            if topic == "/camera/rgbd":
                read_cpu(raw)

        return record

    if scene:
        node.create_subscription(
            backend.message_class("visualization_msgs/msg/MarkerArray"),
            "/biomech/scene",
            lambda _: None,
            10,
            raw=True,
        )
    for topic, kind in TOPICS.items():  # serialized: the probe does not slow the graph down
        qos = qos_profile_sensor_data if topic == "/camera/rgbd" else 100
        node.create_subscription(backend.message_class(kind), topic, recorder(topic), qos, raw=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        np.savez(
            out,
            cpu_readings=np.array(readings, dtype=np.float64).reshape(-1, len(pids) + 1),
            cpu_names=np.array(list(pids)),
            **{t.strip("/").replace("/", "_"): np.array(v) for t, v in latencies.items()},
        )
        node.destroy_node()
        rclpy.try_shutdown()


def main() -> None:
    """Run and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--duration", type=float, default=6.0)
    parser.add_argument("--load", type=int, default=0, help="busy processes beside the graph")
    parser.add_argument("--probe", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--scene", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.probe:
        probe(args.probe, args.scene)
        return
    from biomech_pipeline.synthetic_session import SessionSettings, write_session

    print(describe())
    with tempfile.TemporaryDirectory() as folder:
        session = Path(folder)
        write_session(
            session,
            SessionSettings(duration_s=args.duration, preset="easy", seed=5, camera_topics=False),
            progress=False,
        )
        print(
            f"session: {args.duration} s easy, 848x480 @ 60 Hz; {args.runs} runs per setting;"
            f" {args.load} busy processes beside the graph\n"
        )
        print(f"{'transport':48s} {'topic':24s} {'n':>5s} {'median ms':>10s} {'p95 ms':>8s}")
        frames = round(args.duration * 60.0)
        cpu: dict[str, dict[str, list[float]]] = {}
        for label, profile in PROFILES.items():
            merged: dict[str, list[float]] = {t: [] for t in TOPICS}
            for _ in range(args.runs):
                run, used, _ = probe_run(session, profile, random.randint(1, 100), args.load)
                for topic, values in run.items():
                    merged[topic].extend(values)
                for node, seconds in used.items():
                    cpu.setdefault(label, {}).setdefault(node, []).append(seconds)
            for topic, values in merged.items():
                v = np.array(values)
                print(
                    f"{label:48s} {topic:24s} {v.size:5d} {np.median(v):10.2f}"
                    f" {np.percentile(v, 95):8.2f}"
                )
        print("\nCPU ms per camera frame, median over the runs:")
        for label, nodes in cpu.items():
            steady = {
                n.split()[1]: 1000.0 * float(np.median(s))
                for n, s in nodes.items()
                if n.startswith("steady ")
            }
            whole = {
                n: 1000.0 * float(np.median(s)) / frames
                for n, s in nodes.items()
                if not n.startswith("steady ")
            }
            for kind, per_frame in (
                ("while frames flow", steady),
                (f"whole run ({frames} frames)", whole),
            ):
                if not per_frame:
                    print(f"  {label}, {kind}: not measured (the probe got < 90 frames)")
                    continue
                parts = ", ".join(f"{n} {ms:.2f}" for n, ms in sorted(per_frame.items()))
                print(f"  {label}, {kind}: {parts}; all {sum(per_frame.values()):.2f}")


if __name__ == "__main__":
    main()
