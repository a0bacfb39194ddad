"""Session set-up in the browser: areas, filters with a live blob preview, labels (the
command: `python -m marker_tracker.commands.setup_gui`).

`make_server(load_app(...), host, port)` serves a page (loopback only by default)
showing the frames of a bag (`/camera/rgbd`, rgbd_msgs/RGBD) or, live, the newest frames of a
running camera (`setup_gui_node.LiveFrames`; the page's "newest frames"
button refreshes them, and the labels are saved without a frame number, so
the tracker applies them to its first frame): draw and resize the areas, tune each
area's filters while its filtered image and detected blobs update, place,
drag, rename and delete the markers (each belongs to the area it is placed
in), label automatically (`marker_tracker.autolabel`) and review, and save
DIR/tracker.yaml and DIR/labels.yaml (the labels' `frame_number` is the
frame shown) — the files the tracker node and `marker_tracker track` take.
An existing configuration and labels load first (`load_app`). Every
edit is checked: errors (an invalid number, a marker without a position, a
marker in no area, two markers with one name) block saving and nothing is
written; warnings (a marker outside its area's rectangle, overlapping areas)
are shown. Both files are written to temporary names and renamed only when
both are complete; the labels carry the SHA-256 of the configuration saved with
them (`config_sha256`), and the tracker node and `track` refuse labels that do
not belong to the configuration they are given (a save interrupted between the
two renames).

HTTP API (JSON; the page uses it, tests too): GET /api/session, GET
/api/frame/<number>.png, POST /api/preview {frame, area}, POST /api/check
{config, labels}, POST /api/autolabel {frame, config}, POST /api/tune {frame,
config, labels} (each area's filters tuned on the labelled frame and the ones after
it, `marker_tracker.tuning`; the page's "Tune filters"), POST /api/save {config,
labels}.

Only the user's own browser tab gets in: the printed URL carries a random
token made at start-up, and every /api/ request must carry it (header
`X-Setup-Token`, or `?token=` for images); the Host header must name this
server (a DNS-rebinding page names its own domain) and an Origin header, if
sent, this server's origin (any other web page open in the browser is
another origin); POST bodies must be `application/json` (a cross-origin
`text/plain` form needs no CORS preflight) and at most MAX_BODY_BYTES.
Refusals are 403, 413 or 415 with the reason, and change nothing.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import os
import secrets
import threading
from dataclasses import asdict
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

import cv2
import yaml

from marker_tracker.autolabel import DEFAULT_LAYOUT_M, AutoLabelError, auto_label
from marker_tracker.config import Area, AreaFilters, ConfigError, TrackerConfig, areas_as_dicts
from marker_tracker.detection import area_mask, detect_blobs
from marker_tracker.labels import read_labels
from marker_tracker.tracker import TrackingError
from marker_tracker.tuning import FOLLOWING_FRAMES, tune_filters
from rgbd_camera.topics import RGBD, in_root

MAX_BODY_BYTES = 1 << 20  # a configuration with its labels is a few kB
TOKEN_HEADER = "X-Setup-Token"


class RequestRefusedError(Exception):
    """A request refused before it reaches the app: HTTP status and the reason."""

    def __init__(self, status: int, reason: str) -> None:
        super().__init__(reason)
        self.status, self.reason = status, reason


class SetupError(ValueError):
    """A request the set-up page cannot serve (the message is shown to the user)."""


class SessionFrames:
    """Random access to the RGBD frames of a bag (frame number -> decoded frame)."""

    def __init__(self, bag: Path, topic: str = in_root(RGBD)) -> None:
        from rosbags.highlevel import AnyReader

        from rgbd_camera.typestore import rgbd_typestore

        self._reader = AnyReader([Path(bag)], default_typestore=rgbd_typestore())
        self._reader.open()
        self._connections = [c for c in self._reader.connections if c.topic == topic]
        if not self._connections:
            self._reader.close()
            raise SetupError(f"{bag} has no {topic} topic")
        from rgbd_camera.conversions import stamp_and_number_from_cdr

        self._times = {
            stamp_and_number_from_cdr(bytes(raw))[1]: time_ns
            for _, time_ns, raw in self._reader.messages(connections=self._connections)
        }
        self._lock = threading.Lock()
        self._cache: dict[int, object] = {}

    @property
    def numbers(self) -> list[int]:
        """Frame numbers in the bag, in order."""
        return sorted(self._times)

    def frame(self, number: int) -> object:
        """The decoded frame (rgbd_camera.frames.RgbdFrame) with this number."""
        from rgbd_camera import conversions as conv

        if number not in self._times:
            raise SetupError(f"no frame {number} in the session")
        with self._lock:
            if number not in self._cache:
                time_ns = self._times[number]
                for connection, _, raw in self._reader.messages(
                    connections=self._connections, start=time_ns, stop=time_ns + 1
                ):
                    msg = self._reader.deserialize(raw, connection.msgtype)
                    if int(msg.frame_number) == number:
                        self._cache = {number: conv.rgbd_from_msg(msg, copy=True)}
                        break
            return self._cache[number]

    def close(self) -> None:
        """Close the bag."""
        self._reader.close()


def check(config: dict, labels: dict) -> tuple[list[str], list[str]]:
    """(errors, warnings) of a configuration and labels as the page edits them; the
    warnings (geometry) are given even while the configuration has errors."""
    errors: list[str] = []
    try:
        TrackerConfig.from_dict(config)
    except ConfigError as err:
        errors.append(str(err))
    areas = [
        a
        for a in config.get("areas") or []
        if isinstance(a, dict) and len(a.get("rect_px") or ()) == 4
    ]
    positions = labels.get("markers") or {}
    names = [m for a in areas for m in a.get("markers") or ()]
    unplaced = [n for n in names if n not in positions]
    if unplaced:
        errors.append(f"markers without a position: {', '.join(unplaced)}")
    stray = [n for n in positions if n not in names]
    if stray:
        errors.append(f"markers in no area: {', '.join(stray)}")
    warnings = []
    for area in areas:
        x0, y0, x1, y1 = area["rect_px"]
        for name in area.get("markers") or ():
            if name in positions:
                u, v = positions[name]
                if not (x0 <= u <= x1 and y0 <= v <= y1):
                    warnings.append(f"marker {name} is outside its area {area['name']}")
    for i, a in enumerate(areas):
        for b in areas[i + 1 :]:
            ra, rb = a["rect_px"], b["rect_px"]
            if ra[0] <= rb[2] and rb[0] <= ra[2] and ra[1] <= rb[3] and rb[1] <= ra[3]:
                warnings.append(f"areas {a['name']} and {b['name']} overlap")
    return errors, warnings


def preview(frame: object, area: dict) -> dict:
    """The area's blobs and its filtered mask (PNG, base64) with the given filters."""
    try:
        filters = AreaFilters(
            **{
                k: tuple(v) if isinstance(v, list) else v
                for k, v in (area.get("filters") or {}).items()
            }
        )
        rect = tuple(int(v) for v in area["rect_px"])
        spec = Area(str(area.get("name", "area")), rect, ("preview",), filters)
    except (ConfigError, KeyError, TypeError, ValueError) as err:
        raise SetupError(f"area {area.get('name', '?')}: {err}") from err
    blobs = detect_blobs(frame.color_bgr, frame.depth, frame.depth_scale_m, spec)
    _, mask, _, _ = area_mask(frame.color_bgr, frame.depth, frame.depth_scale_m, spec)
    ok, png = cv2.imencode(".png", mask) if mask.size else (False, b"")
    found = [
        [float(u), float(v), float(a)] for (u, v), a in zip(blobs.centers, blobs.areas, strict=True)
    ]
    return {"blobs": found, "mask_png": base64.b64encode(png.tobytes()).decode() if ok else ""}


