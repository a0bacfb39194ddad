"""Deterministic sample messages of any ROS 2 type, built without the code under test.

`sample(type_name, seed)` walks the field types that rosidl generated for the
rclpy class (`get_fields_and_field_types()`) and draws values from a seeded
generator into a plain tree (`Sample`). Two independent builders turn a tree
into message objects: `to_rclpy` (generated classes) and `to_rosbags`
(a rosbags typestore). The tests compare what rclpy and rosbags make of the
same tree: serialized bytes, type hashes, and messages after transport.
"""

from __future__ import annotations

import importlib
import string
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from ament_index_python.packages import get_package_share_directory

# rosidl primitive name -> numpy dtype (as rosbags stores arrays of it)
NUMPY_TYPES = {
    "boolean": np.bool_,
    "octet": np.uint8,
    "char": np.uint8,
    "uint8": np.uint8,
    "int8": np.int8,
    "uint16": np.uint16,
    "int16": np.int16,
    "uint32": np.uint32,
    "int32": np.int32,
    "uint64": np.uint64,
    "int64": np.int64,
    "float": np.float32,
    "double": np.float64,
}
STRING_TYPES = ("string", "wstring")


@dataclass
class Sample:
    """A message value tree: its type (`pkg/msg/Name`) and field values."""

    type_name: str
    fields: dict[str, Any] = field(default_factory=dict)


def message_class(type_name: str) -> type:
    """Import the rclpy-generated class of `pkg/msg/Name` or `pkg/srv/Name_Request`."""
    package, kind, name = type_name.split("/")
    module = importlib.import_module(f"{package}.{kind}")
    if kind == "srv" and name.endswith(("_Request", "_Response")):
        service, part = name.rsplit("_", 1)
        return getattr(getattr(module, service), part)
    return getattr(module, name)


def _full_name(rosidl_name: str) -> str:
    package, name = rosidl_name.split("/")
    return f"{package}/msg/{name}"


def _parse(type_string: str) -> tuple[str, str, int | None]:
    """(kind, element type, length): kind in scalar / sequence / array."""
    if type_string.startswith("sequence<"):
        inner = type_string[len("sequence<") : -1]
        if "," in inner:  # bounded sequence
            inner, bound = inner.split(",")
            return "sequence", inner.strip(), int(bound)
        return "sequence", inner, None
    if type_string.endswith("]"):
        inner, length = type_string[:-1].split("[")
        return "array", inner, int(length)
    return "scalar", type_string, None


def _value(element: str, rng: np.random.Generator, depth: int) -> Any:
    if element in NUMPY_TYPES:
        dtype = np.dtype(NUMPY_TYPES[element])
        if dtype == np.bool_:
            return bool(rng.integers(0, 2))
        if dtype.kind == "f":
            return float(dtype.type(rng.normal(0.0, 100.0)))
        info = np.iinfo(dtype)
        return int(rng.integers(info.min, info.max, endpoint=True, dtype=dtype))
    if element in STRING_TYPES:
        letters = string.ascii_letters + string.digits + "_ /."
        return "".join(rng.choice(list(letters), size=int(rng.integers(0, 12))))
    return sample(_full_name(element), rng, depth + 1)


def sample(type_name: str, rng: np.random.Generator | int, depth: int = 0) -> Sample:
    """A random but reproducible value tree of `type_name` (seed or generator)."""
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    cls = message_class(type_name)
    result = Sample(type_name)
    for name, type_string in cls.get_fields_and_field_types().items():
        kind, element, length = _parse(type_string)
        if kind == "scalar":
            result.fields[name] = _value(element, rng, depth)
        else:
            if kind == "sequence":
                limit = 40 if element in ("uint8", "octet") else 5
                limit = 2 if depth > 1 else limit
                count = int(rng.integers(0, (length or limit) + 1))
            else:
                count = length
            result.fields[name] = [_value(element, rng, depth) for _ in range(count)]
    return result


