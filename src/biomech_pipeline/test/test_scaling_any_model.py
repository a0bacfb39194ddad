"""Scaling a model that is not the default: generated here, 15 DoF, free trunk, other names.

The subject is the same generator with known factors applied to its numbers
(`limb_biomod`), so the truth does not come from the code under test: the
factors must be recovered, the scaled model's markers must be the subject's,
muscle moment arms and fibre lengths must scale with the geometry, inertia
and masses follow the stated rules, and marker placement must find markers
the subject carries elsewhere than the model.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from biomech_pipeline.c3d import write_c3d_file
from biomech_pipeline.commands import scale
from biomech_pipeline.mapping import SessionMapping
from biomech_pipeline.model import BiomechModel
from biomech_pipeline.scaling import (
    ScalingConfig,
    ScalingError,
    place_markers,
    read_model,
    scale_model,
    solve_factors,
    write_model,
)

SEGMENTS = ("trunk", "collar", "blade", "upperarm", "lowerarm")
TRUNK_BOX_M = (0.20, 0.50, 0.30)  # x, y, z extent of the trunk's uniform box
TRUNK_MASS_KG = 25.0
# segment -> (parent, origin offset in the parent's frame, rotations, ranges)
FRAMES = {
    "trunk": (None, (0.0, 0.0, 1.0), "xyz", None),
    "collar": ("trunk", (0.02, 0.22, 0.03), "yx", ((-0.6, 0.4), (-0.3, 0.6))),
    "blade": ("collar", (-0.03, 0.02, 0.15), "yxz", ((-0.6, 0.6),) * 3),
    "upperarm": ("blade", (-0.01, -0.03, 0.02), "zxy", ((-1.2, 3.1), (-0.5, 2.5), (-1.6, 1.6))),
    "lowerarm": ("upperarm", (0.0, -0.30, 0.0), "z", ((0.0, 2.6),)),
}
MARKERS = {  # name -> (segment, position in its frame)
    "sternum": ("trunk", (0.08, 0.20, 0.0)),
    "navel": ("trunk", (0.10, -0.15, 0.0)),
    "spine": ("trunk", (-0.10, 0.10, 0.0)),
    "flank": ("trunk", (0.0, 0.0, 0.14)),
    "acromion": ("collar", (-0.01, 0.03, 0.14)),
    "clav_mid": ("collar", (0.01, 0.01, 0.07)),
    "blade_top": ("blade", (-0.05, 0.01, -0.01)),
    "blade_tip": ("blade", (-0.07, -0.12, -0.08)),
    "blade_root": ("blade", (-0.06, -0.02, -0.10)),
    "arm_front": ("upperarm", (0.03, -0.10, 0.04)),
    "arm_side": ("upperarm", (0.0, -0.16, 0.045)),
    "elbow_out": ("upperarm", (0.0, -0.29, 0.04)),
    "elbow_in": ("upperarm", (0.0, -0.29, -0.04)),
    "fore_mid": ("lowerarm", (0.01, -0.12, 0.035)),
    "wrist_out": ("lowerarm", (0.0, -0.26, 0.03)),
    "wrist_in": ("lowerarm", (0.0, -0.26, -0.025)),
    # in no scaling pair: where placement moves markers
    "chest": ("trunk", (0.09, 0.05, 0.08)),
    "arm_back": ("upperarm", (-0.04, -0.12, 0.0)),
    "hand": ("lowerarm", (0.0, -0.32, 0.0)),
}
MUSCLES = {  # name -> (origin segment, point, insertion segment, point, via points)
    "pec": (
        "trunk",
        (0.07, 0.15, 0.05),
        "upperarm",
        (0.02, -0.06, 0.01),
        [("trunk", (0.08, 0.18, 0.12))],
    ),
    "lat": (
        "trunk",
        (-0.08, -0.10, 0.03),
        "upperarm",
        (0.0, -0.05, -0.01),
        [("blade", (-0.07, -0.10, -0.06))],
    ),
    "biceps": (
        "blade",
        (-0.01, 0.0, 0.01),
        "lowerarm",
        (0.01, -0.04, 0.0),
        [("upperarm", (0.03, -0.15, 0.0)), ("upperarm", (0.025, -0.27, 0.0))],
    ),
    "triceps": (
        "blade",
        (-0.03, -0.03, -0.01),
        "lowerarm",
        (-0.02, 0.02, 0.0),
        [("upperarm", (-0.03, -0.28, 0.0))],
    ),
}
CONFIG = {
    "factors": {
        "trunk": {
            "pairs": [["sternum", "navel"], ["sternum", "spine"], ["navel", "flank"]],
            "scales": {"trunk": "xyz"},
        },
        "collar": {
            "pairs": [["acromion", "clav_mid"]],
            "scales": {"collar": "xyz"},
            "otherwise": "trunk",
        },
        "blade": {
            "pairs": [["blade_top", "blade_tip"], ["blade_tip", "blade_root"]],
            "scales": {"blade": "xyz"},
            "otherwise": "collar",
        },
        "arm_length": {
            "pairs": [["arm_front", "elbow_out"], ["arm_side", "elbow_out"]],
            "scales": {"upperarm": "y"},
            "otherwise": "blade",
        },
        "forearm": {
            "pairs": [["fore_mid", "wrist_out"], ["wrist_out", "wrist_in"]],
            "scales": {"lowerarm": "xyz"},
            "otherwise": "arm_length",
        },
    },
    "mass": {"rule": "volume", "total_kg": 40.0},
}
TRUE = {"trunk": 1.08, "collar": 0.92, "blade": 1.10, "arm_length": 1.06, "forearm": 0.95}


def axis_factors(f: dict[str, float], arm_axes: str = "y") -> dict[str, np.ndarray]:
    """The subject generator's per-axis factors of each segment (independent of scaling.py);
    arm_axes: the upper arm's axes that arm_length scales."""
    arm = np.array([f["arm_length"] if a in arm_axes else 1.0 for a in "xyz"])
    return {
        "trunk": np.full(3, f["trunk"]),
        "collar": np.full(3, f["collar"]),
        "blade": np.full(3, f["blade"]),
        "upperarm": arm,
        "lowerarm": np.full(3, f["forearm"]),
    }


