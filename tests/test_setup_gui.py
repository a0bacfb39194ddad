"""The set-up page end to end in headless Chromium (Debian's, driven by Playwright):
draw areas, tune a threshold and see the blob count change, label by clicking, save, and
the tracker tracks with the saved files; bad input; a loaded config labelled automatically."""

import shutil
import threading

import numpy as np
import pytest
import yaml

from biomech_pipeline.synthetic_session import SessionSettings, write_session
from marker_tracker.config import TrackerConfig
from marker_tracker.labels import read_labels
from marker_tracker.offline_tracking import track_bag
from marker_tracker.setup_app import load_app, make_server

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
# root in CI: no sandbox; the closed network: no background connections
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("gui_session")
    write_session(
        out,
        SessionSettings(duration_s=1.0, preset="easy", seed=3, camera_topics=False),
        progress=False,
    )
    return out


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield chromium
        chromium.close()


@pytest.fixture
def serve(session):
    """start(out, config=None, labels=None, bag=the module's session) -> page URL;
    servers stop after the test."""
    servers = []

    def start(out, config=None, labels=None, bag=None):
        app = load_app(bag or session / "session", out, config, labels)
        server = make_server(app, "127.0.0.1", 0)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        servers.append((server, app))
        return server.url

    yield start
    for server, app in servers:
        server.shutdown()
        server.server_close()
        app.frames.close()


def open_page(browser, url):
    page = browser.new_page(viewport={"width": 1300, "height": 800})
    page.goto(url)
    page.wait_for_function("document.getElementById('status').textContent === 'ready'")
    return page


def canvas_point(page, u, v):
    """Viewport coordinates of image pixel (u, v) (the canvas shows the image 1:1)."""
    left, top = page.evaluate(
        "(() => { const c = document.getElementById('canvas');"
        " const r = c.getBoundingClientRect();"
        " return [r.left + c.clientLeft, r.top + c.clientTop]; })()"
    )
    return left + u, top + v


def drag(page, start, end):
    page.mouse.move(*canvas_point(page, *start))
    page.mouse.down()
    page.mouse.move(*canvas_point(page, *end), steps=4)
    page.mouse.up()


def blob_count(page):
    page.wait_for_timeout(300)  # the preview request
    return int(page.text_content("#blob-count"))


def set_field(page, field, value):
    page.fill(f"#{field}", str(value))
    page.dispatch_event(f"#{field}", "change")


def messages(page):
    return page.inner_text("#messages")


def shows(page, text, timeout_ms=5000):
    """True once the page's messages contain `text` (they follow asynchronous requests)."""
    try:
        page.wait_for_function(
            "(t) => document.getElementById('messages').innerText.includes(t)",
            arg=text,
            timeout=timeout_ms,
        )
    except Exception:  # playwright's TimeoutError: report through the assertion
        return False
    return True


