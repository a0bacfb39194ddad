"""Every shell command the README shows runs as shown.

The ```bash blocks of README.md (and of docs/*.md) are read here. Each block's
commands run in order, in a sandbox folder of their own that holds the files
they name (README_FILES: a session written by `simulate`, its tracker, labels
and mapping files, C3D trials, tracked bags, a folder recording), every one
made by the fixtures below; outputs land in the sandbox. A command runs either
to its end (exit code 0, and every `--out`/`--record` it names exists
afterwards) or, for servers and the live graph, until it reported ready and
passed its check, then gets Ctrl-C (SIGINT) and must exit with 0 leaving no
ROS process behind. Commands that cannot run here (a full Jazzy install,
`make test` itself) are excused in NOT_RUN with the reason;
`test_every_readme_command_is_run_or_excused` fails on a command that is
neither run by a known way (RUN_WAYS) nor excused.

The README's placeholders stay as written: the sandbox gives them files
(`path/to/bag` is a session bag, `DIR` a session folder). Changed before a
command runs, and only these: `source env.sh` sources the workspace's env.sh,
`/tmp/...` outputs go into the sandbox, `START_NS` becomes the session's time
base, and the 30 s example session of `simulate` becomes 1 s (test time).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import cv2
import pytest
from conftest import WORKSPACE, Server, installed_executable, ros_processes
from rosbags.rosbag2 import Reader

from biomech_pipeline.synthetic_session import SessionSettings, read_tracking_inputs, write_session

DOCUMENTS = (WORKSPACE / "README.md", *sorted((WORKSPACE / "docs").glob("**/*.md")))
SHELL_FENCES = ("bash", "sh", "shell", "console")

# Commands not run here, by pattern (re.match on the command), with the reason.
FULL_JAZZY = "needs a full ROS 2 Jazzy install (apt, /opt/ros/jazzy, the ros2 CLI, launch)"
NOT_RUN: tuple[tuple[str, str], ...] = (
    (r"make test\b", "it is the command running this test"),
    (r"source /opt/ros/jazzy/", FULL_JAZZY),
    (r"source install/setup\.bash", FULL_JAZZY + "; env.sh is its pip-only counterpart"),
    (r'echo "yaml file://.*sudo tee /etc/ros/', FULL_JAZZY + " (writes the rosdep sources)"),
    (r"rosdep ", FULL_JAZZY + " (rosdep resolves apt keys)"),
    (r"colcon build", FULL_JAZZY + "; make setup runs the same build here, before every test"),
    (r"colcon test", FULL_JAZZY + "; make test runs colcon test here, after pytest"),
    (
        r"ros2 topic (hz|echo) ",
        "needs a running session graph (another terminal);"
        " tests/test_ros2_cli.py runs both against one",
    ),
    (
        r"ros2 run rgbd_camera camera --ros-args --params-file install/",
        FULL_JAZZY + " (the share path of a colcon install); the camera node alone runs in"
        " tests/test_camera_node.py, in the live bring-up above",
    ),
)


@dataclass(frozen=True)
class Command:
    """One shell command of a document: where it is shown and its text (one line)."""

    where: str
    text: str


def shell_blocks(path: Path) -> list[tuple[int, list[str]]]:
    """(first line number, lines) of every shell-fenced code block of a Markdown file."""
    blocks, current, start = [], None, 0
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        fence = re.match(r"\s*```(\w*)\s*$", line)
        if fence and current is None:
            current, start = ([] if fence.group(1) in SHELL_FENCES else None), number
            if current is None:  # another language: skip to its closing fence
                current = False
        elif fence:
            if current:
                blocks.append((start + 1, current))
            current = None
        elif current is not False and current is not None:
            current.append(line)
    return blocks


def _strip_comment(line: str) -> str:
    """The line without a trailing `# comment` outside quotes."""
    quote = None
    for i, char in enumerate(line):
        if char in "'\"" and quote in (None, char):
            quote = None if quote else char
        elif char == "#" and quote is None and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip()
    return line.rstrip()


def block_commands(path: Path, first: int, lines: list[str]) -> list[Command]:
    """The commands of a block: continuation lines joined, comments dropped."""
    commands, pending, where = [], "", ""
    for offset, raw in enumerate(lines):
        line = _strip_comment(raw.strip())
        if not line and not pending:
            continue
        if not pending:
            where = f"{path.name}:{first + offset}"
        if line.endswith("\\"):
            pending += line[:-1].strip() + " "
            continue
        commands.append(Command(where, (pending + line).strip()))
        pending = ""
    return commands


def documented_blocks() -> list[list[Command]]:
    """The commands of every shell block of the documents, block by block."""
    out = []
    for path in DOCUMENTS:
        for first, lines in shell_blocks(path):
            commands = block_commands(path, first, lines)
            if commands:
                out.append(commands)
    return out


def excuse(command: Command) -> str | None:
    """The reason a command is not run, or None."""
    for pattern, reason in NOT_RUN:
        if re.match(pattern, command.text):
            return reason
    return None


# ------------------------------------------------------------------ the files the README names


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> dict[str, Path]:
    """The files behind the README's placeholders (README_FILES), made once for the module."""
    root = tmp_path_factory.mktemp("readme_world")
    session = root / "session_dir"
    write_session(
        session,
        SessionSettings(duration_s=2.0, preset="easy", seed=3, camera_topics=False),
        progress=False,
    )
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    for bag, labels, out in (
        ("calibration_rgbd", "calibration_labels.yaml", "tracked_calibration"),
        ("session", "labels.yaml", "tracked_session"),
    ):
        subprocess.run(
            [
                sys.executable,
                "-m",
                "marker_tracker.commands.track",
                str(session / bag),
                "--config",
                str(session / "tracker.yaml"),
                "--labels",
                str(session / labels),
                "--out",
                str(root / out),
                "--quiet",
            ],
            env=env,
            check=True,
            capture_output=True,
            timeout=300,
        )
    write_folder_recording(session, root / "recording_folder", frames=5)
    return {"session": session, "root": root}