def _v(values) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def limb_biomod(
    f: dict[str, float] | None = None, shifted: dict | None = None, arm_axes: str = "y"
) -> str:
    """A 15-DoF arm bioMod; f: factors (TRUE's keys) applied to its numbers; shifted: marker
    -> offset (m, segment frame) where the subject carries it instead."""
    s = axis_factors(f or dict.fromkeys(TRUE, 1.0), arm_axes)
    shifted = shifted or {}
    lines = ["version 4", "gravity 0 0 -9.81"]
    for name, (parent, offset, rotations, ranges) in FRAMES.items():
        own = s[name]
        lines += [f"segment {name}"]
        if parent is None:
            lines += [
                f"    rt 0 0 0 xyz {_v(offset)}",
                "    translations xyz",
                "    rotations xyz",
                "    ranges -3 3 -3 3 -1 3 -3.2 3.2 -3.2 3.2 -3.2 3.2",
            ]
            a, b, c = np.array(TRUNK_BOX_M) * own
            mass = TRUNK_MASS_KG
            inertia = mass / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
        else:
            origin = np.array(offset) * s[parent]
            lines += [
                f"    parent {parent}",
                f"    rt 0 0 0 xyz {_v(origin)}",
                f"    rotations {rotations}",
                "    ranges " + " ".join(f"{lo} {hi}" for lo, hi in ranges),
            ]
            mass = 1.5
            inertia = np.array([0.01, 0.002, 0.01])
        lines += [
            f"    mass {mass}",
            f"    com {_v(np.array([0.0, -0.1, 0.0]) * own)}",
            "    inertia",
            f"        {inertia[0]:.9g} 0 0",
            f"        0 {inertia[1]:.9g} 0",
            f"        0 0 {inertia[2]:.9g}",
            "endsegment",
        ]
    for name, (segment, position) in MARKERS.items():
        point = np.array(position) * s[segment] + np.array(shifted.get(name, (0.0, 0.0, 0.0)))
        lines += [
            f"marker {name}",
            f"    parent {segment}",
            f"    position {_v(point)}",
            "endmarker",
        ]
    for origin, insertion in dict.fromkeys((m[0], m[2]) for m in MUSCLES.values()):
        lines += [
            f"musclegroup {origin}_to_{insertion}",
            f"    OriginParent {origin}",
            f"    InsertionParent {insertion}",
            "endmusclegroup",
        ]
    for name, (origin, o_point, insertion, i_point, vias) in MUSCLES.items():
        lines += [
            f"muscle {name}",
            "    type hilldegroote",
            "    statetype degroote",
            f"    musclegroup {origin}_to_{insertion}",
            f"    OriginPosition {_v(np.array(o_point) * s[origin])}",
            f"    InsertionPosition {_v(np.array(i_point) * s[insertion])}",
            "    optimalLength 0.12",
            "    maximalForce 400",
            "    tendonSlackLength 0.08",
            "    pennationAngle 0",
            "endmuscle",
        ]
        for k, (segment, point) in enumerate(vias):
            lines += [
                f"viapoint {name}_via{k}",
                f"    parent {segment}",
                f"    muscle {name}",
                f"    musclegroup {origin}_to_{insertion}",
                f"    position {_v(np.array(point) * s[segment])}",
                "endviapoint",
            ]
    return "\n".join(lines) + "\n"