def tune(frames: object, number: int, config: dict, labels: dict) -> dict:
    """Each area's filters tuned on frame `number` with the labels and the
    FOLLOWING_FRAMES frames after it: {"filters": {area: filters}, "report": [...]}."""
    try:
        parsed = TrackerConfig.from_dict(config)
    except ConfigError as err:
        raise SetupError(f"tuning: {err}") from err
    positions = {k: (float(u), float(v)) for k, (u, v) in (labels.get("markers") or {}).items()}
    unplaced = [m for m in parsed.marker_names if m not in positions]
    if unplaced:
        raise SetupError(f"tuning: place every marker first ({', '.join(unplaced)})")
    following = [n for n in frames.numbers if n > number][:FOLLOWING_FRAMES]
    later = [frames.frame(n) for n in following]
    tuned, report = tune_filters(parsed, frames.frame(number), positions, later)
    return {
        "filters": {a["name"]: a["filters"] for a in areas_as_dicts(tuned.areas)},
        "report": [asdict(r) | {"filters": None} for r in report],
    }


def save(out: Path, config: dict, labels: dict, with_frame_number: bool = True) -> list[Path]:
    """Write tracker.yaml and labels.yaml into `out` after `check`: each complete or not at
    all (a temporary name, fsync, rename), and the labels carry the digest of the
    configuration written with them (`config_sha256`), so that a pair broken by a crash
    between the two renames is refused by its readers."""
    errors, _ = check(config, labels)
    if errors:
        raise SetupError("not saved: " + "; ".join(errors))
    out.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(config, sort_keys=False)
    marks = {"markers": {k: [float(u), float(v)] for k, (u, v) in labels["markers"].items()}}
    if with_frame_number:
        marks = {"frame_number": int(labels["frame_number"]), **marks}
    # the labels name the configuration they belong to: a save interrupted between the two
    # renames leaves labels that readers refuse (`labels.read_labels`), never a silent mix
    marks["config_sha256"] = hashlib.sha256(text.encode("utf-8")).hexdigest()
    files = {
        out / "tracker.yaml": text,
        out / "labels.yaml": yaml.safe_dump(marks, sort_keys=False),
    }
    temporary = []
    try:
        for path, content in files.items():
            tmp = path.with_name(f".{path.name}.tmp")
            with tmp.open("w", encoding="utf-8") as handle:
                handle.write(content)
                handle.flush()
                os.fsync(handle.fileno())
            temporary.append(tmp)
        for tmp, path in zip(temporary, files, strict=True):
            os.replace(tmp, path)
    finally:
        for tmp in temporary:
            tmp.unlink(missing_ok=True)
    return list(files)