def write_folder_recording(session: Path, folder: Path, frames: int) -> None:
    """The first frames of a session in the original tool's folder format (PNGs + JSON)."""
    folder.mkdir()
    rgbd, _ = read_tracking_inputs(session)
    k = rgbd[0].intrinsics
    for frame in rgbd[:frames]:
        cv2.imwrite(str(folder / f"color_{frame.frame_number}.png"), frame.color)
        cv2.imwrite(str(folder / f"depth_{frame.frame_number}.png"), frame.depth)
    camera = {
        "depth_scale": rgbd[0].depth_scale_m,
        "color_fx_fy": [k.fx, k.fy],
        "color_ppx_ppy": [k.ppx, k.ppy],
        "size_color": [k.width, k.height],
        "color_rate": 60,
        "model_color": "brown_conrady",
        "dist_coeffs_color": list(k.distortion_coeffs),
    }
    (folder / "camera.json").write_text(json.dumps(camera), encoding="utf-8")


def readme_files(world: dict[str, Path]) -> dict[str, Path]:
    """Sandbox path -> the file behind it, for every placeholder the README uses."""
    s, root = world["session"], world["root"]
    return {
        "out/demo/session": s,
        "DIR": s,
        "path/to/bag": s / "session",
        "tracker.yaml": s / "tracker.yaml",
        "labels.yaml": s / "labels.yaml",
        "mapping.yaml": s / "mapping.yaml",
        "my_mapping.yaml": s / "mapping.yaml",
        "static.c3d": s / "static.c3d",
        "vicon_static.c3d": s / "static.c3d",
        "session.c3d": s / "reference.c3d",
        "sprint1.c3d": s / "mvc_1.c3d",
        "sprint2.c3d": s / "mvc_2.c3d",
        "mvc1.c3d": s / "mvc_1.c3d",
        "mvc2.c3d": s / "mvc_2.c3d",
        "tracked_calibration_bag": root / "tracked_calibration",
        "recorded_bag": root / "tracked_session",
        "recording_folder": root / "recording_folder",
        "tests/data": WORKSPACE / "tests" / "data",
    }


def make_sandbox(world: dict[str, Path], folder: Path) -> Path:
    """A folder whose relative paths are the README's placeholders (symbolic links)."""
    for name, target in readme_files(world).items():
        link = folder / name
        link.parent.mkdir(parents=True, exist_ok=True)
        link.symlink_to(target)
    (folder / "tmp").mkdir()
    return folder


