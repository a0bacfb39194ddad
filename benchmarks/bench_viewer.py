"""Benchmark: what the live view and the 3D scene cost the pipeline, and the viewer itself.

The same session through the real node graph (`rgbd_bringup.commands.bringup --session
--restamp`, shared-memory profile), in turn with neither, either or both of: `--view`
(the viewer node) with a Foxglove WebSocket client on loopback subscribed to every channel
(as the Foxglove app with an image, a 3D and two plot panels open); a ROS subscriber on
`/biomech/scene` (as RViz; the biomech node builds its scene only while one listens).
Per configuration, over the runs: camera -> muscle forces latency (median, p95 ms, from
`bench_latency`'s probe), the CPU of every node per camera frame (while frames flow, ms,
and over the whole run, s: `bench_latency`'s two measures), and the viewer's CPU as a
share of one core two ways: while frames flow (its CPU per frame times the frame rate),
and over the whole time the graph was up (from bring-up's last lines: its wait for
subscribers, playback and the graph's stop included: idle seconds that make the share look
smaller); with the rate at which the client received each channel while it was sent (its
messages over the time from its first to its last).

Targets (the live-view issue): latency median within 0.5 ms of the run without the view;
the viewer <= 10 % of a core at 15 Hz.

Usage (environment sourced):
    python benchmarks/bench_viewer.py [--runs 3] [--duration 6] [--rate 1.0]
"""

from __future__ import annotations

import argparse
import random
import socket
import tempfile
import threading
from pathlib import Path

import numpy as np
from bench_latency import PROFILES, probe_run
from machine import describe

PROFILE = next(p for p in PROFILES.values() if p is not None)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class CountingClient(threading.Thread):
    """A Foxglove WebSocket client (`view_client.ViewClient`, not decoding) that connects
    as soon as the server is up, subscribes to every channel and counts what it receives
    until the server closes."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.counts: dict[str, int] = {}
        self.rates_hz: dict[str, float] = {}  # while sent: first to last message

    def run(self) -> None:
        from biomech_pipeline.view_snapshot import SnapshotError, collect

        try:
            client = collect(
                f"ws://127.0.0.1:{self.port}", seconds=600.0, connect_timeout_s=120.0, decode=False
            )
        except SnapshotError:
            return  # no server or nothing sent: no counts
        self.counts = client.counts
        self.rates_hz = {
            topic: (client.counts[topic] - 1) / (last - first)
            for topic, (first, last) in client.spans_s.items()
            if last > first
        }


def main() -> None:
    """Run the configurations in turn, several rounds, and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--duration", type=float, default=6.0)
    parser.add_argument(
        "--rate",
        type=float,
        default=1.0,
        help="replay speed (0.5: 30 frames/s, for a machine where the graph"
        " cannot keep up with 60)",
    )
    args = parser.parse_args()
    from biomech_pipeline.synthetic_session import SessionSettings, write_session

    print(describe())
    # label -> (the viewer and its client, a ROS subscriber on /biomech/scene)
    configurations = {
        "neither": (False, False),
        "RViz-like scene subscriber": (False, True),
        "viewer + client": (True, False),
        "both": (True, True),
    }
    results: dict[str, dict[str, list]] = {label: {} for label in configurations}
    with tempfile.TemporaryDirectory() as folder:
        session = Path(folder)
        write_session(
            session,
            SessionSettings(duration_s=args.duration, preset="easy", seed=5, camera_topics=False),
            progress=False,
        )
        print(
            f"session: {args.duration} s easy, 848x480 @ 60 Hz replayed at {args.rate:g}x;"
            f" {args.runs} runs per configuration, in turn\n"
        )
        for run in range(args.runs):
            for label, store in results.items():
                view, scene = configurations[label]
                extra, client = ("--rate", str(args.rate)), None
                if view:
                    port = free_port()
                    extra += ("--view", "--view-port", str(port))
                    client = CountingClient(port)
                    client.start()
                latencies, cpu, up_s = probe_run(
                    session,
                    PROFILE,
                    random.randint(1, 100),
                    bringup_args=extra,
                    probe_args=("--scene",) if scene else (),
                )
                forces = latencies["/biomech/muscle_forces"]
                store.setdefault("forces_ms", []).extend(forces)
                store.setdefault("median_ms", []).append(float(np.median(forces)))
                for node, seconds in cpu.items():
                    store.setdefault(node, []).append(seconds)
                store.setdefault("up_s", []).append(up_s)
                if client is not None:
                    client.join(timeout=30)
                    store.setdefault("client", []).append(dict(client.rates_hz))
                print(
                    f"  run {run + 1}, {label}: camera -> muscle forces median"
                    f" {store['median_ms'][-1]:.2f} ms",
                    flush=True,
                )
    print(
        f"\n{'configuration':28s} {'median ms':>10s} {'p95 ms':>8s} {'run medians':>22s}"
        "  CPU per node, median: while frames flow (ms per frame) | whole run (s)"
    )
    for label, store in results.items():
        v = np.array(store["forces_ms"])
        medians = ", ".join(f"{m:.2f}" for m in store["median_ms"])
        nodes = [k for k in store if k not in ("forces_ms", "median_ms", "client", "up_s")]
        steady = ", ".join(
            f"{n[7:]} {1e3 * np.median(store[n]):.2f}" for n in nodes if n.startswith("steady ")
        )
        whole = ", ".join(
            f"{n} {np.median(store[n]):.2f}" for n in nodes if not n.startswith("steady ")
        )
        print(
            f"{label:28s} {np.median(v):10.2f} {np.percentile(v, 95):8.2f} {medians:>22s}"
            f"  {steady or 'not measured'} | {whole}"
        )
    frames_per_s = 60.0 * args.rate
    for label in ("viewer + client", "both"):
        store = results[label]
        flowing = 100.0 * np.array(store.get("steady viewer", [np.nan])) * frames_per_s
        up = np.array(store["up_s"])
        share = 100.0 * np.array(store["viewer"]) / up
        print(
            f"\nviewer CPU ({label}): {np.median(flowing):.1f} % of a core while frames flow"
            f" (runs: {', '.join(f'{x:.1f}' for x in flowing)}); {np.median(share):.1f} % over"
            f" the {np.median(up):.1f} s the graph was up (runs:"
            f" {', '.join(f'{x:.1f}' for x in share)})"
        )
        for rates in store["client"]:
            text = ", ".join(f"{t} {hz:.1f}/s" for t, hz in sorted(rates.items()))
            print(f"  the client received, while each channel was sent: {text}")


if __name__ == "__main__":
    main()
