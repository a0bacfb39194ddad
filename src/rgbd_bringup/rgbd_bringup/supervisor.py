"""Running the node graph of `rgbd_bringup.graph` as processes, without `ros2 launch`
(pip-only Jazzy has no launch); the command and what it does: `rgbd_bringup.commands.bringup`.

`run(specs, ...)` starts each node (`NodeProcess`: its own process, started once the
previous one printed its ready line), waits for the source to finish or a stop signal
(SIGINT, SIGTERM, SIGHUP), then stops them in the graph's stop order with SIGINT, waits
(killing after a timeout) and reports each node's CPU time split at the moment the graph
was up. `shipped_profile()` is the package's Fast DDS profile.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from rgbd_bringup.graph import (
    BringupError,
    NodeSpec,
    stop_order,
)

# Ctrl-C, a supervisor's or `kill`'s SIGTERM, a closed terminal's SIGHUP: each stops the graph.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
PROFILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"


def process_cpu_s(pid: int) -> float | None:
    """CPU time (s, user + system) a running process used so far (Linux /proc); None when
    it is gone or there is no /proc."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def node_processes(domain: int | str) -> dict[int, list[str]]:
    """{pid: argv} of the running ROS node processes (started with `--ros-args`) on ROS
    domain `domain` (Linux /proc; empty without it)."""
    found = {}
    for entry in Path("/proc").iterdir() if Path("/proc").is_dir() else ():
        if not entry.name.isdigit():
            continue
        try:
            environ = (entry / "environ").read_bytes().split(b"\0")
            argv = (entry / "cmdline").read_bytes().decode(errors="replace").split("\0")
        except OSError:
            continue
        if f"ROS_DOMAIN_ID={domain}".encode() in environ and "--ros-args" in argv:
            found[int(entry.name)] = [a for a in argv if a]
    return found


class NodeProcess:
    """A started node: its output is echoed with a prefix and kept for readiness checks;
    once it has exited, `cpu_s` is the CPU time (s, user + system) it used."""

    def __init__(
        self, spec: NodeSpec, env: dict[str, str], quiet: bool, namespace: str = ""
    ) -> None:
        self.spec = spec
        self.name = f"{spec.package}/{spec.executable}"
        self.lines: list[str] = []
        self.process = subprocess.Popen(
            spec.command(namespace),
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,
        )
        self._reader = threading.Thread(target=self._read, args=(quiet,), daemon=True)
        self._reader.start()
        self.cpu_s: float | None = None
        self.startup_cpu_s: float | None = None

    def mark_started(self) -> None:
        """Note the CPU time used so far (start-up: imports, models; Linux /proc)."""
        self.startup_cpu_s = process_cpu_s(self.process.pid)

    def exited(self) -> bool:
        """Whether the process has exited (reaped with its resource usage: `cpu_s`)."""
        if self.process.returncode is not None:
            return True
        try:
            pid, status, usage = os.wait4(self.process.pid, os.WNOHANG)
        except ChildProcessError:  # reaped elsewhere: its exit code only
            return self.process.poll() is not None
        if pid == 0:
            return False
        self.process.returncode = os.waitstatus_to_exitcode(status)
        self.cpu_s = usage.ru_utime + usage.ru_stime
        return True

    def _read(self, quiet: bool) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append(line.rstrip())
            if not quiet:
                print(f"[{self.spec.executable}] {line.rstrip()}", flush=True)

    def wait_ready(self, timeout_s: float) -> None:
        """Wait for the spec's ready line(s); BringupError if the node dies or times out."""
        if not self.spec.ready:
            return
        pattern = self.spec.ready_pattern()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if (
                sum(bool(pattern.search(line)) for line in list(self.lines))
                >= self.spec.ready_count
            ):
                return
            if self.exited():
                self._reader.join(timeout=1.0)
                tail = "\n  ".join(self.lines[-8:])
                raise BringupError(
                    f"{self.name} exited with {self.process.returncode} while starting:\n  {tail}"
                )
            time.sleep(0.05)
        raise BringupError(f"{self.name} did not report ready within {timeout_s} s")

    def stop(self, timeout_s: float) -> int:
        """SIGINT, wait, kill after the timeout; the exit code."""
        if not self.exited():
            self.process.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout_s
        while not self.exited() and time.monotonic() < deadline:
            time.sleep(0.02)
        if not self.exited():
            os.killpg(self.process.pid, signal.SIGKILL)
            while not self.exited():
                time.sleep(0.02)
        self._reader.join(timeout=2.0)
        return self.process.returncode


def run(
    specs: list[NodeSpec],
    env: dict[str, str],
    quiet: bool = False,
    ready_timeout_s: float = 60.0,
    stop_timeout_s: float = 20.0,
    source_ends: bool = True,
    namespace: str = "",
) -> int:
    """Start `specs` in order in `namespace` (full, '' the root); when the last (the source)
    exits, stop the others (`graph.stop_order`); the exit code."""
    started: list[NodeProcess] = []
    interrupted = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: interrupted.set()) for sig in STOP_SIGNALS}
    code = 0
    up_since = None
    try:
        for spec in specs:
            if interrupted.is_set():
                break
            node = NodeProcess(spec, env, quiet, namespace)
            started.append(node)
            node.wait_ready(ready_timeout_s)
        source = started[-1] if started and source_ends else None
        for node in started:
            node.mark_started()
        up_since = time.monotonic()
        while not interrupted.is_set():
            if source is not None and source.exited():
                code = source.process.returncode
                break
            dead = [n for n in started if n is not source and n.exited()]
            if dead:
                code = 1
                print(
                    f"bringup: {dead[0].name} exited with {dead[0].process.returncode}",
                    file=sys.stderr,
                )
                break
            time.sleep(0.1)
    except BringupError as err:
        print(f"bringup: {err}", file=sys.stderr)
        code = 2
    finally:
        # each node takes what it was sent, works it and waits for its outputs'
        # acknowledgements before it goes (ros_node.finish), so nothing in flight is lost
        by_spec = {id(n.spec): n for n in started}
        order = [by_spec[id(s)] for s in stop_order([n.spec for n in started])]
        for node in order:
            exit_code = node.stop(stop_timeout_s)
            if exit_code not in (0, -signal.SIGINT) and code == 0:
                code = 1
                print(f"bringup: {node.name} exited with {exit_code}", file=sys.stderr)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        measured = [n for n in started if n.cpu_s is not None and n.startup_cpu_s is not None]
        used = [
            f"{n.spec.executable} {n.startup_cpu_s:.2f}+{n.cpu_s - n.startup_cpu_s:.2f}"
            for n in measured
        ]
        if used:
            print(f"bringup: CPU s per node (start-up + running): {', '.join(used)}", flush=True)
        if up_since is not None:
            print(f"bringup: graph up for {time.monotonic() - up_since:.2f} s", flush=True)
    return code


def shipped_profile() -> Path | None:
    """rgbd_bringup's config/fastdds_shm.xml (installed), if found."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        path = Path(get_package_share_directory("rgbd_bringup")) / "config" / "fastdds_shm.xml"
    except PackageNotFoundError:
        return None
    return path if path.exists() else None
