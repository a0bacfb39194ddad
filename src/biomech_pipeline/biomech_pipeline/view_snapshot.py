"""A picture (PNG) of a running live view, headless (the command:
`python -m biomech_pipeline.commands.view_snapshot`).

`collect(url, seconds)` connects to a viewer (`biomech_pipeline viewer`,
ws://127.0.0.1:8765 by default) as a client of the Foxglove WebSocket protocol
(`biomech_pipeline.view_client`) and collects `seconds` of its channels;
`draw(messages, out)` draws what they carried as the Foxglove app's panels show it: the
newest image with its tracked markers, the newest 3D scene (lab frame), and the joint
angles and muscle forces over the time collected. For a report, a remote check of a
running session, or a computer without the app.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from biomech_pipeline.view_client import SUBPROTOCOL, ViewClient


class SnapshotError(RuntimeError):
    """No viewer to connect to, or nothing received from it."""


def collect(
    url: str, seconds: float, connect_timeout_s: float = 10.0, decode: bool = True
) -> ViewClient:
    """The client after `seconds` connected to the viewer at `url` (less if the server
    closes the connection): its `messages` {topic: decoded messages} (with `decode`),
    `counts`, the server's `server_info` and `channels`."""
    from websockets.sync.client import connect

    deadline = time.monotonic() + connect_timeout_s
    while True:
        try:
            ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=connect_timeout_s)
            break
        except OSError as err:
            if time.monotonic() > deadline:
                raise SnapshotError(
                    f"no live view at {url}: {err} (is a viewer running?"
                    " bringup --view, or ros2 run biomech_pipeline viewer)"
                ) from err
            time.sleep(0.2)
    with ws:
        client = ViewClient(ws, decode=decode)
        end = time.monotonic() + seconds
        while not client.closed and (left := end - time.monotonic()) > 0:
            client.read(min(left, 0.5))
    if not client.counts:
        raise SnapshotError(f"{url} sent nothing in {seconds:g} s (is a session running?)")
    return client


def _image_panel(ax: object, images: list) -> None:
    import cv2

    ax.set_axis_off()
    if not images:
        ax.set_title("/view/image: nothing received")
        return
    pixels = cv2.imdecode(np.frombuffer(images[-1].data, np.uint8), cv2.IMREAD_COLOR)
    ax.imshow(pixels[..., ::-1])
    ax.set_title(
        "/view/image (tracked markers: green detected, yellow predicted, cyan model-corrected)",
        fontsize=9,
    )


def _scene_panel(ax: object, scenes: list) -> None:
    ax.set_title("/view/scene (lab frame, m)", fontsize=9)
    if not scenes:
        return
    ends = []
    for entity in scenes[-1].entities:
        for sphere in entity.spheres:
            p, c = sphere.pose.position, sphere.color
            ax.scatter([p.x], [p.y], [p.z], color=(c.r, c.g, c.b, c.a), s=14, depthshade=False)
            ends.append((p.x, p.y, p.z))
        for line in entity.lines:
            xyz = np.array([(q.x, q.y, q.z) for q in line.points]).reshape(-1, 3)
            c = line.color
            colour, width = (c.r, c.g, c.b, c.a), max(0.8, 250.0 * line.thickness)
            pairs = xyz.reshape(-1, 2, 3) if line.type == 2 else [xyz]  # 2: a line list
            for segment in pairs:
                ax.plot(*segment.T, color=colour, linewidth=width)
            ends.extend(map(tuple, xyz))
    points = np.array(ends)
    centre, half = points.mean(axis=0), np.ptp(points, axis=0).max() / 2 + 0.02
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=12, azim=-70)
    ax.tick_params(labelsize=6)


def _plot_panel(ax: object, samples: list, title: str, unit: str) -> None:
    ax.set_title(title, fontsize=9)
    if not samples:
        return
    t0 = samples[0]["stamp_ns"]
    t = np.array([(s["stamp_ns"] - t0) / 1e9 for s in samples])
    for name in (k for k in samples[0] if k != "stamp_ns"):
        values = np.array([np.nan if s.get(name) is None else s[name] for s in samples], float)
        ax.plot(t, values, linewidth=1.0, label=name)
    ax.set_xlabel("s", fontsize=8)
    ax.set_ylabel(unit, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6, ncol=2, loc="upper left", frameon=False)


def draw(messages: dict[str, list], out: Path, title: str = "") -> Path:
    """The four panels of what the viewer sent (`collect`'s result) into a PNG at `out`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(13, 8), dpi=100)
    grid = figure.add_gridspec(2, 2, height_ratios=(1.15, 1))
    _image_panel(figure.add_subplot(grid[0, 0]), messages.get("/view/image", []))
    _scene_panel(figure.add_subplot(grid[0, 1], projection="3d"), messages.get("/view/scene", []))
    _plot_panel(
        figure.add_subplot(grid[1, 0]),
        messages.get("/view/joint_angles", []),
        "/view/joint_angles",
        "degrees",
    )
    _plot_panel(
        figure.add_subplot(grid[1, 1]),
        messages.get("/view/muscle_forces", []),
        "/view/muscle_forces",
        "N",
    )
    if title:
        figure.suptitle(title, fontsize=10)
    figure.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out)
    plt.close(figure)
    return out
