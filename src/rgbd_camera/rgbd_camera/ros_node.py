"""What every node of the workspace shares: start-up, parameters, QoS, throttled problems.

- `run_node(factory, description, argv)`: the Jazzy `main()` skeleton with
  `--help` (usage and the node's parameter table, no ROS started), a clean
  exit on Ctrl-C, and exit code 2 when the node refuses its configuration.
- `keep_frames_in_heap()`: glibc keeps frame-sized blocks for reuse (called
  by `run_node`; measured below).
- `set_opencv_threads(n)`: OpenCV on the node's own thread (n = 1, the tracker's and
  viewer's `opencv_threads` default) or its pool (0).
- `declare_parameters(node, defaults)`: one ROS parameter per field of a
  frozen settings dataclass (same names, types and defaults, a descriptor
  with the field's description), read once into a new instance so the
  dataclass's own checks run.
- `qos_profile(spec)`: the rclpy profile of a `rgbd_camera.qos.QosSpec`
  (`QosSpec.from_profile` goes back).
- `output_publisher(node, msg_type, topic, qos)`: a publisher without rclpy's default QoS
  event handlers (two per publisher, which only log an incompatible or mistyped
  subscriber): each is a waitable the executor builds into its wait set at every wake,
  and the biomech node's wait went from 275 to 155 µs without its publishers' 20 (it
  wakes ~220 times a second: markers, 100 Hz force, EMG). An incompatible subscriber is
  still told by its own node (`ros2 topic echo` and RViz warn).
- `message_class("pkg/msg/Name")`: the generated class, imported by name.
- `log_final(node, text)`: a last log line that survives the context shutdown.
- `ProblemLog`: counts bad inputs per kind and logs them throttled.
- `InputOrder`: which inputs of a stream are newer than the last one taken.
- `inputs_node(node)`: a second node for subscriptions no executor spins
  (`unused_callback` as their callback).
- `take_waiting(subscription)`: the messages waiting for a subscription no executor spins
  (on the node's `inputs_node`).
- `ThrottledCopy`: a topic repeating another's messages at a lower rate, only while
  someone subscribes to it.
- `GuardedThread`: a worker thread whose failure stops the node, said loudly.
- `Inbox`: a bounded queue of inputs worked on a `GuardedThread`, drops counted.
- `InputLoop`: a worker thread that waits for one subscription's messages itself (no
  executor) and works them in batches: a node's main input without the executor's cost.
- `finish(node)`: what a node stopped by Ctrl-C / SIGTERM does before it goes, so that
  nothing it received or sent is lost: the inputs DDS delivered and the executor has not
  taken yet run through their callbacks (`drain_inputs`), the inboxes are worked empty,
  and every reliable publisher waits for its readers' acknowledgements (`flush_outputs`).
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import dataclasses
import faulthandler
import importlib
import signal
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import InvalidHandle, ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription

from rgbd_camera.qos import DURABILITY, HISTORY, RELIABILITY, QosSpec
from rgbd_camera.topics import THROTTLE_SUFFIX

SPIN_PERIOD_S = 0.1  # longest time between two checks for a stop request
DRAIN_QUIET_S = 0.1  # a stopping node takes inputs until none has come for this long
DRAIN_LIMIT_S = 2.0  # ... and for this long at most
FLUSH_TIMEOUT_S = 2.0  # longest wait of a stopping node for its readers' acknowledgements


class NodeConfigError(ValueError):
    """A node parameter set that the node refuses at start-up."""


# glibc mallopt parameters (malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
FRAME_BLOCK_BYTES = 16 * 1024 * 1024


def keep_frames_in_heap() -> bool:
    """Let glibc serve blocks up to 16 MB from its heap and keep freed memory for reuse.

    By default glibc maps every block over 128 kB (then up to 32 MB, adaptively) with
    mmap and gives it back on free, so each 2 MB RGBD frame copied by DDS, rmw and rclpy
    lands in fresh pages that page-fault in again: 2.3 ms per MB on these VMs, most of a
    frame's transport time (5.5 -> 2.1 ms for 2 MB between two processes, measured).
    The same as MALLOC_MMAP_THRESHOLD_=16777216 MALLOC_TRIM_THRESHOLD_=67108864 in the
    environment. False (nothing changed) without glibc.
    """
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    heap = mallopt(M_MMAP_THRESHOLD, FRAME_BLOCK_BYTES)
    trim = mallopt(M_TRIM_THRESHOLD, 4 * FRAME_BLOCK_BYTES)
    return bool(heap and trim)


OPENCV_THREADS_HELP = (
    "OpenCV worker threads for the node's image work: 1 runs it on the node's own thread"
    " (on a few cores the pool's spin-waits cost more CPU than they save time); 0: OpenCV's"
    " default, one per core"
)


def set_opencv_threads(threads: int) -> int:
    """OpenCV's worker threads for this process (`OPENCV_THREADS_HELP`; 0: its default);
    returns how many it now uses.

    With its default pool (one thread per core) every parallel call (resize, threshold,
    optical flow) wakes the other threads, which spin before sleeping: the tracker's step
    took 4.1-4.8 ms of process CPU for 2.5-3.1 ms on its own thread, and 2.8-3.2 ms with
    one thread, its wall time within 0.25 ms (300 frames of the demo's session, 2 cores).
    """
    import cv2

    if threads < 0:
        raise NodeConfigError(f"opencv_threads {threads} must be >= 0 (0: OpenCV's default)")
    cv2.setNumThreads(threads if threads > 0 else -1)
    return cv2.getNumThreads()


def run_node(
    factory: Callable[[], Node],
    description: str,
    argv: Sequence[str] | None = None,
    parameters: Sequence[tuple[str, Any, str]] = (),
) -> int:
    """Start the node made by `factory`, spin until Ctrl-C or shutdown; the exit code.

    parameters: (name, default, description) rows printed by `--help`.
    """
    argv = list(sys.argv if argv is None else argv)
    user_args = rclpy.utilities.remove_ros_args(argv)[1:]
    parser = argparse.ArgumentParser(
        prog=argv[0].rsplit("/", 1)[-1] if argv else None,
        description=description,
        epilog=_parameter_table(parameters),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        usage="%(prog)s [--ros-args -p NAME:=VALUE ... | --params-file FILE ...]",
    )
    parser.parse_args(user_args)
    keep_frames_in_heap()
    # `kill -USR1 <pid>` prints every thread's stack: a hung node can be diagnosed
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    # SIGINT / SIGTERM set a flag that the spin loop checks at least every 0.1 s: a stop
    # never depends on a signal reaching a blocked wait (rclpy's own handlers are off)
    stop = threading.Event()
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    code = 0
    try:
        node = factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and node.context.ok():
            executor.spin_once(timeout_sec=SPIN_PERIOD_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except NodeConfigError as err:
        print(f"[ERROR] {description.split(':')[0]}: {err}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            if node.context.ok():  # stopped by a signal, not by a failure or shutdown
                finish(node)
            node.destroy_node()
            if any(t.error is not None for t in getattr(node, "workers", ())):
                code = 1
        rclpy.try_shutdown()
        for number, handler in previous.items():
            signal.signal(number, handler)
    return code


def _parameter_table(parameters: Sequence[tuple[str, Any, str]]) -> str:
    if not parameters:
        return ""
    width = max(len(name) for name, _, _ in parameters)
    lines = ["parameters (name, default, meaning):"]
    lines += [f"  {name:{width}s}  {default!r:14s}  {text}" for name, default, text in parameters]
    return "\n".join(lines)


def dataclass_parameters(defaults: Any, prefix: str = "") -> list[tuple[str, Any, str]]:
    """(name, default, description) rows of a settings dataclass (for `--help`)."""
    rows = []
    for field in dataclasses.fields(defaults):
        value = getattr(defaults, field.name)
        if dataclasses.is_dataclass(value):
            continue
        rows.append((prefix + field.name, _ros_value(value), field.metadata.get("doc", "")))
    return rows


def _ros_value(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    return value


def declare_parameters(node: Node, defaults: Any, prefix: str = "") -> Any:
    """Declare a parameter per (non-nested) field of `defaults`; return the dataclass read back."""
    values = {}
    for field in dataclasses.fields(defaults):
        default = getattr(defaults, field.name)
        if dataclasses.is_dataclass(default):
            continue
        name = prefix + field.name
        descriptor = ParameterDescriptor(description=field.metadata.get("doc", field.name))
        ros_default = _ros_value(default)
        if isinstance(ros_default, list) and not ros_default:  # no value to infer the type
            kind = "float" in str(field.type) and Parameter.Type.DOUBLE_ARRAY
            node.declare_parameter(name, kind or Parameter.Type.STRING_ARRAY, descriptor)
            try:
                value = node.get_parameter(name).value or []
            except ParameterUninitializedException:
                value = []
        else:
            value = node.declare_parameter(name, ros_default, descriptor).value
        values[field.name] = tuple(value) if isinstance(default, tuple) else value
    try:
        return dataclasses.replace(defaults, **values)
    except (ValueError, TypeError) as err:
        raise NodeConfigError(f"parameters {prefix or ''}*: {err}") from err


def message_class(msgtype: str) -> type:
    """The rclpy class of `pkg/msg/Name`; NodeConfigError when it is not importable."""
    package, kind, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ImportError, AttributeError) as err:
        raise NodeConfigError(
            f"message type {msgtype} is not importable here; build and source its package"
        ) from err


def qos_profile(spec: QosSpec) -> QoSProfile:
    """The rclpy profile of a `QosSpec`."""
    return QoSProfile(
        history=HistoryPolicy(HISTORY[spec.history]),
        depth=spec.depth,
        reliability=ReliabilityPolicy(RELIABILITY[spec.reliability]),
        durability=DurabilityPolicy(DURABILITY[spec.durability]),
    )


def output_publisher(node: Node, msg_type: type, topic: str, qos: QoSProfile | int) -> Publisher:
    """`node.create_publisher` without the default QoS event handlers (module docstring)."""
    quiet = PublisherEventCallbacks(use_default_callbacks=False)
    return node.create_publisher(msg_type, topic, qos, event_callbacks=quiet)


def log_final(node: Node, text: str) -> None:
    """An INFO line at shutdown: through the node's logger while its context is up,
    else straight to stderr in the same format (rosout is gone after Ctrl-C)."""
    if node.context.ok():
        node.get_logger().info(text)
    else:
        print(f"[INFO] [{node.get_name()}]: {text}", file=sys.stderr, flush=True)


class ProblemLog:
    """Counts problems per kind; logs the first and then at most one per `period_s` per kind."""

    def __init__(self, node: Node, period_s: float = 5.0) -> None:
        self.node = node
        self.period_s = period_s
        self.counts: dict[str, int] = {}
        self._last: dict[str, float] = {}

    def report(self, kind: str, message: str) -> None:
        """Count one problem of `kind` and log it (throttled)."""
        self.counts[kind] = self.counts.get(kind, 0) + 1
        now = time.monotonic()
        if now - self._last.get(kind, -1e9) >= self.period_s:
            self._last[kind] = now
            self.node.get_logger().warning(f"{message} ({kind}: {self.counts[kind]} so far)")


class InputOrder:
    """Which inputs of a stream are newer than the last one taken, by (number, stamp).

    `check(number, stamp_ns)` says "new" (a higher number), "restart" (a lower or equal
    number with a newer stamp: the source restarted, e.g. a camera driver; reported as
    `source_restart`) or "stale" (neither newer: an older or duplicate input, reported as
    `out_of_order`, to be skipped); `take(number, stamp_ns)` records the input taken.
    Streams without numbers pass the stamp as both.
    """

    def __init__(self, problems: ProblemLog, what: str) -> None:
        self.problems = problems
        self.what = what
        self.number: int | None = None
        self.stamp_ns: int | None = None

    def check(self, number: int, stamp_ns: int) -> str:
        """ "new", "restart" or "stale" (the last two reported)."""
        if self.number is None or number > self.number:
            return "new"
        if stamp_ns > self.stamp_ns:
            self.problems.report(
                "source_restart", f"{self.what} numbers restarted at {number} (last {self.number})"
            )
            return "restart"
        self.problems.report(
            "out_of_order", f"{self.what} {number} is not newer than {self.number}; skipped"
        )
        return "stale"

    def take(self, number: int, stamp_ns: int) -> None:
        """The input (number, stamp) was taken."""
        self.number, self.stamp_ns = number, stamp_ns


def _take(subscription: Subscription) -> tuple | None:
    """The next input DDS holds for `subscription` as (message, info), or None (what the
    executor does to take one)."""
    try:
        with subscription.handle:
            return subscription.handle.take_message(subscription.msg_type, subscription.raw)
    except InvalidHandle:  # destroyed meanwhile
        return None


def take_waiting(subscription: Subscription) -> list:
    """Every message DDS holds for `subscription` (oldest first), taken now: for a
    subscription of a node that no executor spins, read when its owner wants (its queue
    depth bounds what waits; with depth 1, the newest message only)."""
    return [message for message, _ in take_waiting_received(subscription)]


def take_waiting_received(subscription: Subscription) -> list[tuple[Any, int]]:
    """`take_waiting` with each message's reception time (ns, system clock, as DDS
    stamped it on arrival; the time of the take where the middleware gives none)."""
    out = []
    while (taken := _take(subscription)) is not None:
        out.append((taken[0], int(taken[1].get("received_timestamp", 0)) or time.time_ns()))
    return out


def drain_inputs(node: Node, quiet_s: float = DRAIN_QUIET_S, limit_s: float = DRAIN_LIMIT_S) -> int:
    """Run the callbacks of every input DDS delivered to `node` and its executor has not
    taken yet, until none has arrived for `quiet_s` (at most `limit_s`); how many."""

    def run_callbacks() -> int:
        found = 0
        for subscription in list(node.subscriptions):
            while (taken_input := _take(subscription)) is not None:
                message, info = taken_input
                if subscription._callback_type is Subscription.CallbackType.WithMessageInfo:
                    subscription.callback(message, info)
                else:
                    subscription.callback(message)
                found += 1
        return found

    return drain(run_callbacks, quiet_s, limit_s)


def drain(
    work_waiting: Callable[[], int], quiet_s: float = DRAIN_QUIET_S, limit_s: float = DRAIN_LIMIT_S
) -> int:
    """Call `work_waiting` (it works the inputs that wait and says how many) until none has
    come for `quiet_s` (at most `limit_s`); how many in all."""
    taken, start = 0, time.monotonic()
    last = start
    while time.monotonic() - last < quiet_s and time.monotonic() - start < limit_s:
        found = work_waiting()
        if found:
            taken, last = taken + found, time.monotonic()
        else:
            time.sleep(0.01)
    return taken


def flush_outputs(node: Node, timeout_s: float = FLUSH_TIMEOUT_S) -> bool:
    """Wait until the readers of every reliable publisher of `node` acknowledged what it
    sent (at most `timeout_s` in all); whether they all did."""
    deadline = time.monotonic() + timeout_s
    acknowledged = True
    for publisher in list(node.publishers):
        if publisher.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
            continue
        left = max(deadline - time.monotonic(), 0.0)
        acknowledged &= bool(publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))))
    return acknowledged


def finish(node: Node) -> None:
    """A stopping node's last work (see the module docstring): inputs drained through the
    callbacks and through each of `node.drains` (functions that work what waits on
    subscriptions no executor spins and say how many), `node.inboxes` worked empty,
    reliable outputs acknowledged."""
    drain_inputs(node)
    for work_waiting in getattr(node, "drains", ()):
        drain(work_waiting)
    for inbox in getattr(node, "inboxes", ()):
        inbox.finish()
    if not flush_outputs(node):
        node.get_logger().warning("stopping before every reader acknowledged the outputs")


class ThrottledCopy:
    """A second topic (`<topic>_throttle`) carrying at most `rate_hz` of the messages
    published on `topic`, and only while someone subscribes to it: `topic_tools
    throttle`'s idea inside the publishing node. A live view showing 15 camera frames per
    second is handed 15 of the 60 by DDS (each 2 MB frame a reader does not get is a copy
    saved), and costs the publisher nothing while no one looks. Call `offer(message)`
    after each publish on `topic` (a message object or its serialized bytes); the
    subscriber count is asked once per period, not per message."""

    def __init__(
        self, node: Node, msg_type: type, topic: str, qos: QoSProfile, rate_hz: float
    ) -> None:
        self.publisher = output_publisher(node, msg_type, topic + THROTTLE_SUFFIX, qos)
        self.period_s = 1.0 / rate_hz
        self.published = 0
        self._due = 0.0

    def offer(self, message: Any) -> None:
        """Publish `message` on the throttled topic if one is due and someone listens."""
        now = time.monotonic()
        if now < self._due:
            return
        # one period after the last due time (an even rate), or after now past a pause
        self._due = (now if now - self._due > self.period_s else self._due) + self.period_s
        if self.publisher.get_subscription_count() > 0:
            self.publisher.publish(message)
            self.published += 1


class GuardedThread(threading.Thread):
    """A node's worker thread (daemon). An exception in `work` is logged with its traceback
    and stops the node (its context shut down, `error` set, and `run_node` exits with 1),
    instead of a thread that dies silently while the node spins on (a player that never
    ends, a bring-up waiting for it). Nodes list their workers in `self.workers`."""

    def __init__(self, node: Node, work: Callable[[], None], name: str) -> None:
        super().__init__(name=name, daemon=True)
        self.node = node
        self.work = work
        self.error: BaseException | None = None

    def run(self) -> None:
        """`work`, guarded."""
        try:
            self.work()
        except Exception as err:  # any failure of the worker stops the node, said loudly
            self.error = err
            trace = "".join(traceback.format_exception(err)).rstrip()
            self.node.get_logger().error(f"{self.name} thread failed, stopping: {trace}")
            self.node.context.try_shutdown()


class Inbox:
    """Inputs taken off DDS at once by the executor, worked in order on their own thread.

    A callback that works on its input holds the executor: while it works, DDS keeps the
    next inputs in the subscription's queue (KEEP_LAST depth) and silently overwrites the
    oldest once it is full (measured: a biomech node 12 frames short of 3572 after short
    stalls of a loaded machine, counted nowhere). `put` only queues, so the executor
    drains DDS at once; `capacity` bounds the backlog, and so the delay: a full inbox drops
    its oldest input, and `put` says so (the caller counts it). capacity 1 is a mailbox
    that always holds the newest input. `handle(item)` runs on a `GuardedThread` (append
    `thread` to the node's `workers`, the inbox to its `inboxes`); an exception it lets
    out stops the node. `finish` works what is queued, then closes; `close` stops the
    worker after the item in hand, what is left is `pending`.
    """

    def __init__(self, node: Node, handle: Callable[[Any], None], capacity: int, name: str) -> None:
        if capacity < 1:
            raise NodeConfigError(f"{name}: an inbox needs a capacity of at least 1")
        self.handle = handle
        self._items: deque[Any] = deque()
        self.capacity = capacity
        self._wake = threading.Condition()
        self._stop = False
        self._busy = False  # an item in hand
        self.thread = GuardedThread(node, self._work, name)
        self.thread.start()

    def put(self, item: Any) -> bool:
        """Queue `item`; False when the oldest queued input was dropped to make room."""
        with self._wake:
            kept = len(self._items) < self.capacity
            if not kept:
                self._items.popleft()
            self._items.append(item)
            self._wake.notify_all()
        return kept

    @property
    def pending(self) -> int:
        """Inputs queued and not yet worked on."""
        with self._wake:
            return len(self._items)

    def finish(self, timeout_s: float = 2.0) -> None:
        """Work every queued item (waits at most `timeout_s`), then close."""
        deadline = time.monotonic() + timeout_s
        with self._wake:
            while (self._items or self._busy) and self.thread.is_alive():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._wake.wait(min(left, SPIN_PERIOD_S))
        self.close(max(deadline - time.monotonic(), 0.1))

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the worker once the item in hand is done (waits at most `timeout_s`)."""
        with self._wake:
            self._stop = True
            self._wake.notify_all()
        if self.thread.is_alive() and threading.current_thread() is not self.thread:
            self.thread.join(timeout=timeout_s)

    def _work(self) -> None:
        while True:
            with self._wake:
                while not self._items and not self._stop:
                    self._wake.wait(SPIN_PERIOD_S)
                if self._stop:
                    return
                item = self._items.popleft()
                self._busy = True
            try:
                self.handle(item)
            finally:
                with self._wake:
                    self._busy = False
                    self._wake.notify_all()


def inputs_node(node: Node) -> Node:
    """A second node of `node`'s process, `<name>_inputs`, for subscriptions no executor
    spins (read by `take_waiting` or an `InputLoop`); no parameter services of its own."""
    return Node(f"{node.get_name()}_inputs", context=node.context, start_parameter_services=False)


def unused_callback(_: object) -> None:
    """The callback of a subscription no executor spins (its messages are taken by
    `take_waiting` or an `InputLoop`)."""


class InputLoop:
    """A node's main input worked on its own thread, straight from DDS.

    `subscription` belongs to a node no executor spins (`inputs_node`). The thread waits
    on a wait set of its own holding just that subscription (what `rclpy.wait_for_message`
    does), takes every message waiting and calls `handle(batch)`: (message, reception time) pairs of
    `take_waiting_received`, oldest first, at least one. An executor
    pays for each message a wait set rebuilt from every entity of the node, a task and
    its callback-group checks, then a hand-over to the worker: ~0.5 ms of CPU per 60 Hz
    frame in the tracker node, measured with py-spy. What waits while `handle` works is
    kept by DDS (the subscription's KEEP_LAST depth bounds it: a longer backlog loses its
    oldest messages there, uncounted, so give the subscription the depth the node may fall
    behind by). The same `finish` / `close` / `thread` as an `Inbox` (list it in the node's
    `inboxes` and `workers`); an exception `handle` lets out stops the node.
    """

    def __init__(
        self,
        node: Node,
        subscription: Subscription,
        handle: Callable[[list[tuple[Any, int]]], None],
        name: str,
    ) -> None:
        self.subscription = subscription
        self.handle = handle
        self._context = node.context
        self._guard = GuardCondition(None, None, context=node.context)  # wakes it to stop
        self._wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, node.context.handle)
        self._stop = self._finishing = False
        self.thread = GuardedThread(node, self._work, name)
        self.thread.start()

    def _wait(self, timeout_s: float) -> None:
        """Until a message waits, a wake or `timeout_s`."""
        with ExitStack() as handles:
            handles.enter_context(self.subscription.handle)
            handles.enter_context(self._guard.handle)
            wait_set = self._wait_set
            wait_set.clear_entities()
            wait_set.add_subscription(self.subscription.handle)
            wait_set.add_guard_condition(self._guard.handle)
            wait_set.wait(int(timeout_s * 1e9))

    def _work(self) -> None:
        while not self._stop and self._context.ok():
            try:
                batch = take_waiting_received(self.subscription)
                if not batch:
                    if self._finishing:
                        return
                    self._wait(SPIN_PERIOD_S)
                    continue
            except (InvalidHandle, RuntimeError):  # the context or the node went meanwhile
                return
            self.handle(batch)

    def finish(self, timeout_s: float = 2.0) -> None:
        """Work what waits (at most `timeout_s`), then stop."""
        self._finishing = True
        self._guard.trigger()
        self.thread.join(timeout=timeout_s)
        self.close()

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the thread once the batch in hand is worked (waits at most `timeout_s`)."""
        self._stop = True
        self._guard.trigger()
        if self.thread.is_alive() and threading.current_thread() is not self.thread:
            self.thread.join(timeout=timeout_s)

    def discard_waiting(self) -> int:
        """Take and drop what waits after the thread stopped; how many (`left_at_stop`)."""
        return len(take_waiting(self.subscription))
