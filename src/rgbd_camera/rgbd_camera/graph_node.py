"""The rclpy side of the pip-only `ros2` (`rgbd_camera.ros2_cli`): `topic`, `node` and
`service` verbs through a short-lived node that looks at the graph."""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

from rgbd_camera.ros2_cli import (
    DISCOVERY_MAX_S,
    DISCOVERY_S,
    TRUNCATE,
    CliError,
    hz_text,
    message_yaml,
    set_fields,
)


class _Graph:
    """A short-lived rclpy node that looks at the graph."""

    def __init__(self) -> None:
        import rclpy

        self.rclpy = rclpy
        rclpy.init(args=["--ros-args", "--disable-rosout-logs"])
        self.node = rclpy.create_node(f"_ros2_cli_{os.getpid()}", start_parameter_services=False)

    def __enter__(self) -> _Graph:
        return self

    def __exit__(self, kind: type | None, *_: object) -> bool:
        """Shut down; True (the error swallowed) for Ctrl-C, and when it shut the context
        down under whatever was running (rclpy's signal handler: spin or create then fail)."""
        stopped = not self.rclpy.ok()
        try:
            self.node.destroy_node()
            self.rclpy.try_shutdown()
        except Exception:  # the signal handler shut the context down meanwhile
            stopped = True
        return kind is KeyboardInterrupt or (stopped and kind is not None and kind is not CliError)

    def discover(
        self, seconds: float = DISCOVERY_S, until: str | None = None, nodes: bool = False
    ) -> None:
        """Let discovery run (no ros2 daemon here): at least `seconds`, then on while the
        graph still changes, `until` (a topic) is not seen, with `nodes` no other node is,
        or no other node's topic is (a node's topics are discovered after the node: a
        listing of only the node's own topics was seen here), at most DISCOVERY_MAX_S:
        an empty graph is reported only after that."""
        start = time.monotonic()
        seen, changed = self._snapshot(), start
        own = set(seen[0])  # this node's topics (it is the only node at first)
        while True:
            self.spin(0.05)
            now = time.monotonic()
            current = self._snapshot()
            if current != seen:
                seen, changed = current, now
            settled = now - start >= seconds and now - changed >= 0.3
            found = until is None or until in self.topics()
            found = found and bool(set(current[0]) - own)
            if nodes:
                found = found and len(current[1]) > 1  # this node and another
            if (settled and found) or now - start >= DISCOVERY_MAX_S:
                return

    def spin(self, timeout_s: float) -> None:
        """One spin; KeyboardInterrupt once Ctrl-C has shut the context down."""
        if not self.rclpy.ok():
            raise KeyboardInterrupt
        self.rclpy.spin_once(self.node, timeout_sec=timeout_s)

    def _snapshot(self) -> tuple:
        names = self.node.get_node_names_and_namespaces()
        return tuple(sorted(self.topics())), tuple(sorted(names))

    def topics(self) -> dict[str, str]:
        """Topic -> type of every topic but this node's own."""
        return {name: types[0] for name, types in self.node.get_topic_names_and_types()}

    def wait_for_topic(self, topic: str) -> str:
        """The topic's type once a publisher is seen (ros2cli waits too)."""
        warned = False
        while True:
            self.discover(0.2)
            found = self.topics().get(topic)
            if found and self.node.count_publishers(topic):
                return found
            if not warned:
                print(
                    f"WARNING: topic [{topic}] does not appear to be published yet",
                    file=sys.stderr,
                    flush=True,
                )
                warned = True