class SetupApp:
    """The page's state and actions: frames, the configuration being edited, the output."""

    def __init__(
        self, frames: object, out: Path, config: dict, labels: dict, live: bool = False
    ) -> None:
        self.frames = frames  # SessionFrames or setup_gui_node.LiveFrames
        self.out = out
        self.config = config
        self.labels = labels
        self.live = live

    def session(self) -> dict:
        """What the page needs at start-up."""
        numbers = self.frames.numbers
        if not numbers:
            raise SetupError("no frame yet: is the camera publishing?")
        shown = self.labels.get("frame_number")
        first = self.frames.frame(shown if shown in numbers else numbers[-1])
        return {
            "frames": numbers,
            "width": first.intrinsics.width,
            "height": first.intrinsics.height,
            "config": self.config,
            "labels": self.labels,
            "default_filters": asdict(AreaFilters()),
            "suggested_names": list(DEFAULT_LAYOUT_M),
            "out": str(self.out),
            "live": self.live,
        }

    def handle(self, method: str, path: str, body: dict) -> tuple[int, str, bytes]:
        """(status, content type, payload) of one request."""
        if method == "GET" and path in ("/", "/index.html"):
            page = resources.files("marker_tracker").joinpath("web/setup.html").read_bytes()
            return HTTPStatus.OK, "text/html; charset=utf-8", page
        if method == "GET" and path == "/api/session":
            return self._json(self.session())
        if method == "GET" and path.startswith("/api/frame/") and path.endswith(".png"):
            frame = self.frames.frame(int(path[len("/api/frame/") : -len(".png")]))
            return HTTPStatus.OK, "image/png", cv2.imencode(".png", frame.color_bgr)[1].tobytes()
        if method == "POST" and path == "/api/preview":
            return self._json(preview(self.frames.frame(int(body["frame"])), body["area"]))
        if method == "POST" and path == "/api/check":
            errors, warnings = check(body["config"], body["labels"])
            return self._json({"errors": errors, "warnings": warnings})
        if method == "POST" and path == "/api/autolabel":
            try:
                config = TrackerConfig.from_dict(body["config"])
                result = auto_label(self.frames.frame(int(body["frame"])), config)
            except (ConfigError, AutoLabelError) as err:
                raise SetupError(f"automatic labelling: {err}") from err
            return self._json({"markers": result.positions, "confidence": result.confidence})
        if method == "POST" and path == "/api/tune":
            number = int(body["frame"])
            return self._json(tune(self.frames, number, body["config"], body["labels"]))
        if method == "POST" and path == "/api/save":
            written = save(self.out, body["config"], body["labels"], not self.live)
            self.config, self.labels = body["config"], body["labels"]
            _, warnings = check(body["config"], body["labels"])
            return self._json({"saved": [str(p) for p in written], "warnings": warnings})
        return HTTPStatus.NOT_FOUND, "application/json", b'{"error": "not found"}'

    @staticmethod
    def _json(content: Any) -> tuple[int, str, bytes]:
        return HTTPStatus.OK, "application/json", json.dumps(content).encode()


