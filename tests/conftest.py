"""Fixtures for workspace-level tests: isolated ROS domains and node processes.

Every test that talks over DDS gets its own ROS_DOMAIN_ID and keeps discovery
on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), in this process and in
the node processes it starts.
"""

from __future__ import annotations

import fcntl
import itertools
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

WORKSPACE = Path(__file__).resolve().parents[1]
TESTS_DIR = Path(__file__).resolve().parent
NODES_DIR = TESTS_DIR / "nodes"
sys.path.insert(0, str(TESTS_DIR))

# The network rule holds however pytest is started: loopback discovery, and a
# random domain unless the runner (scripts/run_tests.sh) already picked one.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# The shipped shared-memory Fast DDS profile (UDP restricted to loopback) for every
# participant of the run, this process's included: 1.2 MB frames need it.
LOCAL_FASTDDS_PROFILE = WORKSPACE / "src" / "rgbd_bringup" / "config" / "fastdds_shm_localhost.xml"
os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(LOCAL_FASTDDS_PROFILE)
os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(1, 100)))
# Domains 1..100 are safe with Fast DDS's default port mapping. Each test claims one
# that no other test holds, of this run or of another run on this machine (a lock file
# per domain), trying from the run's domain plus an offset.
_BASE_DOMAIN = int(os.environ["ROS_DOMAIN_ID"])
_domains = itertools.count()
DOMAIN_LOCKS = Path(tempfile.gettempdir()) / "rgbd-ros-domains"