def test_draw_tune_label_save_then_track(session, browser, serve, tmp_path):
    content = yaml.safe_load((session / "tracker.yaml").read_text(encoding="utf-8"))
    labels = yaml.safe_load((session / "labels.yaml").read_text(encoding="utf-8"))
    out = tmp_path / "saved"
    page = open_page(browser, serve(out))
    page.select_option("#frame", str(labels["frame_number"]))
    page.wait_for_timeout(500)
    page.check("#mode-area")
    for k, area in enumerate(content["areas"]):
        x0, y0, x1, y1 = area["rect_px"]
        drag(page, (x0, y0), (x1, y1))
        assert page.locator("#area-list li").count() == k + 1
        filters = area["filters"]
        set_field(page, "f-clahe-clip", filters["clahe_clip"])
        set_field(page, "f-blur", filters["blur_kernel_px"])
        set_field(page, "f-area-min", filters["blob_area_px"][0])
        set_field(page, "f-area-max", 100000)
        set_field(page, "f-threshold-low", 60)  # skin and cloth count as white too
        loose = blob_count(page)
        set_field(page, "f-area-max", filters["blob_area_px"][1])
        set_field(page, "f-threshold-low", filters["threshold"][0])
        strict = blob_count(page)
        assert strict != loose, (area["name"], loose, strict)  # the preview follows
        assert strict >= len(area["markers"]), (area["name"], strict)  # every marker seen
    page.check("#mode-marker")
    for name, (u, v) in labels["markers"].items():
        page.fill("#marker-name", name)
        page.mouse.click(*canvas_point(page, u, v))
    page.click("#save")
    page.wait_for_function("document.getElementById('status').textContent === 'saved'")
    assert shows(page, "saved")
    page.screenshot(path=str(tmp_path / "setup_gui.png"))
    page.close()

    config = TrackerConfig.load(out / "tracker.yaml")
    saved = read_labels(out / "labels.yaml")
    assert sorted(config.marker_names) == sorted(labels["markers"])
    assert saved.frame_number == labels["frame_number"]
    for name, (u, v) in labels["markers"].items():
        assert np.hypot(u - saved.positions[name][0], v - saved.positions[name][1]) < 1.5, name
    counts, _ = track_bag(session / "session", config, saved, tmp_path / "tracked", progress=False)
    assert counts["frames_tracked"] == counts["frames_in"] - counts["frames_before_labels"] - 1


def test_bad_input_is_reported_and_nothing_is_written(browser, serve, tmp_path):
    out = tmp_path / "never"
    page = open_page(browser, serve(out))
    page.check("#mode-area")
    drag(page, (300, 100), (500, 300))
    set_field(page, "f-threshold-low", "215.5")  # a number field still takes fractions
    assert shows(page, "is not a whole number")
    page.click("#save")
    page.wait_for_timeout(300)
    assert shows(page, "fix the invalid numbers first")
    set_field(page, "f-threshold-low", 200)
    drag(page, (450, 250), (600, 400))  # overlaps the first
    page.wait_for_timeout(300)
    assert shows(page, "overlap")
    page.check("#mode-marker")
    page.fill("#marker-name", "ster")
    page.mouse.click(*canvas_point(page, 350, 150))
    page.fill("#marker-name", "ster")
    page.mouse.click(*canvas_point(page, 360, 160))
    assert shows(page, "a marker named ster exists")
    page.fill("#marker-name", "xiph")
    page.mouse.click(*canvas_point(page, 700, 450))  # outside every area
    assert shows(page, "inside an area")
    page.click("#save")  # the second area has no marker
    page.wait_for_timeout(400)
    assert shows(page, "not saved") and "has no markers" in messages(page)
    assert not out.exists()
    page.close()


def test_a_loaded_config_is_labelled_automatically(session, browser, serve, tmp_path):
    labels = yaml.safe_load((session / "labels.yaml").read_text(encoding="utf-8"))
    out = tmp_path / "auto"
    page = open_page(browser, serve(out, config=session / "tracker.yaml"))
    assert page.locator("#area-list li").count() == 3
    assert shows(page, "markers without a position")
    page.click("#save")
    page.wait_for_timeout(400)
    assert shows(page, "not saved") and not out.exists()
    page.select_option("#frame", str(labels["frame_number"]))
    page.wait_for_timeout(500)
    page.click("#autolabel")
    page.wait_for_timeout(800)
    assert shows(page, "labelled automatically")
    page.click("#save")
    page.wait_for_function("document.getElementById('status').textContent === 'saved'")
    saved = read_labels(out / "labels.yaml")
    for name, (u, v) in labels["markers"].items():
        assert np.hypot(u - saved.positions[name][0], v - saved.positions[name][1]) < 2.0, name
    page.close()


