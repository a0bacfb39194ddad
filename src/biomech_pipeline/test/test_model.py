"""The generated default model: structure, inertia, actuation, anatomical signs, errors."""

import ctypes
from pathlib import Path

import numpy as np
import pytest

from biomech_pipeline import model_data as data
from biomech_pipeline.model import DEFAULT_MODELS, BiomechModel, ModelError
from biomech_pipeline.model_builder import (
    DOF_NAMES_ARM,
    REFERENCE_POSE_ARM,
    ModelBuildError,
    ModelOptions,
    build_biomod,
)

MOMENT_ARM_MIN_M = 0.005  # a DoF counts as actuated in a direction beyond 5 mm


def moment_arms(model, q):
    model.biorbd.updateMuscles(q, True)
    return -model.biorbd.musclesLengthJacobian(q).to_array()  # (n_muscles, nq)


def test_structure(right_model):
    names = right_model.names
    assert names.dofs == DOF_NAMES_ARM
    assert names.technical_markers == tuple(m.name for m in data.RGBD_MARKERS)
    assert set(data.RECORDED_MUSCLES.values()) <= set(names.muscles)
    assert len(names.muscles) >= 31
    assert set(right_model.muscle_types()) == {"hilldegroote"}
    right_model.require_affine_muscles()


def test_free_thorax_adds_six_leading_dofs():
    model = BiomechModel.default(ModelOptions(thorax="free", muscles=False))
    assert model.nq == 16
    assert model.names.dofs[:6] == ModelOptions(thorax="free").dof_names[:6]


def test_default_models_are_written_once_and_reused(tmp_path):
    """Loading the default model leaves no folder behind: the same options load the same
    file (its content unchanged), other options another one."""
    import tempfile

    before = set(Path(tempfile.gettempdir()).iterdir())
    first = BiomechModel.default(ModelOptions(height_m=1.81, muscles=False))
    again = BiomechModel.default(ModelOptions(height_m=1.81, muscles=False))
    other = BiomechModel.default(ModelOptions(height_m=1.82, muscles=False))
    assert first.path == again.path != other.path
    assert first.path.read_text(encoding="utf-8") == build_biomod(
        ModelOptions(height_m=1.81, muscles=False)
    )
    assert set(Path(tempfile.gettempdir()).iterdir()) - before <= {DEFAULT_MODELS}
    assert not list(first.path.parent.glob(".default.bioMod.*"))  # no partial file left


def test_mass_is_the_sum_of_the_published_fractions(right_model):
    mass = data.REFERENCE_MASS_KG
    arm = sum(fraction for fraction, _, _ in data.SEGMENT_INERTIA.values()) * mass
    expected = arm + data.THORAX_MASS_FRACTION * mass + data.CLAVICLE_MASS_KG + data.SCAPULA_MASS_KG
    assert right_model.biorbd.mass() == pytest.approx(expected, rel=1e-6)


def test_segment_lengths_follow_stature():
    tall = BiomechModel.default(ModelOptions(height_m=1.90, muscles=False))
    q = np.zeros(10)
    markers = dict(zip(tall.names.markers, tall.markers(q), strict=True))
    upper_arm = np.linalg.norm(markers["epic_l"] - markers["delt"])
    ref = BiomechModel.default(ModelOptions(muscles=False))
    ref_markers = dict(zip(ref.names.markers, ref.markers(q), strict=True))
    ref_upper_arm = np.linalg.norm(ref_markers["epic_l"] - ref_markers["delt"])
    assert upper_arm / ref_upper_arm == pytest.approx(1.90 / 1.75, rel=0.02)


def test_left_side_mirrors_the_right(right_model, left_model):
    q = np.zeros(10)
    right, left = right_model.markers(q), left_model.markers(q)
    # thorax Z (subject's right) is lab -y: mirroring flips lab y only
    np.testing.assert_allclose(left[:, [0, 2]], right[:, [0, 2]], atol=1e-9)
    np.testing.assert_allclose(left[:, 1], -right[:, 1], atol=1e-9)


def test_lab_frame_is_z_up(right_model):
    markers = dict(zip(right_model.names.markers, right_model.markers(np.zeros(10)), strict=True))
    assert markers["ster"][2] > markers["xiph"][2] + 0.1  # sternum above xiphoid
    assert markers["epic_l"][2] < markers["delt"][2] - 0.1  # elbow below shoulder
    assert markers["ster"][0] > markers["C7"][0]  # subject faces lab +x


@pytest.fixture(scope="module")
def model_31_muscles():
    return BiomechModel.default(ModelOptions(excluded_muscles=data.EXCLUDED_FOR_31_MUSCLES))


