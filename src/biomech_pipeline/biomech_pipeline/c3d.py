"""Reading C3D files: one reader and one unit rule for every command of the workspace.

`read_c3d_file(path)` gives a `C3dData`: marker labels, points (n_frames, n_markers, 3) in
metres with NaN in gaps (C3D stores a gap as zeros), the point rate (Hz), analog labels,
analogs (n_channels, n_samples) in the file's units and the analog rate (Hz, 0 without
analogs). Units: POINT:UNITS mm, cm or m, in any case, missing means mm (the C3D
default); any other unit is an error, never a guess. `write_c3d_file` writes marker
trajectories (in mm) and analogs: the synthetic sessions' C3D files and the tests'.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

UNIT_TO_M = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}


class C3dError(ValueError):
    """A C3D file that cannot be read or whose units are unknown."""


@dataclass(frozen=True)
class C3dData:
    """What the workspace reads of a C3D file (module docstring)."""

    labels: list[str]
    points_m: np.ndarray  # (n_frames, n_markers, 3), NaN in gaps
    rate_hz: float
    analog_labels: list[str]
    analogs: np.ndarray  # (n_channels, n_samples)
    analog_rate_hz: float


def read_c3d_file(path: Path) -> C3dData:
    """Read a C3D file (module docstring); C3dError when unreadable or in unknown units."""
    import ezc3d

    try:
        c3d = ezc3d.c3d(str(path))
    except (OSError, RuntimeError, ValueError) as err:
        raise C3dError(f"cannot read {path}: {err}") from err
    parameters = c3d["parameters"]
    units = parameters["POINT"]["UNITS"]["value"]
    unit = (units[0] if len(units) else "mm").strip().lower()
    if unit not in UNIT_TO_M:
        raise C3dError(f"{path}: POINT:UNITS is {unit!r}; expected mm, cm or m")
    points = np.transpose(c3d["data"]["points"][:3], (2, 1, 0)) * UNIT_TO_M[unit]
    points[np.all(points == 0.0, axis=2)] = np.nan
    analogs = c3d["data"]["analogs"]
    analogs = analogs[0] if analogs.size else np.zeros((0, 0))
    return C3dData(
        labels=[str(x) for x in parameters["POINT"]["LABELS"]["value"]],
        points_m=points,
        rate_hz=float(parameters["POINT"]["RATE"]["value"][0]),
        analog_labels=[str(x) for x in parameters["ANALOG"]["LABELS"]["value"]],
        analogs=analogs,
        analog_rate_hz=float(parameters["ANALOG"]["RATE"]["value"][0]) if analogs.size else 0.0,
    )


def write_c3d_file(
    path: Path,
    names: list[str],
    points_m: np.ndarray,
    rate: float,
    analog_names: tuple[str, ...] = (),
    analogs: np.ndarray | None = None,
    analog_rate: float = 2160.0,
) -> None:
    """A C3D of marker trajectories (n_frames, n_markers, 3) m, stored in mm, at `rate` Hz,
    with optional analog channels (n_channels, n_samples) at `analog_rate`; NaN points
    are written as gaps (zeros, as C3D stores them)."""
    import ezc3d

    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = tuple(names)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    data = np.ones((4, len(names), points_m.shape[0]))
    data[:3] = np.nan_to_num(np.transpose(points_m, (2, 1, 0)) * 1000.0, nan=0.0)
    c3d["data"]["points"] = data
    if analogs is not None:
        c3d["parameters"]["ANALOG"]["RATE"]["value"] = [analog_rate]
        c3d["parameters"]["ANALOG"]["LABELS"]["value"] = tuple(analog_names)
        c3d["data"]["analogs"] = analogs[None]
    c3d.write(str(path))