def write(tmp_path, name: str, text: str) -> BiomechModel:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return BiomechModel.load(path)


# standing facing lab +y (trunk RotZ 80 deg), arm slightly raised, elbow flexed
STATIC_Q = np.array(
    [0.1, 0.2, 0.05, 0.05, -0.1, 1.4, 0.1, 0.05, 0.0, 0.1, -0.05, 0.05, 0.4, 0.2, 0.6]
)


def trial(model: BiomechModel, frames: int = 60, noise_m: float = 0.0005, seed: int = 0):
    """Markers of a nearly static trial at STATIC_Q: (frames, n_markers, 3), names."""
    rng = np.random.default_rng(seed)
    markers = model.markers(STATIC_Q)[None] + rng.normal(
        0, noise_m, (frames, len(model.names.markers), 3)
    )
    return markers, list(model.names.markers)


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    folder = tmp_path_factory.mktemp("limb")
    generic = write(folder, "generic.bioMod", limb_biomod())
    subject = write(folder, "subject.bioMod", limb_biomod(TRUE))
    return folder, generic, subject


def test_the_generated_model_is_what_the_test_says(models):
    _, generic, _ = models
    assert generic.nq == 15 and generic.names.segments == SEGMENTS
    assert generic.n_muscles == 4 and generic.names.dofs[:3] == (
        "trunk_TransX",
        "trunk_TransY",
        "trunk_TransZ",
    )


def test_factors_are_recovered_and_the_scaled_model_is_the_subject(models, tmp_path):
    _, generic, subject = models
    markers, names = trial(subject)
    config = ScalingConfig.from_dict(CONFIG)
    real = read_model(generic.path)
    result = solve_factors(config, real, markers, names)
    for name, value in TRUE.items():
        assert result.factors[name] == pytest.approx(value, rel=5e-3), name  # 0.5 mm noise
        assert result.measured[name]
    write_model(scale_model(real, config, result), tmp_path / "scaled.bioMod")
    scaled = BiomechModel.load(tmp_path / "scaled.bioMod")
    rng = np.random.default_rng(3)
    for q in [STATIC_Q, *rng.uniform(-0.5, 0.5, (3, 15))]:
        a = dict(zip(subject.names.markers, subject.markers(q), strict=True))
        b = dict(zip(scaled.names.markers, scaled.markers(q), strict=True))
        assert max(np.linalg.norm(a[n] - b[n]) for n in a) < 0.001