@pytest.mark.parametrize("variant", ["default", "31_muscles"])
@pytest.mark.parametrize("pose", ["reference", "neutral_flexed_elbow"])
def test_every_dof_is_actuated_both_ways(right_model, model_31_muscles, variant, pose):
    model = right_model if variant == "default" else model_31_muscles
    q = np.array(REFERENCE_POSE_ARM) if pose == "reference" else np.zeros(10)
    if pose != "reference":
        q[DOF_NAMES_ARM.index("ulna_RotZ")] = 1.0
    arms = moment_arms(model, q)
    for j, dof in enumerate(DOF_NAMES_ARM):
        assert arms[:, j].max() > MOMENT_ARM_MIN_M, f"nothing moves {dof} positively"
        assert arms[:, j].min() < -MOMENT_ARM_MIN_M, f"nothing moves {dof} negatively"


# (muscle, DoF, expected sign of the moment arm) for the right arm at the reference pose:
# +ulna_RotZ = elbow flexion, +humerus_RotZ = flexion, +humerus_RotX = adduction (right),
# +radius_RotY = pronation (right), +clavicle_RotX = depression, +clavicle_RotY = protraction.
ANATOMY = [
    ("BIClong", "ulna_RotZ", 1),
    ("BRA", "ulna_RotZ", 1),
    ("TRIlong", "ulna_RotZ", -1),
    ("TRIlat", "ulna_RotZ", -1),
    ("DELT1", "humerus_RotZ", 1),
    ("DELT3", "humerus_RotZ", -1),
    ("LAT", "humerus_RotZ", -1),
    ("DELT2", "humerus_RotX", -1),
    ("PECM2", "humerus_RotX", 1),
    ("PQ", "radius_RotY", 1),
    ("SUP", "radius_RotY", -1),
    ("INFSP", "humerus_RotY", -1),
    ("SUBSC", "humerus_RotY", 1),
    ("TRP1", "clavicle_RotX", -1),
    ("SRA2", "clavicle_RotY", 1),
]


def test_excluded_muscles_are_left_out(model_31_muscles):
    names = model_31_muscles.names.muscles
    assert len(names) == 31
    assert not set(data.EXCLUDED_FOR_31_MUSCLES) & set(names)
    assert set(data.RECORDED_MUSCLES.values()) <= set(names)


@pytest.mark.parametrize(("muscle", "dof", "sign"), ANATOMY)
def test_anatomical_moment_arm_signs(right_model, muscle, dof, sign):
    arms = moment_arms(right_model, np.array(REFERENCE_POSE_ARM))
    value = arms[right_model.names.muscles.index(muscle), DOF_NAMES_ARM.index(dof)]
    assert sign * value > MOMENT_ARM_MIN_M / 2, f"{muscle} on {dof}: {value * 1000:.1f} mm"


def test_fibres_are_optimal_in_the_reference_pose(right_model):
    q = np.array(REFERENCE_POSE_ARM)
    m = right_model.biorbd
    m.updateMuscles(q, True)
    for i in range(m.nbMuscles()):
        muscle, c = m.muscle(i), m.muscle(i).characteristics()
        fibre = (muscle.musculoTendonLength(m, q, False) - c.tendonSlackLength()) / np.cos(
            c.pennationAngle()
        )
        assert fibre / c.optimalLength() == pytest.approx(1.0, abs=1e-4)
        assert c.tendonSlackLength() > 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"side": "up"}, "side 'up'"),
        ({"thorax": "floating"}, "thorax 'floating'"),
        ({"height_m": 175.0}, "expected a stature in metres"),
        ({"mass_kg": 0.07}, "expected a body mass in kg"),
        ({"excluded_muscles": ("BICEPS",)}, "are not default-model muscles"),
    ],
)
def test_bad_options(kwargs, match):
    with pytest.raises(ModelBuildError, match=match):
        ModelOptions(**kwargs)


def test_markers_in_millimetres_are_refused(right_model):
    markers = right_model.technical_markers(np.zeros(10)) * 1000
    with pytest.raises(ModelError, match="look like millimetres"):
        right_model.check_markers(markers)
    with pytest.raises(ModelError, match=r"expected \(13, 3\)"):
        right_model.check_markers(markers[:5])


def test_non_affine_muscles_are_refused(tmp_path):
    text = build_biomod(ModelOptions()).replace("type hilldegroote", "type hill", 1)
    path = tmp_path / "hill.bioMod"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ModelError, match=r"not of an affine type"):
        BiomechModel.load(path).require_affine_muscles()


def test_missing_model_file(tmp_path):
    with pytest.raises(ModelError, match="does not exist"):
        BiomechModel.load(tmp_path / "nope.bioMod")


