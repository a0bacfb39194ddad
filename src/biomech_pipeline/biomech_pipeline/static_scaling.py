"""A mapping's model (the default or any bioMod / .osim) scaled from a static trial: the
work of the `scale` command (`biomech_pipeline.commands.scale`).

`scale_mapping(trial, mapping_path, out, scaling_path, distances_m, static_frames)`:
TRIAL is a C3D (optoelectronic markers) or a rosbag2 folder with `/markers`
(rgbd_msgs/MarkerArray; only DETECTED markers count). The mapping's `markers` section
says which of the trial's markers are used, so the same trial scales a minimal (the 13
RGBD markers) or a redundant model (every reference marker, with
`technical_reference_markers: true`). The scaling configuration says which marker pairs
measure which factor, which segment axes it scales, the mass rule and the marker
placement (`biomech_pipeline.scaling`); without one, the default model's own (required
for any other model). `distances_m`: caliper distances (m) for pairs the trial lacks;
`static_frames` ("START:STOP"): the frames where the subject holds still, for the
marker placement.

Writes DIR/model.bioMod (the scaled model), DIR/mapping.yaml (the input
mapping on that model, for the biomech node or `analyze`) and
DIR/scaling.json (factors, measured or not, every pair's distances, the
per-axis segment scales, the placement). A mapping whose model is an
OpenSim `.osim` gets it converted first (`biomech_pipeline.osim`: biobuddy,
checked coordinate by coordinate against OpenSim, which must be installed):
DIR/generic.bioMod and DIR/generic.conversion.json.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from biomech_pipeline.mapping import SessionMapping
from biomech_pipeline.model import BiomechModel
from biomech_pipeline.offline_analysis import SessionError, open_session
from biomech_pipeline.osim import convert_osim
from biomech_pipeline.scaling import (
    FactorResult,
    Placement,
    ScalingConfig,
    ScalingError,
    place_markers,
    read_model,
    scale_model,
    solve_factors,
    write_model,
)
from rgbd_camera import atomic
from rgbd_camera.topics import MARKERS, in_root


def trial_markers(path: Path, mapping: SessionMapping, topic: str = in_root(MARKERS)) -> np.ndarray:
    """Markers (n_frames, n_technical, 3) m of a trial, in the mapping model's technical order."""
    session = open_session(path, mapping, {"markers": topic, "wrench": "", "emg": ""})
    markers = np.array([frame.markers_m for frame in session.frames])
    if markers.size == 0:
        raise SessionError(f"{path} has no marker frame")
    return markers


def frame_range(text: str | None, n_frames: int) -> slice:
    """START:STOP (either may be empty) as a slice of the trial's frames."""
    if not text:
        return slice(None)
    try:
        start, stop = (int(v) if v else None for v in text.split(":"))
    except ValueError as err:
        raise ScalingError(f"--static-frames {text!r}; expected START:STOP") from err
    chosen = range(n_frames)[slice(start, stop)]
    if len(chosen) == 0:
        raise ScalingError(f"--static-frames {text} selects no frame of {n_frames}")
    return slice(start, stop)


def scale_mapping(
    trial: Path,
    mapping_path: Path,
    out: Path,
    scaling_path: Path | None = None,
    distances_m: dict[tuple[str, str], float] | None = None,
    static_frames: str | None = None,
    topic: str = in_root(MARKERS),
) -> tuple[FactorResult, Placement | None]:
    """Scale the model of a mapping from a trial and write DIR's three files."""
    content = yaml.safe_load(mapping_path.read_text(encoding="utf-8"))
    conversion = None
    if str(content.get("model", "")).lower().endswith(".osim"):
        source = Path(content["model"])
        source = source if source.is_absolute() else mapping_path.parent / source
        conversion = convert_osim(source, out / "generic.bioMod")
        generic_content = {**content, "model": str((out / "generic.bioMod").resolve())}
        mapping = SessionMapping.from_dict(generic_content, mapping_path.parent, mapping_path)
    else:
        mapping = SessionMapping.load(mapping_path)
    if scaling_path is None and content.get("model", "default") != "default":
        raise ScalingError(
            f"{mapping_path} uses the model {content['model']!r}: give its scaling configuration"
            " with --scaling (biomech_pipeline/default_scaling.yaml is an example)"
        )
    config = ScalingConfig.load(scaling_path)
    for pair, distance in (distances_m or {}).items():
        config = config.with_distance(pair, distance)
    markers = trial_markers(trial, mapping, topic)
    names = list(mapping.model.names.technical_markers)
    generic = read_model(mapping.model.path)
    factors = solve_factors(config, generic, markers, names)
    scaled = scale_model(generic, config, factors)
    out.mkdir(parents=True, exist_ok=True)
    model_path = out / "model.bioMod"
    write_model(scaled, model_path)
    placement = None
    if config.place_markers:
        static = markers[frame_range(static_frames, len(markers))]
        placement = place_markers(
            scaled, BiomechModel.load(model_path), static, names, config.static_pose_rad
        )
        write_model(scaled, model_path)
    BiomechModel.load(model_path).require_affine_muscles()
    options = dict(content.get("model_options") or {})
    options.pop("scales", None)
    content = {**content, "model": model_path.name, "model_options": options}
    if not options:
        content.pop("model_options")
    header = f"# {mapping_path.name} on the model scaled by biomech_pipeline scale ({trial.name})\n"
    atomic.write_text(out / "mapping.yaml", header + yaml.safe_dump(content, sort_keys=False))
    record = {
        "trial": str(trial),
        "mapping": str(mapping_path),
        "configuration": str(config.source),
        "frames": int(markers.shape[0]),
        "markers": names,
        "scales": factors.factors,
        "measured": factors.measured,
        "pairs": factors.pairs,
        "segment_scales": factors.segment_scales,
        "mass_kg": float(BiomechModel.load(model_path).biorbd.mass()),
        "conversion": None if conversion is None else str(out / "generic.conversion.json"),
        "placement": None
        if placement is None
        else {
            "static_frames": static_frames or ":",
            "q": dict(zip(mapping.model.names.dofs, placement.q.tolist(), strict=True)),
            "residual_before_mm": placement.residual_m * 1e3,
            "moved_mm": {k: v * 1e3 for k, v in placement.moved_m.items()},
            "static_motion_mm": placement.static_motion_m * 1e3,
        },
    }
    atomic.write_text(out / "scaling.json", json.dumps(record, indent=2) + "\n")
    return factors, placement