def prepared(text: str, world: dict[str, Path]) -> str:
    """The command as run (see the module docstring for the only changes)."""
    # the README's /tmp outputs first: the workspace itself may live under /tmp (a CI clone)
    text = re.sub(r"(?<=[\s=])/tmp/", "tmp/", text)
    text = re.sub(r"^source env\.sh\b", f"source {WORKSPACE}/env.sh", text)
    start_ns = json.loads((world["session"] / "session.json").read_text())["start_ns"]
    text = text.replace("START_NS", str(start_ns))
    if text.startswith("python -m biomech_pipeline.commands.simulate"):
        text = text.replace("--duration 30", "--duration 1")
    return text


# ------------------------------------------------------------------ how commands run


def bag_counts(path: Path) -> dict[str, int]:
    """Messages per topic of a rosbag2."""
    with Reader(path) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


def check_live_without_camera(server: Server, sandbox: Path) -> None:
    """The graph comes up, the camera node reports the missing device and keeps retrying."""
    server.wait_for(r"\[camera\]: .*no RealSense device is connected", 60.0)
    server.wait_for(
        r"\[camera\]: .*no RealSense device .*\(no_device: ([2-9]|\d\d+) so far\)", 60.0
    )
    assert server.process.poll() is None


def check_live_test_double(server: Server, sandbox: Path) -> None:
    """The camera test double's frames go through the graph for a while."""
    server.wait_for(r"\[camera\]: camera source synthetic", 60.0)
    server.wait_for(r"\[biomech\]: IK over \d{3,} frames", 120.0)  # 100+ frames through


def check_page(server: Server, sandbox: Path) -> None:
    """The page and its session (frames of a bag or of the running camera) are served."""
    found = server.wait_for(r"open (http://[^/\s]+)/\?token=(\S+) ", 60.0)
    url, token = found.group(1), found.group(2)
    with urllib.request.urlopen(f"{url}/?token={token}", timeout=10) as response:
        assert response.status == 200 and b"<html" in response.read().lower()
    deadline = time.monotonic() + 30.0
    request = urllib.request.Request(url + "/api/session", headers={"X-Setup-Token": token})
    while True:
        try:
            with urllib.request.urlopen(request, timeout=10) as response:
                session = json.loads(response.read())
            break
        except urllib.error.HTTPError:  # a live page before the first frame
            assert time.monotonic() < deadline, server.output
            time.sleep(0.5)
    assert session["frames"] and session["width"] == 848


def check_viewer(server: Server, sandbox: Path) -> None:
    """The viewer serves its live view (on loopback) and keeps running."""
    server.wait_for(r"\[viewer\]: live view on ws://127\.0\.0\.1:\d+ ", 60.0)
    assert server.process.poll() is None


def after_live_without_camera(server: Server, sandbox: Path) -> None:
    attempts = re.search(r"'connection_attempts': (\d+)", server.output)
    assert attempts and int(attempts.group(1)) >= 2, server.output[-3000:]
    for node in ("camera", "tracker", "biomech", "emg"):
        assert f"[{node}]: {node} counts:" in server.output, node


def after_live_test_double(server: Server, sandbox: Path) -> None:
    counts = bag_counts(sandbox / "tmp" / "live_results")
    assert counts["/markers"] > 100, counts
    assert counts["/biomech/joint_states"] > 100, counts