def test_joint_ranges_of_the_default_model_and_of_a_biomod_without_them(tmp_path):
    """The default model's anatomical ranges (model_builder.RANGES_DEG), mirrored for the left
    side on rotations about X and Y; a free thorax and a bioMod without ranges unbounded."""
    import math

    from biomech_pipeline.model_builder import RANGES_DEG

    right = BiomechModel.default(ModelOptions(side="right", thorax="free"))
    left = BiomechModel.default(ModelOptions(side="left"))
    assert np.isinf(right.q_lower[:6]).all() and np.isinf(right.q_upper[:6]).all()
    flat = [r for segment in RANGES_DEG.values() for r in segment]
    np.testing.assert_allclose(np.degrees(right.q_lower[6:]), [lo for lo, _ in flat], atol=1e-3)
    np.testing.assert_allclose(np.degrees(right.q_upper[6:]), [hi for _, hi in flat], atol=1e-3)
    for k, name in enumerate(left.names.dofs):
        lo, hi = flat[k]
        if name[-1] in "XY":
            lo, hi = -hi, -lo
        assert math.degrees(left.q_lower[k]) == pytest.approx(lo, abs=1e-3), name
        assert math.degrees(left.q_upper[k]) == pytest.approx(hi, abs=1e-3), name
    path = tmp_path / "bare.bioMod"
    path.write_text(
        "version 4\nsegment body\n    rotations xy\n    mass 1\nendsegment\n", encoding="utf-8"
    )
    bare = BiomechModel.load(path)
    assert np.isinf(bare.q_lower).all() and np.isinf(bare.q_upper).all()


class _MallInfo2(ctypes.Structure):
    _fields_ = [
        (name, ctypes.c_size_t)
        for name in (
            "arena",
            "ordblks",
            "smblks",
            "hblks",
            "hblkhd",
            "usmblks",
            "fsmblks",
            "uordblks",
            "fordblks",
            "keepcost",
        )
    ]


def _allocated_bytes() -> int:
    """Bytes the C heap has handed out and not got back (glibc's mallinfo2)."""
    libc = ctypes.CDLL(None)
    libc.mallinfo2.restype = _MallInfo2
    info = libc.mallinfo2()
    return info.uordblks + info.hblkhd


def _growth_per_call(call, calls: int = 20000) -> float:
    call()
    start = _allocated_bytes()
    for _ in range(calls):
        call()
    return (_allocated_bytes() - start) / calls


@pytest.mark.skipif(
    not hasattr(ctypes.CDLL(None), "mallinfo2"), reason="needs glibc's mallinfo2 (glibc 2.33+)"
)
def test_biorbd_vectors_are_filled_in_place_and_leak_nothing(right_model):
    """biorbd reads back exactly the values written in place (generalized vectors and the
    hand force's Vector3d), its results equal those of its own numpy conversion, and the
    per-frame calls stop growing memory (that conversion, measured beside them by the same
    gauge, grows it by 100+ B per call)."""
    import biorbd

    from biomech_pipeline.dynamics import HandForce, InverseDynamics

    model, b = right_model, right_model.biorbd
    dynamics = InverseDynamics(model, HandForce())
    assert model.q_vector.in_place and dynamics._force.in_place, "biorbd's layout not recognized"
    rng = np.random.default_rng(4)
    forces = b.externalForceSet()
    for _ in range(5):
        q, qdot, qddot = rng.uniform(-1.0, 1.0, (3, model.nq))
        force = rng.uniform(-50.0, 50.0, 3)
        assert np.array_equal(model.q_vector.fill(q).to_array(), q)
        assert np.array_equal(dynamics._force.fill(force).to_array(), force)
        reference = np.array([m.to_array() for m in b.markers(q)])
        np.testing.assert_array_equal(model.markers(q), reference)
        forces.setZero()
        forces.addTranslationalForce(force, "radius", np.array([0.0, -0.31, 0.0]))
        tau = b.InverseDynamics(q, qdot, qddot, forces).to_array()
        np.testing.assert_array_equal(dynamics.torques(q, qdot, qddot, force), tau)
    q, qdot, qddot = rng.uniform(-1.0, 1.0, (3, model.nq))
    leaky = _growth_per_call(lambda: b.markers(biorbd.GeneralizedCoordinates(q)))
    in_place = _growth_per_call(
        lambda: (
            model.markers(q),
            b.updateMuscles(model.q_vector.fill(q), model.qdot_vector.fill(qdot), True),
        )
    )
    assert leaky > 100.0, f"the gauge did not see biorbd's own leak ({leaky:.0f} B per call)"
    assert in_place < 10.0, f"{in_place:.0f} B per call"
    # biorbd's external force set keeps ~50 B per force added, however it is given
    with_force = _growth_per_call(lambda: dynamics.torques(q, qdot, qddot, np.ones(3)))
    assert with_force < 100.0, f"{with_force:.0f} B per call"