def make_server(
    app: SetupApp, host: str = "127.0.0.1", port: int = 8765, token: str | None = None
) -> ThreadingHTTPServer:
    """An HTTP server of the app (port 0: any free port). `server.token` is the API token
    (random unless given), `server.url` the page's address with it."""

    class Handler(BaseHTTPRequestHandler):
        def _refusal(self, method: str, path: str, query: str) -> tuple[int, str] | None:
            """(status, reason) of a request that must not be served, else None."""
            port = self.server.server_address[1]
            names = {"127.0.0.1", "localhost", "[::1]", host if ":" not in host else f"[{host}]"}
            hosts = {f"{name}:{port}" for name in names}
            if self.headers.get("Host", "") not in hosts:
                return HTTPStatus.FORBIDDEN, "the Host header does not name this server"
            origin = self.headers.get("Origin")
            if origin is not None and origin not in {f"http://{h}" for h in hosts}:
                return HTTPStatus.FORBIDDEN, f"requests from {origin} are not served"
            if path.startswith("/api/"):
                given = self.headers.get(TOKEN_HEADER) or parse_qs(query).get("token", [""])[0]
                if not hmac.compare_digest(given.encode(), server.token.encode()):
                    return HTTPStatus.FORBIDDEN, "missing or wrong token: open the printed URL"
            if method == "POST":
                kind = (self.headers.get("Content-Type") or "").split(";")[0].strip().lower()
                if kind != "application/json":
                    return HTTPStatus.UNSUPPORTED_MEDIA_TYPE, "POST bodies must be application/json"
                if int(self.headers.get("Content-Length") or 0) > MAX_BODY_BYTES:
                    return HTTPStatus.REQUEST_ENTITY_TOO_LARGE, f"body over {MAX_BODY_BYTES} bytes"
            return None

        def _serve(self, method: str) -> None:
            path, _, query = self.path.partition("?")
            try:
                refusal = self._refusal(method, path, query)
                if refusal is not None:
                    raise RequestRefusedError(*refusal)
                length = int(self.headers.get("Content-Length") or 0)
                body = json.loads(self.rfile.read(length) or b"{}") if method == "POST" else {}
                status, kind, payload = app.handle(method, path, body)
            except RequestRefusedError as refused:
                status, kind = refused.status, "application/json"
                payload = json.dumps({"error": refused.reason}).encode()
            except (SetupError, ConfigError, TrackingError, KeyError, TypeError, ValueError) as err:
                message = err.args[0] if isinstance(err, KeyError) else str(err)
                status, kind = HTTPStatus.BAD_REQUEST, "application/json"
                payload = json.dumps({"error": f"{message}"}).encode()
            self.send_response(status)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(payload)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(payload)

        def do_GET(self) -> None:  # http.server's naming
            self._serve("GET")

        def do_POST(self) -> None:
            self._serve("POST")

        def log_message(self, *args: object) -> None:  # quiet: one line per request is noise
            pass

    server = ThreadingHTTPServer((host, port), Handler)
    server.token = token or secrets.token_urlsafe(16)
    shown = host if ":" not in host else f"[{host}]"
    server.url = f"http://{shown}:{server.server_address[1]}/?token={server.token}"
    return server


def load_app(
    bag: Path | None,
    out: Path,
    config: Path | None,
    labels: Path | None,
    live_topic: str | None = None,
) -> SetupApp:
    """The app for a bag (or a live topic), starting from an existing configuration and
    labels if given."""
    content: dict = {"areas": []}
    if config is not None:
        try:
            content = yaml.safe_load(Path(config).read_text(encoding="utf-8")) or {"areas": []}
        except (OSError, yaml.YAMLError) as err:
            raise SetupError(f"cannot read {config}: {err}") from err
        TrackerConfig.from_dict(content)  # a clear error now rather than in the page
    marks: dict = {"markers": {}}
    if labels is not None:
        given = read_labels(labels)
        marks = {
            "frame_number": given.frame_number,
            "markers": {k: list(v) for k, v in given.positions.items()},
        }
    if live_topic is not None:
        from marker_tracker.setup_gui_node import LiveFrames

        return SetupApp(LiveFrames(live_topic), out, content, marks, live=True)
    return SetupApp(SessionFrames(bag), out, content, marks)