def test_filters_tuned_on_the_page_find_the_markers_of_a_low_contrast_session(
    browser, serve, tmp_path
):
    """A session whose grey markers the simulator's filters do not see (blob counts 0):
    "Tune filters" on the labelled frame gives every area filters whose preview shows
    at least its markers' blobs; saved, they track with most markers detected."""
    session = tmp_path / "low"
    write_session(
        session,
        SessionSettings(duration_s=1.5, preset="low_contrast", seed=3, camera_topics=False),
        progress=False,
    )
    labels = yaml.safe_load((session / "labels.yaml").read_text(encoding="utf-8"))
    out = tmp_path / "tuned"
    url = serve(out, session / "tracker.yaml", session / "labels.yaml", session / "session")
    page = open_page(browser, url)
    page.select_option("#frame", str(labels["frame_number"]))
    page.wait_for_timeout(500)
    count = page.locator("#area-list li").count()
    before = []
    for k in range(count):
        page.locator("#area-list li").nth(k).click()
        before.append(blob_count(page))
    page.click("#tune")
    assert shows(page, "filters tuned", timeout_ms=60000)
    found = page.inner_text("#messages").split("placed markers found: ")[1].split(")")[0]
    after, least = [], []
    for k in range(count):
        page.locator("#area-list li").nth(k).click()
        after.append(blob_count(page))
        least.append(page.is_checked("#f-least-channel"))
    page.click("#save")
    page.wait_for_function("document.getElementById('status').textContent === 'saved'")
    page.close()
    config = TrackerConfig.load(out / "tracker.yaml")
    assert before == [0] * count
    # every marker (all visible on this frame) has its blob; an area may also show a
    # neighbour area's marker where the rectangles overlap
    assert all(n >= len(a.markers) for n, a in zip(after, config.areas, strict=True)), after
    assert found == ", ".join(
        f"{a.name} {len(a.markers)} of {len(a.markers)}" for a in config.areas
    )
    assert any(a.filters.local_contrast_px for a in config.areas)
    # the page shows the tuned channel, and grey markers on skin chose the least one
    assert least == [a.filters.least_channel for a in config.areas] and any(least)
    counts, _ = track_bag(
        session / "session",
        config,
        read_labels(out / "labels.yaml"),
        tmp_path / "tracked",
        progress=False,
    )
    detected = counts["markers_detected"] / (counts["frames_tracked"] * len(config.marker_names))
    assert detected > 0.85, detected