def to_rclpy(tree: Sample) -> Any:
    """The rclpy message of a value tree (lists are accepted by rclpy setters)."""
    cls = message_class(tree.type_name)
    kwargs = {}
    for name, value in tree.fields.items():
        if isinstance(value, Sample):
            kwargs[name] = to_rclpy(value)
        elif isinstance(value, list) and value and isinstance(value[0], Sample):
            kwargs[name] = [to_rclpy(v) for v in value]
        else:
            kwargs[name] = value
    return cls(**kwargs)


def to_rosbags(tree: Sample, typestore: Any) -> Any:
    """The rosbags message of a value tree: numeric arrays as numpy arrays."""
    cls = message_class(tree.type_name)
    field_types = cls.get_fields_and_field_types()
    kwargs = {}
    for name, value in tree.fields.items():
        kind, element, _ = _parse(field_types[name])
        if isinstance(value, Sample):
            kwargs[name] = to_rosbags(value, typestore)
        elif kind == "scalar":
            kwargs[name] = value
        elif element in NUMPY_TYPES:
            kwargs[name] = np.array(value, dtype=NUMPY_TYPES[element])
        elif element in STRING_TYPES:
            kwargs[name] = list(value)
        else:
            kwargs[name] = [to_rosbags(v, typestore) for v in value]
    return typestore.types[tree.type_name](**kwargs)


def interface_types(kind: str) -> list[str]:
    """Every `rgbd_msgs/<kind>/*` type (kind: msg or srv) of the installed package."""
    share = Path(get_package_share_directory("rgbd_msgs"))
    return sorted(f"rgbd_msgs/{kind}/{p.stem}" for p in (share / kind).glob(f"*.{kind}"))


def cdr_layout(tree: Sample) -> tuple[int, list[bool]]:
    """Length and data-byte mask of the CDR (XCDR1, little-endian) encoding of a tree.

    Computed from the type rules alone: primitives align to their size (at most
    8) relative to the body after the 4-byte encapsulation header; strings and
    sequences start with a 4-byte-aligned uint32 count; an empty sequence adds
    no element alignment. `mask[i]` is False for alignment padding, whose
    content CDR leaves unspecified.
    """
    mask = [True] * 4  # encapsulation header

    def align(size: int) -> None:
        while (len(mask) - 4) % size:
            mask.append(False)

    def primitive(element: str) -> None:
        size = np.dtype(NUMPY_TYPES[element]).itemsize
        align(min(size, 8))
        mask.extend([True] * size)

    def value(element: str, item: Any) -> None:
        if element in NUMPY_TYPES:
            primitive(element)
        elif element in STRING_TYPES:
            primitive("uint32")
            mask.extend([True] * (len(item.encode()) + 1))
        else:
            walk(item)

    def walk(node: Sample) -> None:
        field_types = message_class(node.type_name).get_fields_and_field_types()
        for name, item in node.fields.items():
            kind, element, _ = _parse(field_types[name])
            if kind == "scalar":
                value(element, item)
                continue
            if kind == "sequence":
                primitive("uint32")
            for entry in item:
                value(element, entry)

    walk(tree)
    return len(mask), mask


def camera_frame(seed: int) -> Any:
    """A full-size D455-like RGBD frame (848x480) with seeded random pixels."""
    from rgbd_camera.frames import CameraIntrinsics, RgbdFrame

    rng = np.random.default_rng(seed)
    intrinsics = CameraIntrinsics(848, 480, 420.1, 419.7, 421.3, 243.9, "plumb_bob")
    return RgbdFrame(
        stamp_ns=1_765_000_000_000_000_000 + seed,
        frame_number=seed,
        color=rng.integers(0, 256, (480, 848, 3), dtype=np.uint8),
        depth=rng.integers(0, 65536, (480, 848), dtype=np.uint16),
        depth_scale_m=0.001,
        intrinsics=intrinsics,
    )