def _moment_arms(model: BiomechModel, q: np.ndarray) -> np.ndarray:
    model.biorbd.updateMuscles(q, True)
    return -model.biorbd.musclesLengthJacobian().to_array()


def test_moment_arms_and_fibre_lengths_scale_with_the_geometry(models, tmp_path):
    """A subject 1.1 times the model in every direction: every moment arm (m/rad, any pose)
    and every musculotendon length is 1.1 times the model's, so are the optimal fibre and
    tendon slack lengths; the masses follow the volume rule (1.331 each, total 40 kg)."""
    folder, generic, _ = models
    uniform = dict.fromkeys(TRUE, 1.1)
    subject = write(folder, "uniform.bioMod", limb_biomod(uniform, arm_axes="xyz"))
    markers, names = trial(subject, noise_m=0.0)
    factors = {**CONFIG["factors"]}
    factors["arm_length"] = {**factors["arm_length"], "scales": {"upperarm": "xyz"}}
    config = ScalingConfig.from_dict({**CONFIG, "factors": factors})
    real = read_model(generic.path)
    result = solve_factors(config, real, markers, names)
    write_model(scale_model(real, config, result), tmp_path / "scaled.bioMod")
    scaled = BiomechModel.load(tmp_path / "scaled.bioMod")
    for q in np.random.default_rng(4).uniform(-0.6, 0.6, (4, 15)):
        np.testing.assert_allclose(
            _moment_arms(scaled, q), 1.1 * _moment_arms(generic, q), rtol=1e-4, atol=1e-7
        )
    for i in range(scaled.n_muscles):
        fibre = scaled.biorbd.muscle(i).characteristics()
        assert fibre.optimalLength() == pytest.approx(0.12 * 1.1, rel=1e-4)
        assert fibre.tendonSlackLength() == pytest.approx(0.08 * 1.1, rel=1e-4)
    assert scaled.biorbd.mass() == pytest.approx(40.0, rel=1e-6)
    trunk = read_model(tmp_path / "scaled.bioMod").segments["trunk"].inertia_parameters
    # uniform box inertia with the scaled sides and the trunk's share of the 40 kg
    share = TRUNK_MASS_KG / (TRUNK_MASS_KG + 4 * 1.5)
    a, b, c = np.array(TRUNK_BOX_M) * 1.1
    box = 40.0 * share / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    np.testing.assert_allclose(np.diag(np.array(trunk.inertia)[:3, :3]), box, rtol=1e-5)
    assert trunk.mass == pytest.approx(40.0 * share, rel=1e-6)


def test_marker_placement_finds_markers_the_subject_carries_elsewhere(models, tmp_path):
    """Three markers (in no scaling pair) 2-3 cm away from where the model has them: scaling
    alone leaves them there; placement on the static trial (its pose declared 5 deg off)
    moves them onto the subject's, so at any other pose they are where the subject's are."""
    folder, generic, _ = models
    shifts = {"chest": (0.0, 0.02, 0.01), "arm_back": (0.02, 0.0, 0.01), "hand": (0.0, -0.02, 0.01)}
    subject = write(folder, "shifted.bioMod", limb_biomod(TRUE, shifts))
    markers, names = trial(subject)
    pose = {
        d: float(np.degrees(v)) + 5.0
        for d, v in zip(generic.names.dofs, STATIC_Q, strict=True)
        if "_Rot" in d
    }
    config = ScalingConfig.from_dict({**CONFIG, "place_markers": True, "static_pose_deg": pose})
    real = read_model(generic.path)
    scaled = scale_model(real, config, solve_factors(config, real, markers, names))
    write_model(scaled, tmp_path / "scaled.bioMod")
    placement = place_markers(
        scaled,
        BiomechModel.load(tmp_path / "scaled.bioMod"),
        markers,
        names,
        config.static_pose_rad,
    )
    write_model(scaled, tmp_path / "placed.bioMod")
    placed = BiomechModel.load(tmp_path / "placed.bioMod")
    assert np.degrees(np.abs(placement.q - STATIC_Q)).max() < 3.0
    q = np.random.default_rng(5).uniform(-0.4, 0.4, 15)
    truth = dict(zip(subject.names.markers, subject.markers(q), strict=True))
    for name in shifts:
        assert placement.moved_m[name] > 0.015
        at = dict(zip(placed.names.markers, placed.markers(q), strict=True))[name]
        assert np.linalg.norm(at - truth[name]) < 0.003, name


