"""Session mapping: which model, and how a session's data feeds it (YAML).

A mapping file names the model (the generated default or any bioMod) and
connects the session's names to the model's:

    model: default                    # or a .bioMod path, relative to this file
    model_options: {side: left, height_m: 1.76, mass_kg: 70.2, thorax: free}
    markers:                          # session marker -> model technical marker
      xiph: xiph                      # (or null: a model marker with no input)
    emg:                              # EMG channel -> model muscle
      deltoid_anterior: DELT1
    mvc_v: {deltoid_anterior: 0.00021}   # optional MVC per channel (V)
    force_sensor:
      marker: hand_grip               # or segment: radius + point_m: [x, y, z]
      sensor_to_lab: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]
      measures: hand_on_sensor        # or sensor_on_hand (the force on the hand)
    camera_to_lab: [[...4x4...]]      # optional: camera optical frame -> lab
    unactuated_dofs: [thorax_TransX]  # DoFs no muscle drives (unbounded residuals)

Every model technical marker must appear as a value (or be mapped from
`null`), so a missing marker is a decision, not an accident. Unknown names
raise `MappingError` listing the valid ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from biomech_pipeline.dynamics import HandForce
from biomech_pipeline.model import BiomechModel, ModelError
from biomech_pipeline.model_builder import ModelOptions
from biomech_pipeline.model_data import RECORDED_MUSCLES, RGBD_MARKERS
from biomech_pipeline.static_optimization import SoSettings


class MappingError(ValueError):
    """A mapping that does not fit its model or session (names, shapes, types)."""


def _transform(value: Any, name: str) -> np.ndarray:
    matrix = np.asarray(value, dtype=np.float64)
    if matrix.shape != (4, 4):
        raise MappingError(f"{name} has shape {matrix.shape}; expected a 4x4 homogeneous matrix")
    return matrix


@dataclass(frozen=True)
class SessionMapping:
    """A parsed mapping; `model` is loaded and every name checked against it."""

    model: BiomechModel
    markers: dict[str, str | None]
    emg: dict[str, str]
    mvc_v: dict[str, float]
    hand: HandForce
    camera_to_lab: np.ndarray
    unactuated_dofs: tuple[str, ...]
    source: Path | None = None
    model_options: ModelOptions = field(default_factory=ModelOptions)

    @classmethod
    def default(cls, options: ModelOptions | None = None) -> SessionMapping:
        """The default model fed by the RGBD marker set and the paper's 8 EMG channels."""
        options = options or ModelOptions()
        return cls.from_dict(
            {
                "model": "default",
                "model_options": options.__dict__,
                "markers": {m.name: m.name for m in RGBD_MARKERS},
                "emg": dict(RECORDED_MUSCLES),
                "force_sensor": {"marker": "hand_grip"},
            }
        )

    @classmethod
    def load(cls, path: Path | str) -> SessionMapping:
        """Read a mapping YAML file."""
        path = Path(path)
        try:
            content = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, yaml.YAMLError) as err:
            raise MappingError(f"cannot read mapping {path}: {err}") from err
        if not isinstance(content, dict):
            raise MappingError(f"mapping {path} must be a YAML mapping at the top level")
        return cls.from_dict(content, base=path.parent, source=path)

    @classmethod
    def from_dict(
        cls, content: dict, base: Path | None = None, source: Path | None = None
    ) -> SessionMapping:
        """Build from parsed YAML content (relative paths resolved against `base`)."""
        known = {
            "model",
            "model_options",
            "markers",
            "emg",
            "mvc_v",
            "force_sensor",
            "camera_to_lab",
            "unactuated_dofs",
        }
        unknown = set(content) - known
        if unknown:
            raise MappingError(f"unknown mapping keys {sorted(unknown)}; known: {sorted(known)}")
        options = ModelOptions(**(content.get("model_options") or {}))
        model_entry = content.get("model", "default")
        try:
            if model_entry == "default":
                model = BiomechModel.default(options)
            else:
                path = Path(model_entry)
                model = BiomechModel.load(path if path.is_absolute() else (base or Path()) / path)
            model.require_affine_muscles()
        except ModelError as err:
            raise MappingError(str(err)) from err
        markers = cls._check_markers(model, content.get("markers") or {})
        emg = dict(content.get("emg") or {})
        bad_muscles = sorted(set(emg.values()) - set(model.names.muscles))
        if bad_muscles:
            raise MappingError(
                f"EMG channels map to unknown muscles {bad_muscles}; model muscles:"
                f" {', '.join(model.names.muscles)}"
            )
        mvc = {str(k): float(v) for k, v in (content.get("mvc_v") or {}).items()}
        if set(mvc) - set(emg):
            raise MappingError(f"mvc_v names channels {sorted(set(mvc) - set(emg))} not in emg")
        hand = cls._hand(model, content.get("force_sensor") or {"marker": "hand_grip"})
        camera_to_lab = _transform(content.get("camera_to_lab", np.eye(4)), "camera_to_lab")
        default_root = tuple(d for d in model.names.dofs if d.startswith("thorax_"))
        unactuated = tuple(content.get("unactuated_dofs", default_root))
        bad_dofs = sorted(set(unactuated) - set(model.names.dofs))
        if bad_dofs:
            raise MappingError(
                f"unactuated_dofs {bad_dofs} are not model DoFs: {', '.join(model.names.dofs)}"
            )
        return cls(model, markers, emg, mvc, hand, camera_to_lab, unactuated, source, options)

    @staticmethod
    def _check_markers(model: BiomechModel, markers: dict) -> dict[str, str | None]:
        technical = model.names.technical_markers
        result = {str(k): (None if v is None else str(v)) for k, v in markers.items()}
        targets = [v for v in result.values() if v is not None]
        unknown = sorted(set(targets) - set(technical))
        if unknown:
            raise MappingError(
                f"markers map to {unknown}, which are not technical markers of the model;"
                f" technical markers: {', '.join(technical)}"
            )
        duplicates = sorted({t for t in targets if targets.count(t) > 1})
        if duplicates:
            raise MappingError(f"several session markers map to {duplicates}")
        unfed = [m for m in technical if m not in targets]
        declared_missing = [k for k, v in result.items() if v is None]
        undeclared = sorted(set(unfed) - set(declared_missing))
        if undeclared:
            raise MappingError(
                f"model markers {undeclared} receive no session marker; map one to each, or"
                " list them with a null value (e.g. `C7: null`) to run without them"
            )
        return result

    @staticmethod
    def _hand(model: BiomechModel, entry: dict) -> HandForce:
        transform = _transform(entry.get("sensor_to_lab", np.eye(4)), "force_sensor.sensor_to_lab")
        measures = str(entry.get("measures", "hand_on_sensor"))
        try:
            if "marker" in entry:
                return HandForce.at_marker(model, str(entry["marker"]), transform, measures)
            segment = str(entry.get("segment", ""))
            model.segment_index(segment)
            point = tuple(float(c) for c in entry.get("point_m", (0.0, 0.0, 0.0)))
            if len(point) != 3:
                raise MappingError(f"force_sensor.point_m has {len(point)} values; expected 3")
            return HandForce(segment, point, transform, measures)
        except ModelError as err:
            raise MappingError(f"force_sensor: {err}") from err

    @property
    def informed_muscles(self) -> tuple[str, ...]:
        """Model muscles informed by EMG, in `emg` channel order."""
        return tuple(self.emg.values())

    def so_settings(self, base: SoSettings | None = None) -> SoSettings:
        """Static-optimization settings with this mapping's unactuated DoFs."""
        base = base or SoSettings()
        return SoSettings(**{**base.__dict__, "unbounded_dofs": self.unactuated_dofs})

    def marker_index(self, session_names: list[str] | tuple[str, ...]) -> np.ndarray:
        """For each model technical marker, its index in `session_names` (-1: not given)."""
        position = {name: i for i, name in enumerate(session_names)}
        source = {v: k for k, v in self.markers.items() if v is not None}
        return np.array(
            [position.get(source.get(m, ""), -1) for m in self.model.names.technical_markers]
        )

    def model_markers(self, session_markers_m: np.ndarray, index: np.ndarray) -> np.ndarray:
        """Session markers (n_session, 3) -> model technical order (n_technical, 3), NaN-filled."""
        out = np.full((index.size, 3), np.nan)
        present = index >= 0
        out[present] = session_markers_m[index[present]]
        return out

    def lab_markers(
        self,
        names: tuple[str, ...],
        positions_m: np.ndarray,
        measured: np.ndarray,
        camera_to_lab: np.ndarray | None = None,
    ) -> np.ndarray:
        """Camera-frame markers (n, 3) -> model technical order in the lab (n_technical, 3).

        measured: (n,) bool, False markers become NaN (predictions are not measurements);
        camera_to_lab: 4x4 (default: the mapping's).
        """
        transform = self.camera_to_lab if camera_to_lab is None else camera_to_lab
        lab = np.asarray(positions_m, dtype=np.float64) @ transform[:3, :3].T + transform[:3, 3]
        lab[~np.asarray(measured, dtype=bool)] = np.nan
        return self.model_markers(lab, self.marker_index(names))

    def emg_index(self, channel_names: list[str] | tuple[str, ...]) -> np.ndarray:
        """For each mapped EMG channel, its row in a block with `channel_names`."""
        missing = [c for c in self.emg if c not in channel_names]
        if missing:
            raise MappingError(f"EMG channels {missing} are not in the session {channel_names}")
        return np.array([list(channel_names).index(c) for c in self.emg])