def test_live_frames_from_a_running_camera(
    session, browser, ros_context, ros_domain_id, monkeypatch, tmp_path
):
    """--live: frames published on /camera/rgbd (a camera test double) reach the page, the
    "newest frames" button follows the stream, and the labels are saved without a frame
    number (the tracker applies them to its first frame)."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from rosbags.highlevel import AnyReader

    from rgbd_camera import conversions as conv
    from rgbd_camera.typestore import rgbd_typestore

    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros_domain_id))
    labels = yaml.safe_load((session / "labels.yaml").read_text(encoding="utf-8"))
    with AnyReader([session / "session"], default_typestore=rgbd_typestore()) as reader:
        connections = [c for c in reader.connections if c.topic == "/camera/rgbd"]
        raws = {
            reader.deserialize(raw, c.msgtype).frame_number: bytes(raw)
            for c, _, raw in reader.messages(connections=connections)
        }
    backend = conv.RclpyBackend()
    node = Node("camera_double", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    publisher = node.create_publisher(
        backend.message_class("rgbd_msgs/msg/RGBD"), "/camera/rgbd", qos_profile_sensor_data
    )
    app = load_app(None, tmp_path / "live", session / "tracker.yaml", None, "/camera/rgbd")
    server = make_server(app, "127.0.0.1", 0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        deadline = 0
        while publisher.get_subscription_count() == 0 and deadline < 100:
            executor.spin_once(timeout_sec=0.1)
            deadline += 1
        first = [n for n in sorted(raws) if n <= labels["frame_number"]][-3:]
        for _ in range(10):  # best effort (sensor QoS): again until the labelled frame is in
            for number in first:
                publisher.publish(raws[number])
                executor.spin_once(timeout_sec=0.2)
            if labels["frame_number"] in app.frames.numbers:
                break
        held = app.frames.numbers
        assert held[-1] == labels["frame_number"] and set(held) <= set(first)
        page = open_page(browser, server.url)
        assert page.input_value("#frame") == str(labels["frame_number"])  # the newest
        assert page.is_visible("#newest")
        newer = [n for n in sorted(raws) if n > labels["frame_number"]][:2]
        for number in newer:
            publisher.publish(raws[number])
            executor.spin_once(timeout_sec=0.2)
        page.click("#newest")
        page.wait_for_function(
            "(n) => document.getElementById('frame').value === n", arg=str(newer[-1])
        )
        page.select_option("#frame", str(labels["frame_number"]))
        page.wait_for_timeout(500)
        page.click("#autolabel")
        assert shows(page, "labelled automatically")
        page.click("#save")
        page.wait_for_function("document.getElementById('status').textContent === 'saved'")
        page.close()
    finally:
        server.shutdown()
        server.server_close()
        app.frames.close()
        executor.shutdown()
        node.destroy_node()
    saved = yaml.safe_load((tmp_path / "live" / "labels.yaml").read_text(encoding="utf-8"))
    assert "frame_number" not in saved and len(saved["markers"]) == 13


def test_resize_areas_and_drag_rename_delete_markers(browser, serve, tmp_path):
    page = open_page(browser, serve(tmp_path / "edit"))
    page.check("#mode-area")
    drag(page, (300, 100), (500, 300))
    page.check("#mode-select")
    drag(page, (500, 300), (560, 340))  # the bottom-right corner
    assert page.evaluate("state.config.areas[0].rect_px") == [300, 100, 560, 340]
    page.check("#mode-marker")
    page.fill("#marker-name", "ster")
    page.mouse.click(*canvas_point(page, 350, 150))
    page.check("#mode-select")
    drag(page, (350, 150), (380, 170))
    assert page.evaluate("state.labels.markers.ster") == [380, 170]
    page.fill("#marker-name", "xiph")
    page.click("#rename")
    assert page.evaluate("Object.keys(state.labels.markers)") == ["xiph"]
    assert page.evaluate("state.config.areas[0].markers") == ["xiph"]
    drag(page, (380, 170), (620, 420))  # out of its area
    assert shows(page, "marker xiph is outside its area area1")
    page.click("#delete")
    assert page.evaluate("Object.keys(state.labels.markers)") == []
    assert page.evaluate("state.config.areas[0].markers") == []
    page.close()


def http(url, method="GET", body=None, headers=None):
    """(status, JSON or bytes) of one request, errors included."""
    import json
    import urllib.error
    import urllib.request

    request = urllib.request.Request(url, data=body, method=method, headers=headers or {})
    try:
        with urllib.request.urlopen(request, timeout=10) as response:
            status, payload = response.status, response.read()
    except urllib.error.HTTPError as err:
        status, payload = err.code, err.read()
    try:
        return status, json.loads(payload)
    except ValueError:
        return status, payload


def test_only_the_pages_own_requests_are_served(session, serve, tmp_path):
    """A missing or wrong token, a foreign Host (DNS rebinding), a foreign Origin, a
    cross-origin `text/plain` POST (no CORS preflight) and an oversize body are refused with
    the reason; nothing is written. The page's own request with the token is served."""
    import json
    from urllib.parse import urlsplit

    out = tmp_path / "target"
    url = serve(out, config=session / "tracker.yaml", labels=session / "labels.yaml")
    parts = urlsplit(url)
    base, token = f"{parts.scheme}://{parts.netloc}", parts.query.split("=", 1)[1]
    good = {"X-Setup-Token": token}
    status, content = http(base + "/api/session", headers=good)
    assert status == 200 and content["frames"]
    config = yaml.safe_load((session / "tracker.yaml").read_text(encoding="utf-8"))
    labels = yaml.safe_load((session / "labels.yaml").read_text(encoding="utf-8"))
    save = json.dumps({"config": config, "labels": labels}).encode()
    as_json = {"Content-Type": "application/json"}
    refused = [
        (base + "/api/session", "GET", None, {}, 403, "token"),
        (base + "/api/session", "GET", None, {"X-Setup-Token": "guess"}, 403, "token"),
        (
            base + "/api/session",
            "GET",
            None,
            {**good, "Host": f"evil.example:{parts.port}"},
            403,
            "Host",
        ),
        (
            base + "/api/save",
            "POST",
            save,
            {**good, **as_json, "Origin": "http://evil.example"},
            403,
            "evil.example",
        ),
        (base + "/api/save", "POST", save, {**good, "Content-Type": "text/plain"}, 415, "json"),
    ]
    for address, method, body, headers, expected, reason in refused:
        status, content = http(address, method, body, headers)
        assert status == expected and reason in content["error"], (headers, status, content)
        assert not out.exists()
    # a body announced over the limit is refused before it is read
    from http.client import HTTPConnection

    connection = HTTPConnection(parts.hostname, parts.port, timeout=10)
    connection.putrequest("POST", "/api/save")
    for name, value in {**good, **as_json, "Content-Length": str(2 << 20)}.items():
        connection.putheader(name, value)
    connection.endheaders()
    response = connection.getresponse()
    assert response.status == 413 and "bytes" in json.loads(response.read())["error"]
    connection.close()
    assert not out.exists()
    status, _ = http(f"{base}/api/frame/{labels['frame_number']}.png?token={token}")
    assert status == 200  # images carry the token in the query
    status, content = http(base + "/api/save", "POST", save, {**good, **as_json, "Origin": base})
    assert status == 200 and (out / "tracker.yaml").exists(), content


