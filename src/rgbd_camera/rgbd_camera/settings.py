"""A documented dataclass field: `setting(default, "meaning, unit")`.

Node settings are frozen dataclasses whose fields carry their description;
`rgbd_camera.ros_node.declare_parameters` turns each into a ROS parameter
with that description, and `--help` prints them.
"""

from __future__ import annotations

import dataclasses
from typing import Any


def setting(default: Any, doc: str) -> Any:
    """A dataclass field with a default and a one-line description."""
    return dataclasses.field(default=default, metadata={"doc": doc})