def test_scale_command_on_a_user_model(models, tmp_path, capsys):
    """`biomech_pipeline scale` with a user bioMod: --scaling required, the written
    mapping runs on the written model, scaling.json says what was measured."""
    import json

    _, generic, subject = models
    markers, names = trial(subject)
    write_c3d_file(tmp_path / "static.c3d", names, markers, 100.0)
    (tmp_path / "generic.bioMod").write_text(
        generic.path.read_text(encoding="utf-8"), encoding="utf-8"
    )
    mapping = {
        "model": "generic.bioMod",
        "markers": {n: n for n in names},
        "unactuated_dofs": list(generic.names.dofs[:6]),
        "force_sensor": {"marker": "hand"},
    }
    (tmp_path / "mapping.yaml").write_text(yaml.safe_dump(mapping), encoding="utf-8")
    (tmp_path / "scaling.yaml").write_text(yaml.safe_dump(CONFIG), encoding="utf-8")
    args = [str(tmp_path / "static.c3d"), "--mapping", str(tmp_path / "mapping.yaml")]
    assert scale.main([*args, "--out", str(tmp_path / "x")]) == 2
    assert "--scaling" in capsys.readouterr().err
    out = tmp_path / "scaled"
    assert scale.main([*args, "--out", str(out), "--scaling", str(tmp_path / "scaling.yaml")]) == 0
    assert "arm_length" in capsys.readouterr().out
    scaled = SessionMapping.load(out / "mapping.yaml")
    assert scaled.model.path == out / "model.bioMod" and scaled.model.nq == 15
    record = json.loads((out / "scaling.json").read_text(encoding="utf-8"))
    assert record["scales"]["forearm"] == pytest.approx(TRUE["forearm"], rel=2e-3)
    assert record["segment_scales"]["upperarm"] == pytest.approx(
        [1.0, TRUE["arm_length"], 1.0], rel=2e-3
    )


def test_configuration_errors_name_what_is_wrong(models):
    _, generic, subject = models
    markers, names = trial(subject, frames=5)
    real = read_model(generic.path)

    def solve(change: dict) -> None:
        factors = {**CONFIG["factors"], **change}
        solve_factors(ScalingConfig.from_dict({"factors": factors}), real, markers, names)

    with pytest.raises(ScalingError, match="not model segments; segments: root, trunk"):
        solve({"x": {"pairs": [["sternum", "navel"]], "scales": {"thorax": "xyz"}}})
    with pytest.raises(ScalingError, match=r"\['nose'\] are not model markers"):
        solve({"x": {"pairs": [["sternum", "nose"]], "scales": {"trunk": "x"}}})
    with pytest.raises(ScalingError, match="cannot tell the factors"):
        solve({"collar_z": {"pairs": [["sternum", "navel"]], "scales": {"collar": "z"}}})
    with pytest.raises(ScalingError, match="cycle"):
        ScalingConfig.from_dict(
            {
                "factors": {
                    "a": {"scales": {"trunk": "x"}, "otherwise": "b"},
                    "b": {"scales": {"trunk": "y"}, "otherwise": "a"},
                }
            }
        )
    with pytest.raises(ScalingError, match="axes 'xw'"):
        ScalingConfig.from_dict({"factors": {"a": {"pairs": [["a", "b"]], "scales": {"t": "xw"}}}})
    with pytest.raises(ScalingError, match="expected rule fixed or volume"):
        ScalingConfig.from_dict({**CONFIG, "mass": {"rule": "heavy"}})
    with pytest.raises(ScalingError, match="no marker pair of the configuration"):
        solve_factors(ScalingConfig.from_dict(CONFIG), real, markers[:, :1], names[:1])
