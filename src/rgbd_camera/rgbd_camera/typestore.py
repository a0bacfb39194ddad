"""The `rosbags` typestore of this project: ROS 2 Jazzy types plus `rgbd_msgs`.

Custom types are registered from the installed `.msg` files of `rgbd_msgs`
(`share/rgbd_msgs/msg`), so bags written here carry the same definitions,
CDR layout and RIHS01 type hashes as the rclpy-generated classes.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

INTERFACE_PACKAGE = "rgbd_msgs"


class TypestoreError(RuntimeError):
    """The rgbd_msgs definitions could not be found or parsed."""


def installed_msg_dir() -> Path:
    """Folder of the installed `rgbd_msgs` `.msg` files (via the ament index)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        share = Path(get_package_share_directory(INTERFACE_PACKAGE))
    except PackageNotFoundError as err:
        raise TypestoreError(
            f"{INTERFACE_PACKAGE} is not installed in AMENT_PREFIX_PATH; build the workspace"
            " (make setup) and source env.sh, or pass msg_dir explicitly"
        ) from err
    return share / "msg"


@functools.lru_cache(maxsize=4)
def rgbd_typestore(msg_dir: Path | None = None) -> Any:
    """A Jazzy typestore with every `rgbd_msgs/msg/*` type registered (cached).

    msg_dir: folder of `.msg` files; default: the installed `rgbd_msgs`.
    """
    folder = Path(msg_dir) if msg_dir is not None else installed_msg_dir()
    files = sorted(folder.glob("*.msg"))
    if not files:
        raise TypestoreError(f"no .msg files in {folder}")
    typestore = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for path in files:
        name = f"{INTERFACE_PACKAGE}/msg/{path.stem}"
        try:
            types.update(get_types_from_msg(path.read_text(encoding="utf-8"), name))
        except Exception as err:  # rosbags raises several parser error types
            raise TypestoreError(f"cannot parse {path}: {err}") from err
    typestore.register(types)
    return typestore
