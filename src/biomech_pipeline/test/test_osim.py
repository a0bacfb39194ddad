"""OpenSim `.osim` models in: biobuddy's conversion, checked against OpenSim itself.

The `.osim` is written here as OpenSim XML (a shoulder-arm chain with a
two-axis clavicle, an orthogonal but left-handed y-x-z scapula, a humerus on
non-orthogonal axes, one-axis elbow and forearm, 13 markers, two muscles with
a via point) and normalized by OpenSim; OpenSim's own marker positions and
musculotendon lengths are the truth every conversion is measured against.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

opensim = pytest.importorskip(
    "opensim", reason="OpenSim's Python package is not installed (numpy < 2.1 cannot have it)"
)

from biomech_pipeline import osim  # noqa: E402
from biomech_pipeline.c3d import write_c3d_file  # noqa: E402
from biomech_pipeline.commands import scale  # noqa: E402
from biomech_pipeline.model import BiomechModel, ModelError  # noqa: E402

BODIES = {  # name -> (mass kg, centre of mass m)
    "thorax": (20.0, (0, -0.2, 0)),
    "clavicle": (0.2, (0, 0, 0.07)),
    "scapula": (0.7, (-0.05, 0, 0)),
    "humerus": (2.0, (0, -0.16, 0)),
    "ulna": (1.1, (0, -0.12, 0)),
    "radius": (0.4, (0, -0.12, 0)),
}
JOINTS = [  # (name, parent, child, offset m, rotation axes, coordinates, ranges rad)
    (
        "sc",
        "thorax",
        "clavicle",
        (0.01, 0, 0.02),
        [(0, 1, 0), (1, 0, 0)],
        ["sc_y", "sc_x"],
        [(-0.6, 0.6), (-0.8, 0.3)],
    ),
    (
        "ac",
        "clavicle",
        "scapula",
        (-0.02, 0.02, 0.15),
        [(0, 1, 0), (1, 0, 0), (0, 0, 1)],
        ["ac_y", "ac_x", "ac_z"],
        [(-0.7, 0.7)] * 3,
    ),
    (
        "gh",
        "scapula",
        "humerus",
        (-0.01, -0.035, 0.01),
        [(0, 1, 0), (-0.99, 0, 0.14), (0, 0.2, 0.98)],
        ["plane", "elev", "rot"],
        [(-1.5, 2.5), (0.0, 2.5), (-1.5, 1.2)],
    ),
    ("elbow", "humerus", "ulna", (0, -0.3, 0), [(0.05, -0.02, 1)], ["flex"], [(0.0, 2.5)]),
    (
        "radioulnar",
        "ulna",
        "radius",
        (0.02, -0.01, 0.02),
        [(0.05, 0.99, -0.1)],
        ["pro"],
        [(-1.5, 1.5)],
    ),
]
MARKERS = {
    "thorax": [(0.1, 0, 0), (0, -0.1, 0.05), (0.05, 0.1, 0)],
    "clavicle": [(0, 0.02, 0.1)],
    "scapula": [(-0.05, 0.02, 0), (-0.1, -0.05, -0.05), (-0.08, 0, 0.05)],
    "humerus": [(0.03, -0.1, 0), (0, -0.28, 0.03), (0, -0.28, -0.03)],
    "ulna": [(0.02, -0.1, 0.01)],
    "radius": [(0.03, -0.22, 0), (-0.02, -0.22, 0.01)],
}
MUSCLES = {  # name -> path points (body, location)
    "biceps": [
        ("scapula", (-0.02, -0.03, 0.02)),
        ("humerus", (0.02, -0.15, 0.01)),
        ("radius", (0.01, -0.05, 0)),
    ],
    "deltoid": [("clavicle", (0, 0.01, 0.12)), ("humerus", (0.01, -0.1, 0.01))],
}


def _v(values) -> str:
    return " ".join(f"{float(a):.9g}" for a in values)


def _frame(name: str, body: str, offset=(0, 0, 0)) -> str:
    parent = "/ground" if body == "ground" else f"/bodyset/{body}"
    return (
        f'<PhysicalOffsetFrame name="{name}"><socket_parent>{parent}</socket_parent>'
        f"<translation>{_v(offset)}</translation><orientation>0 0 0</orientation>"
        "</PhysicalOffsetFrame>"
    )


def _transform_axis(name: str, coordinate: str, axis) -> str:
    function = (
        '<LinearFunction name="function"><coefficients>1 0</coefficients></LinearFunction>'
        if coordinate
        else '<Constant name="function"><value>0</value></Constant>'
    )
    return (
        f'<TransformAxis name="{name}"><coordinates>{coordinate}</coordinates>'
        f"<axis>{_v(axis)}</axis>{function}</TransformAxis>"
    )


def _custom_joint(name, parent, child, offset, axes, coordinates, ranges) -> str:
    axes = [np.asarray(a, dtype=float) for a in axes]
    for candidate in np.eye(3):  # unused rotation axes: independent of the used ones
        if len(axes) < 3 and np.linalg.matrix_rank(np.array([*axes, candidate])) > len(axes):
            axes.append(candidate)
    names = [*coordinates, "", ""][:3]
    rotations = "".join(_transform_axis(f"rotation{i + 1}", names[i], axes[i]) for i in range(3))
    translations = "".join(
        _transform_axis(f"translation{i + 1}", "", np.eye(3)[i]) for i in range(3)
    )
    coordinate_set = "".join(
        f'<Coordinate name="{c}"><default_value>0</default_value><range>{_v(r)}</range>'
        "<clamped>false</clamped></Coordinate>"
        for c, r in zip(coordinates, ranges, strict=True)
    )
    return (
        f'<CustomJoint name="{name}"><socket_parent_frame>{parent}_offset'
        f"</socket_parent_frame><socket_child_frame>{child}_offset</socket_child_frame>"
        f"<coordinates>{coordinate_set}</coordinates><frames>"
        f"{_frame(f'{parent}_offset', parent, offset)}{_frame(f'{child}_offset', child)}"
        f"</frames><SpatialTransform>{rotations}{translations}</SpatialTransform>"
        "</CustomJoint>"
    )


def osim_text() -> str:
    """The test model as OpenSim 4 XML."""
    bodies = "".join(
        f'<Body name="{n}"><mass>{m}</mass><mass_center>{_v(c)}</mass_center>'
        "<inertia>0.01 0.012 0.008 0 0 0</inertia></Body>"
        for n, (m, c) in BODIES.items()
    )
    weld = (
        '<WeldJoint name="ground_thorax"><socket_parent_frame>ground_offset'
        "</socket_parent_frame><socket_child_frame>thorax_offset</socket_child_frame>"
        f"<frames>{_frame('ground_offset', 'ground', (0, 1.2, 0))}"
        f"{_frame('thorax_offset', 'thorax')}</frames></WeldJoint>"
    )
    joints = weld + "".join(_custom_joint(*j) for j in JOINTS)
    markers = "".join(
        f'<Marker name="{b}_{k}"><socket_parent_frame>/bodyset/{b}'
        f"</socket_parent_frame><location>{_v(p)}</location></Marker>"
        for b, points in MARKERS.items()
        for k, p in enumerate(points)
    )
    muscles = "".join(
        f'<Thelen2003Muscle name="{name}"><GeometryPath name="path"><PathPointSet><objects>'
        + "".join(
            f'<PathPoint name="{name}_{k}"><socket_parent_frame>/bodyset/{b}'
            f"</socket_parent_frame><location>{_v(p)}</location></PathPoint>"
            for k, (b, p) in enumerate(points)
        )
        + "</objects></PathPointSet></GeometryPath><max_isometric_force>800"
        "</max_isometric_force><optimal_fiber_length>0.12</optimal_fiber_length>"
        "<tendon_slack_length>0.1</tendon_slack_length></Thelen2003Muscle>"
        for name, points in MUSCLES.items()
    )
    return (
        '<?xml version="1.0" encoding="UTF-8" ?><OpenSimDocument Version="40000">'
        '<Model name="shoulder_probe"><gravity>0 -9.8065 0</gravity>'
        f'<BodySet name="bodyset"><objects>{bodies}</objects></BodySet>'
        f'<JointSet name="jointset"><objects>{joints}</objects></JointSet>'
        f'<ForceSet name="forceset"><objects>{muscles}</objects></ForceSet>'
        f'<MarkerSet name="markerset"><objects>{markers}</objects></MarkerSet>'
        "</Model></OpenSimDocument>"
    )


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    """The test model, as OpenSim writes it (the form users' files have)."""
    folder = tmp_path_factory.mktemp("osim")
    (folder / "terse.osim").write_text(osim_text(), encoding="utf-8")
    model = opensim.Model(str(folder / "terse.osim"))
    model.initSystem()
    model.printToXML(str(folder / "shoulder.osim"))
    return folder / "shoulder.osim"


def opensim_markers(path, values: dict[str, float]) -> dict[str, np.ndarray]:
    """OpenSim's marker positions (m, ground) with the named coordinates set, others 0."""
    model = opensim.Model(str(path))
    state = model.initSystem()
    coordinates = model.getCoordinateSet()
    for i in range(coordinates.getSize()):
        coordinates.get(i).setValue(state, 0.0, False)
    for name, value in values.items():
        coordinates.get(name).setValue(state, value, False)
    model.realizePosition(state)
    markers = model.getMarkerSet()
    return {
        markers.get(i).getName(): markers.get(i).getLocationInGround(state).to_numpy()
        for i in range(markers.getSize())
    }


def test_the_conversion_puts_every_marker_where_opensim_does(model_file, tmp_path):
    report = osim.convert_osim(model_file, tmp_path / "shoulder.bioMod")
    coordinates = [c for j in JOINTS for c in j[5]]
    assert [c.coordinate for c in report.coordinates] == coordinates
    assert max(c.max_marker_error_m for c in report.coordinates) < 1e-5
    assert report.tilted_joints == ("ac",)  # the left-handed y-x-z scapula
    assert report.muscle_length_errors_m == {}  # both muscles' lengths are OpenSim's
    saved = json.loads((tmp_path / "shoulder.conversion.json").read_text(encoding="utf-8"))
    assert [c["coordinate"] for c in saved["coordinates"]] == coordinates
    # a combined pose, not one of the checked ones: every marker where OpenSim puts it
    model = BiomechModel.load(tmp_path / "shoulder.bioMod")
    pose = dict(
        zip(coordinates, [0.3, -0.2, 0.25, -0.3, 0.4, 0.8, 1.1, -0.6, 1.2, 0.7], strict=True)
    )
    truth = opensim_markers(model_file, pose)
    ours = model.markers(np.array(list(pose.values())))
    for name, position in zip(model.names.markers, ours, strict=True):
        assert np.linalg.norm(position - truth[name]) < 1e-5, name


def test_biobuddy_alone_reverses_the_left_handed_axis_and_the_check_says_so(model_file, tmp_path):
    """Without the workaround biobuddy's bioMod turns ac_z the wrong way: refused, named.
    (When biobuddy fixes it, this fails: then the workaround can go.)"""
    from biobuddy import BiomechanicalModelReal

    path = tmp_path / "plain.bioMod"
    BiomechanicalModelReal().from_osim(str(model_file)).to_biomod(str(path), with_mesh=False)
    with pytest.raises(osim.OsimError, match=r"ac_z -> \w+: [1-9][\d.]* mm") as caught:
        osim.check_conversion(model_file, path)
    assert "sc_y" not in str(caught.value) and "plane" not in str(caught.value)


def test_a_wrong_marker_is_refused_and_a_wrong_muscle_path_is_listed(model_file, tmp_path):
    path = tmp_path / "shoulder.bioMod"
    osim.convert_osim(model_file, path)
    text = path.read_text(encoding="utf-8")
    start = text.index("viapoint\tbiceps_1")
    block = text[start : text.index("endviapoint", start)]
    moved = block.replace("position", "position\t0.01 0.0 0.0 //", 1)
    path.write_text(text.replace(block, moved), encoding="utf-8")
    report = osim.check_conversion(model_file, path)
    assert set(report.muscle_length_errors_m) == {"biceps"}
    assert report.muscle_length_errors_m["biceps"] > 1e-3
    start = text.index("marker\thumerus_1")
    block = text[start : text.index("endmarker", start)]
    path.write_text(
        text.replace(block, block.replace("position", "position\t0 0 0 //", 1)), encoding="utf-8"
    )
    with pytest.raises(osim.OsimError, match="all coordinates 0"):
        osim.check_conversion(model_file, path)


def test_a_mapping_names_the_biomod_and_scale_converts_the_osim(model_file, tmp_path, capsys):
    with pytest.raises(ModelError, match=r"python -m biomech_pipeline\.commands\.osim"):
        BiomechModel.load(model_file)
    pose = {"sc_y": 0.1, "ac_x": -0.1, "plane": 0.3, "elev": 0.5, "flex": 1.0}
    truth = opensim_markers(model_file, pose)
    names = sorted(truth)
    rng = np.random.default_rng(2)
    markers = np.array([truth[n] for n in names])[None] + rng.normal(0, 2e-4, (40, len(names), 3))
    write_c3d_file(tmp_path / "static.c3d", names, markers, 100.0)
    mapping = {
        "model": str(model_file),
        "markers": {n: n for n in names},
        "unactuated_dofs": [],
        "force_sensor": {"marker": "radius_0"},
    }
    (tmp_path / "mapping.yaml").write_text(yaml.safe_dump(mapping), encoding="utf-8")
    config = {
        "factors": {
            "arm": {
                "pairs": [["humerus_0", "humerus_1"], ["humerus_0", "humerus_2"]],
                "scales": {"humerus": "xyz"},
            }
        }
    }
    (tmp_path / "scaling.yaml").write_text(yaml.safe_dump(config), encoding="utf-8")
    out = tmp_path / "scaled"
    code = scale.main(
        [
            str(tmp_path / "static.c3d"),
            "--mapping",
            str(tmp_path / "mapping.yaml"),
            "--out",
            str(out),
            "--scaling",
            str(tmp_path / "scaling.yaml"),
        ]
    )
    assert code == 0, capsys.readouterr().err
    assert (out / "generic.bioMod").is_file() and (out / "generic.conversion.json").is_file()
    record = json.loads((out / "scaling.json").read_text(encoding="utf-8"))
    assert record["scales"]["arm"] == pytest.approx(1.0, abs=2e-3)  # the subject is the model
    scaled = BiomechModel.load(out / "model.bioMod")
    assert scaled.nq == 10 and set(names) <= set(scaled.names.markers)


@pytest.mark.parametrize("which", ["default", "converted"])
def test_a_biomod_written_as_osim_is_the_same_model_for_opensim(which, model_file, tmp_path):
    """`write_osim` of the default model (free thorax: translations and rotations) and of
    the converted test model (biobuddy's virtual segments, non-orthogonal axes): OpenSim
    puts every marker where biorbd does, every coordinate alone and all at once, and the
    coordinates are clamped to the bioMod's ranges."""
    from biomech_pipeline.model_builder import ModelOptions

    if which == "default":
        model = BiomechModel.default(ModelOptions(thorax="free"))
    else:
        osim.convert_osim(model_file, tmp_path / "converted.bioMod")
        model = BiomechModel.load(tmp_path / "converted.bioMod")
    path = osim.write_osim(model, tmp_path / "written.osim")
    # biobuddy's bioMod carries 6-decimal rotation matrices, which the .osim's angles
    # orthonormalize: 10 um there; the generated default model has exact ones
    tolerance = 1e-9 if which == "default" else 1e-5
    report = osim.check_conversion(path, model.path, tolerance_m=tolerance)
    assert len(report.coordinates) == model.nq and report.combined_pose_error_m < tolerance
    opened = opensim.Model(str(path))
    opened.initSystem()
    for i, name in enumerate(model.names.dofs):
        coordinate = opened.getCoordinateSet().get(name)
        bounded = bool(np.isfinite(model.q_lower[i]))
        assert coordinate.get_clamped() == bounded, name
        if bounded:
            assert coordinate.getRangeMin() == pytest.approx(model.q_lower[i], abs=1e-9)
            assert coordinate.getRangeMax() == pytest.approx(model.q_upper[i], abs=1e-9)
