"""Labels: marker pixel positions a user gave (or `autolabel` found) and where they apply.

`read_labels(path, config)` reads a labels YAML (`markers: {name: [u, v]}`, optional
`frame_number:` of the frame they were given on, `config_sha256:` of the tracker
configuration they were saved with); `labels_for(frame, config, labels)` is the one
labelling policy of the offline `track` command and the tracker node.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import yaml

from marker_tracker.autolabel import AutoLabelError, auto_label
from marker_tracker.config import TrackerConfig
from marker_tracker.tracker import TrackingError
from rgbd_camera.frames import RgbdFrame


@dataclass(frozen=True)
class Labels:
    """Marker pixel positions (u, v) and the frame they were given on (None: the first)."""

    positions: dict[str, tuple[float, float]]
    frame_number: int | None = None


def config_digest(path: Path) -> str:
    """SHA-256 (hex) of a tracker configuration file's bytes: the set-up page writes it
    into the labels it saves with that file (`config_sha256`)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_labels(path: Path, config: Path | None = None) -> Labels:
    """A labels YAML (`markers: {name: [u, v]}`, optional `frame_number`). With the
    configuration file they are used with: labels saved with another one (their
    `config_sha256` is not its digest: a save interrupted between its two files, or files
    of two saves) are refused; labels without the key (hand-written, simulated) are not."""
    try:
        content = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
        positions = {str(k): (float(v[0]), float(v[1])) for k, v in content["markers"].items()}
        frame = content.get("frame_number")
        saved_with = content.get("config_sha256")
    except (
        OSError,
        yaml.YAMLError,
        KeyError,
        TypeError,
        IndexError,
        ValueError,
        AttributeError,
    ) as err:
        raise TrackingError(f"cannot read labels {path}: {err!r}") from err
    if config is not None and saved_with is not None:
        try:
            digest = config_digest(config)
        except OSError as err:
            raise TrackingError(f"cannot read {config}: {err}") from err
        if digest != saved_with:
            raise TrackingError(
                f"{path} was saved with another {Path(config).name} than"
                f" {config} (a save interrupted between the two files, or"
                " files of two saves): save both again"
            )
    return Labels(positions, None if frame is None else int(frame))


def labels_for(
    frame: RgbdFrame, config: TrackerConfig, labels: Labels | None
) -> tuple[dict[str, tuple[float, float]] | None, float, str]:
    """The labelling policy of `track` and the tracker node: the labels to start from on
    this frame (those given, from their frame on; without any, `autolabel` on this frame),
    their confidence (1 for given ones), and why not when None."""
    if labels is not None:
        if labels.frame_number is not None and frame.frame_number < labels.frame_number:
            return None, 0.0, f"the labels are for frame {labels.frame_number}"
        return labels.positions, 1.0, ""
    try:
        result = auto_label(frame, config)
    except AutoLabelError as err:
        return None, 0.0, f"automatic labelling: {err}"
    return result.positions, result.confidence, ""