def test_user_strings_are_shown_as_text(session, browser, serve, tmp_path):
    """An area named with markup (a configuration file from anywhere) shows as that text and
    runs nothing."""
    config = yaml.safe_load((session / "tracker.yaml").read_text(encoding="utf-8"))
    name = '<img src=x onerror="window.injected=1">'
    config["areas"][0]["name"] = name
    path = tmp_path / "tracker.yaml"
    path.write_text(yaml.safe_dump(config), encoding="utf-8")
    page = open_page(browser, serve(tmp_path / "out", config=path))
    page.wait_for_timeout(300)
    assert page.evaluate("window.injected") is None
    assert page.locator("#area-list li").first.text_content().startswith(name + ":")
    assert page.locator("#area-list li img").count() == 0
    page.close()


def test_live_frames_skip_what_is_no_frame(session, ros_context, ros_domain_id, monkeypatch):
    """Bytes on the live topic that cannot be a frame are counted and skipped, and the frames
    after them still arrive (before: a one-byte message raised in the subscription's thread,
    which died, and the page showed its old frames from then on)."""
    from conftest import spin_until
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from rosbags.highlevel import AnyReader

    from marker_tracker.setup_gui_node import LiveFrames
    from rgbd_camera import conversions as conv
    from rgbd_camera.typestore import rgbd_typestore

    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros_domain_id))
    with AnyReader([session / "session"], default_typestore=rgbd_typestore()) as reader:
        connections = [c for c in reader.connections if c.topic == "/camera/rgbd"]
        raws = [bytes(raw) for _, _, raw in reader.messages(connections=connections)][:2]
    node = Node("camera_double", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    kind = conv.RclpyBackend().message_class("rgbd_msgs/msg/RGBD")
    publisher = node.create_publisher(kind, "/camera/rgbd", qos_profile_sensor_data)
    live = LiveFrames("/camera/rgbd")
    try:
        assert spin_until(executor, lambda: publisher.get_subscription_count() > 0, 30.0)
        numbers = [conv.stamp_and_number_from_cdr(raw)[1] for raw in raws]

        def round_trip(raw, held):  # best effort: again until it is there (DDS matching)
            for _ in range(20):
                publisher.publish(raw)
                if spin_until(executor, lambda: live.numbers == held, 0.5):
                    return True
            return False

        assert round_trip(raws[0], numbers[:1]), live.numbers
        for garbage in (b"\x00", raws[0][:20]):
            publisher.publish(garbage)
        assert round_trip(raws[1], numbers), live.numbers
        assert live.skipped == 2 and live.error is None
    finally:
        live.close()
        executor.shutdown()
        node.destroy_node()