def claim_domain(start: int) -> tuple[int, int]:
    """(domain, lock fd): the first domain from `start` on (over 1..100) whose lock file no
    one holds, locked (flock, released when the fd is closed or the process ends)."""
    DOMAIN_LOCKS.mkdir(exist_ok=True)
    for k in range(100):
        domain = 1 + (start + k) % 100
        fd = os.open(DOMAIN_LOCKS / f"{domain}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        return domain, fd
    raise RuntimeError("all 100 ROS domains are held by running tests")


@contextmanager
def claimed_domain() -> Iterator[int]:
    """A ROS domain held for the `with` block."""
    domain, fd = claim_domain(_BASE_DOMAIN + next(_domains))
    try:
        yield domain
    finally:
        os.close(fd)


@pytest.fixture
def ros_domain_id() -> Iterator[int]:
    """A ROS domain for this test alone."""
    with claimed_domain() as domain:
        yield domain


@pytest.fixture
def ros_env(ros_domain_id: int) -> dict[str, str]:
    """Environment for node processes: same domain, loopback discovery, field checks,
    the shared-memory Fast DDS profile."""
    env = dict(os.environ)
    env.update(
        ROS_DOMAIN_ID=str(ros_domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_PYTHON_CHECK_FIELDS="1",
        PYTHONUNBUFFERED="1",
        PYTHONPATH=os.pathsep.join([str(TESTS_DIR), *filter(None, [os.environ.get("PYTHONPATH")])]),
    )
    return env


@pytest.fixture
def ros_context(ros_domain_id: int) -> Iterator[Context]:
    """An rclpy context on the test's domain (loopback discovery), shut down afterwards."""
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        yield context
    finally:
        context.try_shutdown()


def spin_until(
    executor: SingleThreadedExecutor, done: Callable[[], bool], timeout_s: float
) -> bool:
    """Spin `executor` until `done()` or the timeout; returns `done()`."""
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    return done()


def wait_for_message(domain: int, topic: str, msg_type: type, timeout_s: float) -> bool:
    """Whether a message arrives on `topic` within the timeout (a subscriber of this test's
    own on `domain`, reliable, as the pipeline's topics are)."""
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        node = rclpy.create_node("test_waiter", context=context)
        got: list[object] = []
        node.create_subscription(msg_type, topic, got.append, 10)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        return spin_until(executor, lambda: bool(got), timeout_s)
    finally:
        context.try_shutdown()


class OutputProcess:
    """A process whose output (stdout and stderr) is read on a thread, into `output`."""

    def __init__(self, process: subprocess.Popen) -> None:
        self.process = process
        self.output = ""
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.output += line

    def wait_for(self, pattern: str, timeout_s: float) -> re.Match:
        """The first match of `pattern` in the output; fails if the process ends first."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            found = re.search(pattern, self.output)
            if found:
                return found
            assert self.process.poll() is None, f"exited {self.process.returncode}:\n{self.output}"
            time.sleep(0.05)
        raise AssertionError(f"no {pattern!r} within {timeout_s} s:\n{self.output[-3000:]}")


class NodeProcess(OutputProcess):
    """A node script (or a command) in its own process; stopped with SIGINT like Ctrl-C."""

    def __init__(self, script: Path | list[str], env: dict[str, str], *args: str) -> None:
        command = list(script) if isinstance(script, list) else [sys.executable, str(script)]
        super().__init__(
            subprocess.Popen(
                [*command, *args],
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
        )

    def stop(self, timeout_s: float = 15.0) -> int:
        """SIGINT, wait, return the exit code (kills after the timeout)."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.process.send_signal(signal.SIGUSR1)  # nodes print their stacks (faulthandler)
            time.sleep(1.0)
            self.process.kill()
            self.process.wait()
        self._reader.join(timeout=10.0)
        return self.process.returncode


@pytest.fixture
def start_node(ros_env: dict[str, str]) -> Iterator[Callable[..., NodeProcess]]:
    """Start node scripts of tests/nodes; any still running at the end is killed."""
    started: list[NodeProcess] = []

    def start(script_name: str, *args: str) -> NodeProcess:
        node = NodeProcess(NODES_DIR / script_name, ros_env, *args)
        started.append(node)
        return node

    yield start
    for node in started:
        if node.process.poll() is None:
            node.process.kill()
            node.process.wait()


def installed_executable(package: str, executable: str) -> Path:
    """install/<pkg>/lib/<pkg>/<exe>, where `ros2 run` finds it."""
    path = WORKSPACE / "install" / package / "lib" / package / executable
    assert path.exists(), f"{path} missing: rebuild (make setup)"
    return path


@pytest.fixture
def start_executable(ros_env: dict[str, str]) -> Iterator[Callable[..., NodeProcess]]:
    """Start installed node executables (`--ros-args` given by the test); killed at the end."""
    started: list[NodeProcess] = []

    def start(package: str, executable: str, *args: str) -> NodeProcess:
        node = NodeProcess([str(installed_executable(package, executable))], ros_env, *args)
        started.append(node)
        return node

    yield start
    for node in started:
        if node.process.poll() is None:
            node.process.kill()
            node.process.wait()


def ros_processes(domain: int) -> dict[int, str]:
    """{pid: command line} of the running ROS node processes on `domain` (none must outlive
    a test)."""
    from rgbd_bringup.supervisor import node_processes

    return {pid: " ".join(argv) for pid, argv in node_processes(domain).items()}


class Server(OutputProcess):
    """A long-running command (a shell script, in its own session), stopped with SIGINT."""

    def __init__(self, script: str, cwd: Path, env: dict[str, str]) -> None:
        super().__init__(
            subprocess.Popen(
                ["bash", "-c", script],
                cwd=cwd,
                env=env,
                text=True,
                encoding="utf-8",
                errors="replace",
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        )

    def interrupt(self, timeout_s: float = 60.0) -> int:
        """Ctrl-C; the exit code (killed, and the test failed, after the timeout)."""
        self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired as err:
            os.killpg(self.process.pid, signal.SIGKILL)
            raise AssertionError(
                f"still running {timeout_s} s after Ctrl-C:\n{self.output}"
            ) from err
        self._reader.join(timeout=5.0)
        return self.process.returncode


def read_markers(bag: Path, topic: str) -> dict[int, object]:
    """{frame number: LabelledMarkers} of a marker topic of a bag."""
    from rosbags.highlevel import AnyReader

    from rgbd_camera import conversions as conv
    from rgbd_camera.typestore import rgbd_typestore

    out = {}
    with AnyReader([bag], default_typestore=rgbd_typestore()) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        for connection, _, raw in reader.messages(connections=connections):
            markers = conv.markers_from_msg(reader.deserialize(raw, connection.msgtype))
            out[markers.frame_number] = markers
    return out
