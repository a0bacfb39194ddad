"""Tracker configuration: areas of the image, their filters, tracking settings (YAML).

    areas:
      - name: thorax
        rect_px: [x_min, y_min, x_max, y_max]     # color-image pixels, inclusive
        markers: [xiph, ster, clavsc]              # names of the markers inside
        filters:
          threshold: [150, 255]                    # grey levels kept as "white"
          least_channel: false                     # grey: the least colour channel (true)
                                                   # or the luminance (false)
          local_contrast_px: 0                     # and, with a window (px; 0: off), at
          min_contrast: 0                          # least this many levels above the
                                                   # local background
          blob_area_px: [8, 200]                   # accepted blob areas
          circularity: 0.1                         # min 4 pi area / perimeter^2
          convexity: 0.1                           # min area / convex hull area
          depth_range_m: [0.3, 1.6]                # pixels outside are background
          clahe_clip: 2.0                          # CLAHE clip limit (0: off)
          clahe_tile: 4                            # CLAHE tile grid size
          blur_kernel_px: 3                        # Gaussian blur kernel (0: off)
    gating_radius_px: 10.0                         # snap distance to a blob
    kalman: {process_noise: 1.0, measurement_noise: 0.005}
    rigid_groups:                                  # markers keeping their 3D distances (optional):
      - [xiph, ster, clavsc]                       # a detection breaking them is refused (a
      - [epic_l, larm_l, styl_r, styl_u]           # swap, a wrong blob); lost markers are found
    rigid_tolerance_m: 0.02                        # again among the free blobs that keep them
    marker_layout_m:                               # automatic labelling (optional): each marker's
      xiph: [0.045, 0.0, -0.175]                   # 3D position in one body pose (m, any frame;
      ...                                          # default: autolabel.DEFAULT_LAYOUT_M)
    tracking_model:                                # 3D correction (optional)
      segments:                                    # root first, parents before children
        - {name: thorax, markers: [xiph, ster, clavsc], translations: xyz, rotations: xyz}
        - {name: shoulder, parent: thorax, joint_at: clavsc, markers: [M1, M2, M3, clavac]}
        - ...
      noise_factor: 1.0e-8                         # biorbd EKF settings
      error_factor: 1.0e-5
      min_markers: 4                               # fewest detected markers for an update
      calibration_frames: 90                       # updates to find the joint centres (0: off)
      refine_iterations: 2                         # Gauss-Newton steps after each EKF update
    tracking:                                      # per-frame settings (optional, defaults:
      lost_after: 30                               # `TrackingSettings`), e.g. the paper's
      model_reject_px: 12.0                        # model gatings and seeding, off by default:
      model_gate_px: 15.0
      model_seeds_filters: true

`tracking_model: {}` selects the paper's four segments for the 13-marker set
(`tracking_model.DEFAULT_SEGMENTS`); without the key there is no 3D correction.

`TrackerConfig.load(path)` also reads the areas and markers of the original
tool's project JSON (`crops: [{name, area: [x_min, y_min, x_max, y_max],
filters, markers: [{name, pos: [row, col]}]}]`, positions relative to the
area; `original_project_labels` gives the positions as labels).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from marker_tracker.tracking_model import TrackingModelError, TrackingModelSettings


class ConfigError(ValueError):
    """An unusable tracker configuration."""


@dataclass(frozen=True)
class AreaFilters:
    """Image filters of one area (see the module docstring for units). least_channel: the
    grey image is the least of the three colour channels, not the luminance: a white or
    grey marker is about as bright in all three, lit skin is not (its blue far below its
    red), so a grey marker on skin stands out where the luminance leaves ~10 levels."""

    threshold: tuple[int, int] = (150, 255)
    blob_area_px: tuple[float, float] = (8.0, 200.0)
    circularity: float = 0.1
    convexity: float = 0.1
    depth_range_m: tuple[float, float] = (0.3, 1.6)
    clahe_clip: float = 2.0
    clahe_tile: int = 4
    blur_kernel_px: int = 3
    local_contrast_px: int = 0
    min_contrast: int = 0
    least_channel: bool = False

    def __post_init__(self) -> None:
        low, high = self.threshold
        if not (0 <= low < high <= 255):
            raise ConfigError(f"threshold {self.threshold}; expected 0 <= low < high <= 255")
        if not (0 < self.blob_area_px[0] < self.blob_area_px[1]):
            raise ConfigError(f"blob_area_px {self.blob_area_px}; expected 0 < min < max")
        if not (0 <= self.circularity <= 1 and 0 <= self.convexity <= 1):
            raise ConfigError("circularity and convexity are fractions in [0, 1]")
        if not (0 <= self.depth_range_m[0] < self.depth_range_m[1]):
            raise ConfigError(f"depth_range_m {self.depth_range_m}; expected 0 <= near < far")
        if self.blur_kernel_px < 0 or (self.blur_kernel_px and self.blur_kernel_px % 2 == 0):
            raise ConfigError(f"blur_kernel_px = {self.blur_kernel_px}; expected 0 or odd")
        if self.clahe_tile < 1 or self.clahe_clip < 0:
            raise ConfigError("clahe_tile must be >= 1 and clahe_clip >= 0")
        if self.local_contrast_px < 0 or (self.local_contrast_px and self.local_contrast_px < 3):
            raise ConfigError(f"local_contrast_px = {self.local_contrast_px}; expected 0 or >= 3")
        if not isinstance(self.least_channel, bool):
            raise ConfigError(f"least_channel = {self.least_channel!r}; expected true or false")
        if bool(self.local_contrast_px) != bool(self.min_contrast) or self.min_contrast < 0:
            raise ConfigError(
                f"local_contrast_px = {self.local_contrast_px}, min_contrast ="
                f" {self.min_contrast}: both on (> 0) or both 0"
            )


@dataclass(frozen=True)
class Area:
    """A rectangle of the color image (inclusive pixel bounds) and its markers."""

    name: str
    rect_px: tuple[int, int, int, int]
    markers: tuple[str, ...]
    filters: AreaFilters = field(default_factory=AreaFilters)

    def __post_init__(self) -> None:
        x0, y0, x1, y1 = self.rect_px
        if not (0 <= x0 < x1 and 0 <= y0 < y1):
            raise ConfigError(f"area {self.name}: rect_px {self.rect_px} is not x0 < x1, y0 < y1")
        if not self.markers:
            raise ConfigError(f"area {self.name} has no markers")


@dataclass(frozen=True)
class KalmanSettings:
    """Constant-velocity pixel Kalman: noise variances (px^2)."""

    process_noise: float = 1.0
    measurement_noise: float = 0.005


@dataclass(frozen=True)
class TrackingSettings:
    """lost_after: frames without a blob before a marker is LOST; LK window (px),
    pyramid levels and largest accepted LK error; depth window half-size (px) and
    largest accepted depth jump (m) per frame since the marker's last detected depth,
    accepted anyway after max_rejected_depths frames; partial_blob_share: a detected blob
    under that share of its marker's usual area is a sliver at an occluder's rim (its depth
    the farther surface at a depth edge, `marker_tracker.depth.depth_at`);
    3D correction: gate (px) of the second gating around model reprojections and
    largest distance (px) of a detected marker from the model's prediction (None: no
    such gating, the default, module docstring), the model-to-detection median
    distance (m) of a segment that restarts the EKF, model_seeds_filters: the model's
    reprojections of hidden markers also seed the Kalman filters and the optical flow
    (the paper's choice; off by default, module docstring); confirm_after_unseen:
    with rigid groups, a marker unseen for this many frames (dropped frames and refusals
    count) that snaps onto a blob again is believed only when its groups witness it: one
    marker tracked all along or two measured ones agree (else it stays PREDICTED: a
    marker coming back alone or with one other may have snapped onto a neighbour's blob);
    merged_blob_ratio: a blob two markers claim whose area (px) is at least this times
    the larger of their usual blob areas is their two blobs merged, and neither's;
    place_stuck_every: with rigid groups, every this many frames a group with a LOST
    member is placed again whole from its learned distances (0: never; tracker module
    docstring)."""

    lost_after: int = 30
    flow_window_px: int = 15
    flow_levels: int = 2
    flow_max_error: float = 30.0
    depth_window_px: int = 3
    max_depth_jump_m: float = 0.08
    max_rejected_depths: int = 10
    partial_blob_share: float = 0.5
    model_gate_px: float | None = None
    model_reject_px: float | None = None
    model_reset_distance_m: float = 0.03
    model_seeds_filters: bool = False
    confirm_after_unseen: int = 3
    merged_blob_ratio: float = 1.6
    place_stuck_every: int = 10

    def __post_init__(self) -> None:
        counts = ("lost_after", "flow_window_px", "depth_window_px", "confirm_after_unseen")
        bad = [k for k in counts if int(getattr(self, k)) < 1]
        bad += [
            k
            for k in ("flow_max_error", "max_depth_jump_m", "model_reset_distance_m")
            if not getattr(self, k) > 0
        ]
        bad += [
            k
            for k in ("model_gate_px", "model_reject_px")
            if getattr(self, k) is not None and not getattr(self, k) > 0
        ]
        if not self.merged_blob_ratio > 1:
            bad.append("merged_blob_ratio")
        if not 0 <= self.partial_blob_share <= 1:
            bad.append("partial_blob_share")
        if self.flow_levels < 0 or self.max_rejected_depths < 0:
            bad.append("flow_levels / max_rejected_depths")
        if self.place_stuck_every < 0:
            bad.append("place_stuck_every")
        if bad:
            raise ConfigError(f"tracking settings {bad} out of range")


@dataclass(frozen=True)
class TrackerConfig:
    """All tracker settings."""

    areas: tuple[Area, ...]
    gating_radius_px: float = 10.0
    kalman: KalmanSettings = field(default_factory=KalmanSettings)
    tracking_model: TrackingModelSettings | None = None
    rigid_groups: tuple[tuple[str, ...], ...] = ()
    rigid_tolerance_m: float = 0.02
    marker_layout_m: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    tracking: TrackingSettings = field(default_factory=TrackingSettings)

    def __post_init__(self) -> None:
        names = [m for a in self.areas for m in a.markers]
        duplicates = sorted({m for m in names if names.count(m) > 1})
        if duplicates:
            raise ConfigError(f"markers {duplicates} are listed in several areas")
        unknown = sorted({m for g in self.rigid_groups for m in g} - set(names))
        if unknown:
            raise ConfigError(f"rigid_groups markers {unknown} are in no area")
        if self.rigid_tolerance_m <= 0:
            raise ConfigError("rigid_tolerance_m must be positive")
        if self.tracking_model is not None:
            unknown = sorted(set(self.tracking_model.marker_names) - set(names))
            if unknown:
                raise ConfigError(
                    f"tracking_model markers {unknown} are in no area; area markers: {names}"
                )
        if self.gating_radius_px <= 0:
            raise ConfigError("gating_radius_px must be positive")
        unknown = sorted(set(self.marker_layout_m) - set(names))
        if unknown:
            raise ConfigError(f"marker_layout_m has markers {unknown} that are in no area")
        bad = [m for m, p in self.marker_layout_m.items() if len(p) != 3]
        if bad:
            raise ConfigError(f"marker_layout_m positions of {bad} are not [x, y, z] (m)")

    @property
    def marker_names(self) -> tuple[str, ...]:
        """Every marker, in area order."""
        return tuple(m for a in self.areas for m in a.markers)

    @classmethod
    def from_dict(cls, content: dict) -> TrackerConfig:
        """Build from parsed YAML."""
        try:
            areas = tuple(
                Area(
                    name=str(a["name"]),
                    rect_px=tuple(int(v) for v in a["rect_px"]),
                    markers=tuple(str(m) for m in a["markers"]),
                    filters=AreaFilters(
                        **{
                            k: tuple(v) if isinstance(v, list) else v
                            for k, v in (a.get("filters") or {}).items()
                        }
                    ),
                )
                for a in content["areas"]
            )
            kalman = KalmanSettings(**(content.get("kalman") or {}))
            model = content.get("tracking_model")
            if model is not None:
                model = TrackingModelSettings.from_dict(model)
            groups = tuple(tuple(str(m) for m in g) for g in content.get("rigid_groups") or ())
            tolerance = float(content.get("rigid_tolerance_m", 0.02))
            layout = {
                str(m): tuple(float(c) for c in p)
                for m, p in (content.get("marker_layout_m") or {}).items()
            }
            tracking = TrackingSettings(**(content.get("tracking") or {}))
            return cls(
                areas,
                float(content.get("gating_radius_px", 10.0)),
                kalman,
                model,
                groups,
                tolerance,
                layout,
                tracking,
            )
        except ConfigError:
            raise
        except TrackingModelError as err:
            raise ConfigError(str(err)) from err
        except (KeyError, TypeError, ValueError) as err:  # e.g. a non-numeric value
            raise ConfigError(f"invalid tracker configuration: {err!r}") from err

    @classmethod
    def from_original_project(cls, content: dict) -> TrackerConfig:
        """Areas and markers of the original tool's project JSON.

        Its filter settings use that tool's own keys and pipeline order; they
        are not carried over: the areas get this tracker's default filters,
        to be tuned again.
        """
        try:
            areas = []
            for crop in content["crops"]:
                x0, y0, x1, y1 = (int(v) for v in crop["area"])
                names = tuple(str(m["name"]) for m in crop["markers"])
                areas.append(Area(str(crop["name"]), (x0, y0, x1, y1), names))
            return cls(tuple(areas))
        except (KeyError, TypeError, ValueError) as err:
            raise ConfigError(f"invalid original project JSON: {err!r}") from err

    @classmethod
    def load(cls, path: Path | str) -> TrackerConfig:
        """Read a YAML configuration or an original project JSON."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
            if path.suffix.lower() == ".json":
                return cls.from_original_project(json.loads(text))
            content = yaml.safe_load(text)
        except (OSError, json.JSONDecodeError, yaml.YAMLError) as err:
            raise ConfigError(f"cannot read tracker configuration {path}: {err}") from err
        if not isinstance(content, dict):
            raise ConfigError(f"{path} must hold a mapping")
        return cls.from_dict(content)


def areas_as_dicts(areas: tuple[Area, ...]) -> list[dict]:
    """Areas as the YAML's `areas:` entries (plain lists and numbers, as `from_dict` reads)."""

    def plain(value: object) -> object:
        if isinstance(value, tuple):
            return [plain(v) for v in value]
        return round(value, 3) if isinstance(value, float) else value

    return [
        {
            "name": a.name,
            "rect_px": list(a.rect_px),
            "markers": list(a.markers),
            "filters": {k: plain(v) for k, v in a.filters.__dict__.items()},
        }
        for a in areas
    ]


def original_project_labels(content: dict) -> dict[str, tuple[float, float]]:
    """Marker pixel positions (u, v) of an original project JSON (absolute image pixels)."""
    labels = {}
    for crop in content["crops"]:
        x0, y0 = int(crop["area"][0]), int(crop["area"][1])
        for marker in crop["markers"]:
            row, col = marker["pos"]
            labels[str(marker["name"])] = (x0 + float(col), y0 + float(row))
    return labels