def topic(argv: list[str]) -> None:
    """`ros2 topic list | echo | hz | info`."""
    parser = argparse.ArgumentParser(prog="ros2 topic")
    verbs = parser.add_subparsers(dest="verb", required=True)
    listing = verbs.add_parser("list")
    listing.add_argument("-t", "--show-types", action="store_true")
    echo = verbs.add_parser("echo")
    echo.add_argument("topic")
    echo.add_argument("--once", action="store_true")
    echo.add_argument("--truncate-length", type=int, default=TRUNCATE)
    hz = verbs.add_parser("hz")
    hz.add_argument("topic")
    hz.add_argument("--window", "-w", type=int, default=10000)
    info = verbs.add_parser("info")
    info.add_argument("topic")
    args = parser.parse_args(argv)
    with _Graph() as graph:
        if args.verb == "list":
            graph.discover()
            for name, kind in sorted(graph.topics().items()):
                print(f"{name} [{kind}]" if args.show_types else name)
        elif args.verb == "info":
            graph.discover(until=args.topic)
            kind = graph.topics().get(args.topic)
            if kind is None:
                raise CliError(f"Unknown topic '{args.topic}'")
            print(
                f"Type: {kind}\nPublisher count: {graph.node.count_publishers(args.topic)}\n"
                f"Subscription count: {graph.node.count_subscribers(args.topic)}"
            )
        elif args.verb == "echo":
            _echo(graph, args.topic, args.once, args.truncate_length)
        else:
            _hz(graph, args.topic, args.window)


def _subscription_qos(graph: _Graph, topic: str) -> Any:
    """A QoS that receives from the topic's publishers (reliable if they all are)."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    infos = graph.node.get_publishers_info_by_topic(topic)
    reliable = infos and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = infos and all(
        i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos
    )
    return QoSProfile(
        depth=10,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _echo(graph: _Graph, topic: str, once: bool, truncate: int) -> None:
    from rgbd_camera.ros_node import message_class

    kind = graph.wait_for_topic(topic)
    received: list[Any] = []

    def show(message: Any) -> None:
        print(message_yaml(message, truncate) + "---", flush=True)
        received.append(message)

    graph.node.create_subscription(
        message_class(kind), topic, show, _subscription_qos(graph, topic)
    )
    while not (once and received):
        graph.spin(0.1)


def _hz(graph: _Graph, topic: str, window: int) -> None:
    from rgbd_camera.ros_node import message_class

    kind = graph.wait_for_topic(topic)
    arrivals: list[float] = []
    graph.node.create_subscription(
        message_class(kind),
        topic,
        lambda _: arrivals.append(time.monotonic()),
        _subscription_qos(graph, topic),
        raw=True,
    )
    next_report = time.monotonic() + 1.0
    while True:
        graph.spin(0.05)
        if time.monotonic() < next_report:
            continue
        next_report += 1.0
        del arrivals[: -window - 1]
        if len(arrivals) < 2:
            print("no new messages", flush=True)
            continue
        print(hz_text(arrivals), flush=True)


def node(argv: list[str]) -> None:
    """`ros2 node list`."""
    parser = argparse.ArgumentParser(prog="ros2 node")
    verbs = parser.add_subparsers(dest="verb", required=True)
    verbs.add_parser("list")
    parser.parse_args(argv)
    with _Graph() as graph:
        graph.discover(nodes=True)
        own = graph.node.get_name()
        names = {
            f"{ns.rstrip('/')}/{name}"
            for name, ns in graph.node.get_node_names_and_namespaces()
            if name != own
        }
        for name in sorted(names):
            print(name)


def service(argv: list[str]) -> None:
    """`ros2 service call SERVICE TYPE [YAML]`."""
    import yaml

    from rgbd_camera.ros_node import message_class

    parser = argparse.ArgumentParser(prog="ros2 service")
    verbs = parser.add_subparsers(dest="verb", required=True)
    call = verbs.add_parser("call")
    call.add_argument("service")
    call.add_argument("type", help="e.g. rgbd_msgs/srv/ResetTracker")
    call.add_argument("values", nargs="?", default="{}", help="request fields as YAML")
    args = parser.parse_args(argv)
    kind = message_class(args.type)
    values = yaml.safe_load(args.values) or {}
    if not isinstance(values, dict):
        raise CliError(f"request {args.values!r}: expected a YAML mapping of fields")
    request = kind.Request()
    set_fields(request, values)
    with _Graph() as graph:
        client = graph.node.create_client(kind, args.service)
        if not client.service_is_ready():
            print("waiting for service to become available...", flush=True)
            while not client.wait_for_service(timeout_sec=1.0):
                graph.spin(0.0)  # KeyboardInterrupt after Ctrl-C
        print(f"requester: making request: {request!r}\n", flush=True)
        future = client.call_async(request)
        graph.rclpy.spin_until_future_complete(graph.node, future)
        print(f"response:\n{future.result()!r}\n")
