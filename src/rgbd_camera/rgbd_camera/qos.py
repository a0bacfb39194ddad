"""Quality-of-service settings without ROS: named profiles, and the rosbag2 metadata form.

The numeric values of the policies are those of rmw (and of rclpy's and
rosbags' enums): reliability 1 reliable / 2 best effort, durability 1
transient local / 2 volatile, history 1 keep last / 2 keep all.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

RELIABILITY = {"reliable": 1, "best_effort": 2}
DURABILITY = {"transient_local": 1, "volatile": 2}
HISTORY = {"keep_last": 1, "keep_all": 2}


class QosError(ValueError):
    """An unknown QoS profile or policy name."""


@dataclass(frozen=True)
class QosSpec:
    """One QoS profile: policy names as in `RELIABILITY` etc., queue depth (messages)."""

    reliability: str = "reliable"
    durability: str = "volatile"
    history: str = "keep_last"
    depth: int = 10

    def __post_init__(self) -> None:
        for value, table, policy in (
            (self.reliability, RELIABILITY, "reliability"),
            (self.durability, DURABILITY, "durability"),
            (self.history, HISTORY, "history"),
        ):
            if value not in table:
                raise QosError(f"{policy} {value!r}; expected one of {', '.join(table)}")
        if self.depth < 1:
            raise QosError(f"depth = {self.depth}; expected >= 1")

    @classmethod
    def named(cls, name: str, depth: int | None = None) -> QosSpec:
        """A named profile: SENSOR_DATA (best effort, depth 5), DEFAULT (reliable, 10),
        or LATCHED (reliable, transient local, 1); `depth` overrides the queue depth."""
        profiles = {
            "SENSOR_DATA": cls("best_effort", "volatile", "keep_last", 5),
            "DEFAULT": cls(),
            "LATCHED": cls("reliable", "transient_local", "keep_last", 1),
        }
        key = name.strip().upper()
        if key not in profiles:
            raise QosError(f"QoS profile {name!r}; expected one of {', '.join(profiles)}")
        profile = profiles[key]
        if depth is not None:
            profile = cls(profile.reliability, profile.durability, profile.history, int(depth))
        return profile

    def to_rosbags(self) -> Any:
        """A `rosbags.interfaces.Qos` for a bag connection's offered_qos_profiles."""
        from rosbags.interfaces import (
            Qos,
            QosDurability,
            QosHistory,
            QosLiveliness,
            QosReliability,
            QosTime,
        )

        infinite = QosTime(0x7FFFFFFF, 0xFFFFFFFF)
        return Qos(
            QosHistory(HISTORY[self.history]),
            self.depth,
            QosReliability(RELIABILITY[self.reliability]),
            QosDurability(DURABILITY[self.durability]),
            infinite,
            infinite,
            QosLiveliness.AUTOMATIC,
            infinite,
            False,
        )

    @classmethod
    def from_profile(cls, qos: Any) -> QosSpec:
        """The spec of a `rosbags.interfaces.Qos` or an rclpy `QoSProfile` (anything with
        reliability, durability, history and depth); unknown policies fall back to defaults."""
        tables = (RELIABILITY, DURABILITY, HISTORY)
        by_value = [{v: k for k, v in table.items()} for table in tables]
        base = cls()
        return cls(
            by_value[0].get(_enum_value(qos.reliability), base.reliability),
            by_value[1].get(_enum_value(qos.durability), base.durability),
            by_value[2].get(_enum_value(qos.history), base.history),
            max(int(qos.depth), 1),
        )


def _enum_value(policy: Any) -> int:
    """The number of a policy given as an Enum (rosbags) or an int."""
    return int(getattr(policy, "value", policy))
