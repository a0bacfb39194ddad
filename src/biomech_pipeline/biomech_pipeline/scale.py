"""Scale the default model to a subject from a static trial; write a scaled mapping.

    python -m biomech_pipeline.scale TRIAL --mapping YAML --out DIR
        [--c7-manubrium M] [--markers-topic /markers] [--quiet]

TRIAL: a C3D (optoelectronic markers) or a rosbag2 folder with `/markers`
(rgbd_msgs/MarkerArray, e.g. `marker_tracker.track` of an RGBD static
trial; only DETECTED markers count). The mapping's `markers` section says
which of the trial's markers are used, so the same trial scales a minimal
(the 13 RGBD markers) or a redundant model (every reference marker, with
`technical_reference_markers: true`). --c7-manubrium: the caliper's
C7 - manubrium distance (m) when the trial has no C7 marker.

Writes DIR/mapping.yaml (the input mapping with `model_options.scales`, to
run the biomech node or `analyze` with), DIR/model.bioMod (the scaled
model, for other tools) and DIR/scaling.json (factors, which segments were
measured, every pair ratio). See `biomech_pipeline.scaling` for the method.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import yaml

from biomech_pipeline.analyze import SessionError, open_session
from biomech_pipeline.mapping import MappingError, SessionMapping
from biomech_pipeline.model_builder import ModelBuildError
from biomech_pipeline.scaling import ScalingError, ScalingResult, scale_default_model


def trial_markers(path: Path, mapping: SessionMapping, topic: str = "/markers") -> np.ndarray:
    """Markers (n_frames, n_technical, 3) m of a trial, in the mapping model's technical order."""
    session = open_session(path, mapping, {"markers": topic, "wrench": "", "emg": ""})
    markers = np.array([frame.markers_m for frame in session.frames])
    if markers.size == 0:
        raise SessionError(f"{path} has no marker frame")
    return markers


def scale_mapping(
    trial: Path,
    mapping_path: Path,
    out: Path,
    c7_manubrium_m: float | None = None,
    topic: str = "/markers",
) -> ScalingResult:
    """Scale the default model of a mapping from a trial and write DIR's three files."""
    mapping = SessionMapping.load(mapping_path)
    content = yaml.safe_load(mapping_path.read_text(encoding="utf-8"))
    if content.get("model", "default") != "default":
        raise MappingError(
            f"{mapping_path} uses the model {content['model']!r}: only the default model is"
            " scaled here (scale a user bioMod with its own tools, e.g. biobuddy)"
        )
    markers = trial_markers(trial, mapping, topic)
    names = list(mapping.model.names.technical_markers)
    result = scale_default_model(markers, names, mapping.model_options, c7_manubrium_m)
    out.mkdir(parents=True, exist_ok=True)
    content["model_options"] = {**(content.get("model_options") or {}),
                                "scales": asdict(result.scales)}  # fmt: skip
    (out / "mapping.yaml").write_text(yaml.safe_dump(content, sort_keys=False), encoding="utf-8")
    (out / "model.bioMod").write_text(
        result.build().path.read_text(encoding="utf-8"), encoding="utf-8"
    )
    record = {
        "trial": str(trial),
        "mapping": str(mapping_path),
        "frames": int(markers.shape[0]),
        "markers": names,
        "caliper_c7_manubrium_m": c7_manubrium_m,
        "scales": asdict(result.scales),
        "measured": result.measured,
        "pair_ratios": {
            segment: {f"{a}-{b}": r for (a, b), r in pairs.items()}
            for segment, pairs in result.pair_ratios.items()
        },
    }
    (out / "scaling.json").write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return result


def table(result: ScalingResult) -> str:
    """Factors per segment, and the pairs behind each (or the segment it took it from)."""
    lines = [f"  {'segment':13s} {'factor':>7s}  from"]
    for segment, value in asdict(result.scales).items():
        pairs = result.pair_ratios.get(segment, {})
        source = ", ".join(f"{a}-{b}" for a, b in pairs) if pairs else "not measured"
        lines.append(f"  {segment:13s} {value:7.3f}  {source}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(prog="scale", description=__doc__.splitlines()[0])
    parser.add_argument("trial", type=Path, help="static trial: C3D file or rosbag2 folder")
    parser.add_argument("--mapping", type=Path, required=True, help="mapping YAML to scale")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--c7-manubrium", type=float, default=None, help="caliper distance (m)")
    parser.add_argument("--markers-topic", default="/markers")
    parser.add_argument("--quiet", action="store_true", help="no factor table")
    args = parser.parse_args(argv)
    try:
        result = scale_mapping(
            args.trial, args.mapping, args.out, args.c7_manubrium, args.markers_topic
        )
    except (ScalingError, SessionError, MappingError, ModelBuildError, OSError) as err:
        print(f"scale: {err}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(table(result))
    print(f"scale: scaled mapping in {args.out / 'mapping.yaml'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