@contextmanager
def camera_test_double(world: dict[str, Path], env: dict[str, str]) -> Iterator[None]:
    """A running camera (the test double looping the session) for `--live` pages."""
    exe = installed_executable("rgbd_camera", "camera")
    camera = subprocess.Popen(
        [
            str(exe),
            "--ros-args",
            "-p",
            "source:=synthetic",
            "-p",
            f"path:={world['session'] / 'session'}",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        yield
    finally:
        camera.send_signal(signal.SIGINT)
        camera.wait(timeout=30)


@dataclass(frozen=True)
class RunWay:
    """How a kind of command runs: to its end, or as a server with checks."""

    pattern: str
    server: bool = False
    check: Callable[[Server, Path], None] | None = None
    after: Callable[[Server, Path], None] | None = None
    in_workspace: bool = False
    needs_camera: bool = False


RUN_WAYS: tuple[RunWay, ...] = (
    RunWay(
        r"python -m marker_tracker\.commands\.setup_gui --live", True, check_page, needs_camera=True
    ),
    RunWay(r"python -m marker_tracker\.commands\.setup_gui ", True, check_page),
    RunWay(r"make (setup|demo)$", in_workspace=True),
    RunWay(r"ros2 run biomech_pipeline viewer", True, check_viewer),
    RunWay(r"source env\.sh$"),
    RunWay(
        r"ros2 launch rgbd_bringup live\.launch\.py .*camera_source:=synthetic",
        True,
        check_live_test_double,
        after_live_test_double,
    ),
    RunWay(
        r"ros2 launch rgbd_bringup live\.launch\.py",
        True,  # realsense, the default
        check_live_without_camera,
        after_live_without_camera,
    ),
    RunWay(r"(python -m [a-z_]+|ros2 (run|launch|bag) )"),
)


def run_way(command: Command) -> RunWay | None:
    """The first way that runs this command, or None."""
    return next((w for w in RUN_WAYS if re.match(w.pattern, command.text)), None)


def outputs_named(text: str) -> list[str]:
    """The paths a command is asked to write (`--out X`, `--record X`)."""
    return re.findall(r"--(?:out|record) (\S+)", text)


def run_command(command: Command, world: dict, sandbox: Path, env: dict[str, str]) -> None:
    """Run one documented command its way; assertion errors say which command failed."""
    way = run_way(command)
    assert way is not None
    text = prepared(command.text, world)
    # a server is exec'd, so that Ctrl-C reaches it as it reaches a command typed in a terminal
    script = f"source {WORKSPACE}/env.sh >/dev/null && {'exec ' if way.server else ''}{text}"
    if text.startswith("source "):
        script = f"{text} && ros2 run rgbd_camera bag_info --help >/dev/null"
    cwd = WORKSPACE if way.in_workspace else sandbox
    run_env = dict(env, DEMO_OUT=str(sandbox / "demo"), DEMO_DURATION_S="3")
    if not way.server:
        result = subprocess.run(
            ["bash", "-c", script],
            cwd=cwd,
            env=run_env,
            text=True,
            capture_output=True,
            timeout=900,
            encoding="utf-8",
            errors="replace",
        )
        said = f"{command.where}: {text}\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
        assert result.returncode == 0, said
        for out in outputs_named(text):
            assert (cwd / out).exists(), f"{command.where}: no {out} written\n{said}"
        if text == "make demo":
            assert (sandbox / "demo" / "report" / "metrics.json").exists(), said
        return
    with camera_test_double(world, env) if way.needs_camera else _nothing():
        server = Server(script, cwd, run_env)
        try:
            way.check(server, sandbox)
        finally:
            code = server.interrupt()
    assert code == 0, f"{command.where}: exit {code} after Ctrl-C\n{server.output[-4000:]}"
    if way.after is not None:
        way.after(server, sandbox)
    left = ros_processes(int(env["ROS_DOMAIN_ID"]))
    assert not left, f"{command.where}: processes left after Ctrl-C: {left}"


@contextmanager
def _nothing() -> Iterator[None]:
    yield


# ------------------------------------------------------------------ the tests

BLOCKS = documented_blocks()


def test_the_readme_shows_commands_and_they_are_read():
    texts = [c.text for block in BLOCKS for c in block]
    assert "make demo" in texts and "make test" in texts
    assert any(t.startswith("ros2 launch rgbd_bringup live.launch.py") for t in texts)
    # continuation lines are joined into one command
    assert any("camera_source:=realsense" in t and "tracker_config:=" in t for t in texts)


def test_every_readme_command_is_run_or_excused():
    unknown = [
        f"{c.where}: {c.text}"
        for block in BLOCKS
        for c in block
        if excuse(c) is None and run_way(c) is None
    ]
    assert not unknown, "commands no test runs (add a RunWay or a NOT_RUN reason):\n" + "\n".join(
        unknown
    )


def test_placeholders_of_the_commands_exist_in_the_sandbox(world, tmp_path):
    sandbox = make_sandbox(world, tmp_path)
    for path, target in readme_files(world).items():
        assert (sandbox / path).resolve() == target.resolve() and target.exists(), path


@pytest.mark.parametrize("block", BLOCKS, ids=[block[0].where for block in BLOCKS])
def test_readme_block_runs(block, world, ros_env, tmp_path):
    sandbox = make_sandbox(world, tmp_path)
    ran = 0
    for command in block:
        if excuse(command) is None:
            run_command(command, world, sandbox, ros_env)
            ran += 1
    if not ran:
        pytest.skip("every command of this block is excused: " + excuse(block[0]))
