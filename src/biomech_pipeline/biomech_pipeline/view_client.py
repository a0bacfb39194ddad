"""A client of the Foxglove WebSocket protocol (ROS-free): what the Foxglove app receives.

`ViewClient(ws)` on an open `websockets` connection (subprotocol `foxglove.sdk.v1`)
subscribes to every channel the server advertises and decodes each message with the
schema the server sent with it (protobuf descriptors or JSON), independently of the
Foxglove SDK that serves them: `messages[topic]` holds them in arrival order, `counts`
and `received_bytes` what came per topic and in all, `spans_s` when each topic's first
and last message came (monotonic s: its rate while sent) (with `decode=False` only those,
every channel subscribed: what a benchmark needs without the client's decoding cost).
Used by `biomech_pipeline.view_snapshot`, the live view's tests and
`benchmarks/bench_viewer.py`.
"""

from __future__ import annotations

import base64
import json
import struct
import time
from typing import Any

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # opcode of the protocol's binary message frames


def protobuf_class(channel: dict) -> type:
    """The message class of a protobuf channel, built from the descriptors it advertised."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


class ViewClient:
    """Subscribes to every channel as it is advertised; `read()` takes one server frame."""

    def __init__(self, ws: Any, decode: bool = True) -> None:
        self.ws = ws
        self.decode = decode
        self.closed = False
        self.counts: dict[str, int] = {}  # messages received per topic
        self.spans_s: dict[str, list[float]] = {}  # topic -> [first, last] arrival (monotonic s)
        self.received_bytes = 0  # binary frames, headers included
        self.server_info: dict = {}
        self.channels: dict[int, dict] = {}
        self.subscribed: dict[int, dict] = {}  # subscription id -> channel
        self.messages: dict[str, list] = {}
        self._decoders: dict[int, Any] = {}

    def read(self, timeout_s: float) -> bool:
        """One frame of the server; False when none came within the timeout or the server
        closed the connection (`closed`)."""
        from websockets.exceptions import ConnectionClosed

        try:
            frame = self.ws.recv(timeout=timeout_s)
        except TimeoutError:
            return False
        except ConnectionClosed:
            self.closed = True
            return False
        if isinstance(frame, str):
            self._on_json(json.loads(frame))
        elif frame[0] == MESSAGE_DATA:
            subscription, _log_time_ns = struct.unpack_from("<IQ", frame, 1)
            topic = self.subscribed[subscription]["topic"]
            self.counts[topic] = self.counts.get(topic, 0) + 1
            now = time.monotonic()
            self.spans_s.setdefault(topic, [now, now])[1] = now
            self.received_bytes += len(frame)
            if self.decode:
                decode = self._decoders[self.subscribed[subscription]["id"]]
                self.messages.setdefault(topic, []).append(decode(frame[13:]))
        return True

    def _on_json(self, message: dict) -> None:
        if message["op"] == "serverInfo":
            self.server_info = message
        elif message["op"] == "advertise":
            new = []
            for channel in message["channels"]:
                self.channels[channel["id"]] = channel
                if self.decode:
                    if channel["encoding"] == "protobuf":
                        self._decoders[channel["id"]] = protobuf_class(channel).FromString
                    elif channel["encoding"] == "json":
                        self._decoders[channel["id"]] = json.loads
                    else:
                        continue  # an encoding this client does not read: not subscribed
                sub = len(self.subscribed)
                self.subscribed[sub] = channel
                new.append({"id": sub, "channelId": channel["id"]})
            if new:
                self.ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
