"""Benchmark: blob detection of the three areas per frame, sequential vs threads vs processes.

The paper ran its areas in 3 processes. Here, on the same frames of a
synthetic easy session (848x480, the session's tracker.yaml):
- sequential: `detect_blobs` for each area in turn (what `MarkerTracker` does);
- threads: one `ThreadPoolExecutor` task per area (OpenCV releases the GIL in
  its filters, numpy in part of its work);
- processes: one worker process per area; the frame is copied once into
  shared memory and each worker reads it there (no pickling of images).
Prints the median and p95 ms per frame of each, over several runs, and checks
that all three find the same blobs.

Usage (environment sourced): python benchmarks/bench_detection_parallel.py [--runs 5]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from multiprocessing import shared_memory
from pathlib import Path

import numpy as np
from machine import describe

from marker_tracker.config import TrackerConfig
from marker_tracker.detection import detect_blobs

_WORKER: dict = {}


def _attach(name: str, shape_color: tuple, shape_depth: tuple, config_path: str) -> None:
    memory = shared_memory.SharedMemory(name=name)
    color_bytes = int(np.prod(shape_color))
    _WORKER["memory"] = memory  # keep the mapping alive
    _WORKER["color"] = np.ndarray(shape_color, np.uint8, memory.buf[:color_bytes])
    _WORKER["depth"] = np.ndarray(shape_depth, np.uint16, memory.buf[color_bytes:])
    _WORKER["areas"] = TrackerConfig.load(config_path).areas


def _detect_shared(area_index: int) -> np.ndarray:
    blobs = detect_blobs(_WORKER["color"], _WORKER["depth"], 0.001, _WORKER["areas"][area_index])
    return blobs.centers


def main() -> None:
    """Run and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--frames", type=int, default=120)
    args = parser.parse_args()
    from rosbags.highlevel import AnyReader

    from biomech_pipeline.synthetic_session import SessionSettings, write_session
    from rgbd_camera import conversions as conv
    from rgbd_camera.typestore import rgbd_typestore

    print(describe())
    with tempfile.TemporaryDirectory() as folder:
        session = Path(folder) / "s"
        write_session(
            session,
            SessionSettings(
                duration_s=args.frames / 60, preset="easy", seed=3, camera_topics=False
            ),
            progress=False,
        )
        config_path = str(session / "tracker.yaml")
        areas = TrackerConfig.load(config_path).areas
        with AnyReader([session / "session"], default_typestore=rgbd_typestore()) as reader:
            connections = [c for c in reader.connections if c.topic == "/camera/rgbd"]
            frames = [
                conv.rgbd_from_msg(reader.deserialize(raw, c.msgtype), copy=True)
                for c, _, raw in reader.messages(connections=connections)
            ]
        color_shape, depth_shape = frames[0].color.shape, frames[0].depth.shape
        size = frames[0].color.nbytes + frames[0].depth.nbytes
        memory = shared_memory.SharedMemory(create=True, size=size)
        shared_color = np.ndarray(color_shape, np.uint8, memory.buf[: frames[0].color.nbytes])
        shared_depth = np.ndarray(depth_shape, np.uint16, memory.buf[frames[0].color.nbytes :])
        threads = ThreadPoolExecutor(max_workers=len(areas))
        processes = ProcessPoolExecutor(
            max_workers=len(areas),
            initializer=_attach,
            initargs=(memory.name, color_shape, depth_shape, config_path),
        )
        list(processes.map(_detect_shared, range(len(areas))))  # start the workers

        def sequential(frame: object) -> list:
            return [detect_blobs(frame.color, frame.depth, 0.001, a).centers for a in areas]

        def threaded(frame: object) -> list:
            jobs = [threads.submit(detect_blobs, frame.color, frame.depth, 0.001, a) for a in areas]
            return [j.result().centers for j in jobs]

        def in_processes(frame: object) -> list:
            shared_color[...] = frame.color
            shared_depth[...] = frame.depth
            return list(processes.map(_detect_shared, range(len(areas))))

        modes = {"sequential": sequential, "threads": threaded, "processes": in_processes}
        times: dict[str, list[float]] = {m: [] for m in modes}
        for _ in range(args.runs):
            for frame in frames:
                results = {}
                for mode, run in modes.items():
                    start = time.perf_counter()
                    results[mode] = run(frame)
                    times[mode].append((time.perf_counter() - start) * 1e3)
                for mode in ("threads", "processes"):
                    for a, b in zip(results["sequential"], results[mode], strict=True):
                        assert np.array_equal(a, b), f"{mode} found other blobs"
        threads.shutdown()
        processes.shutdown()
        memory.close()
        memory.unlink()
    print(f"{len(frames)} frames x {args.runs} runs, {len(areas)} areas; ms per frame\n")
    print(f"{'mode':12s} {'median':>8s} {'p95':>8s}")
    for mode, values in times.items():
        v = np.array(values)
        print(f"{mode:12s} {np.median(v):8.3f} {np.percentile(v, 95):8.3f}")


if __name__ == "__main__":
    main()
