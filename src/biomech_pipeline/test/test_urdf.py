"""The URDF export: its forward kinematics, computed here from the URDF text alone (an
independent reader: joint origins, axes and types), puts every segment where biorbd does."""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree

import numpy as np
import pytest

from biomech_pipeline import urdf
from biomech_pipeline.commands import urdf as urdf_command
from biomech_pipeline.model import BiomechModel
from biomech_pipeline.model_builder import ModelOptions
from biomech_pipeline.scaling import read_model, write_model


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix about a unit axis."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def origin(element) -> np.ndarray:
    """The 4x4 transform of a URDF <origin> (xyz, then fixed-axis roll, pitch, yaw)."""
    found = element.find("origin")
    xyz = [float(v) for v in found.get("xyz").split()]
    roll, pitch, yaw = (float(v) for v in found.get("rpy").split())
    matrix = np.eye(4)
    matrix[:3, :3] = (
        rotation(np.array([0, 0, 1.0]), yaw)
        @ rotation(np.array([0, 1.0, 0]), pitch)
        @ rotation(np.array([1.0, 0, 0]), roll)
    )
    matrix[:3, 3] = xyz
    return matrix


def link_frames(text: str, positions: dict[str, float]) -> dict[str, np.ndarray]:
    """Every link's 4x4 pose in the root link's frame, joints at `positions`."""
    robot = ElementTree.fromstring(text)
    joints = {j.find("child").get("link"): j for j in robot.iter("joint")}
    frames: dict[str, np.ndarray] = {}

    def frame(link: str) -> np.ndarray:
        if link not in frames:
            joint = joints.get(link)
            if joint is None:
                frames[link] = np.eye(4)
                return frames[link]
            motion = np.eye(4)
            if joint.get("type") != "fixed":
                axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
                q = positions[joint.get("name")]
                if joint.get("type") == "prismatic":
                    motion[:3, 3] = axis * q
                else:
                    motion[:3, :3] = rotation(axis, q)
            frames[link] = frame(joint.find("parent").get("link")) @ origin(joint) @ motion
        return frames[link]

    for child in joints:
        frame(child)
    return frames


def random_pose(model: BiomechModel, rng: np.random.Generator) -> np.ndarray:
    """q within the ranges; rotations without one in (-pi, pi), translations in (-1, 1) m."""
    rotation_dof = np.array(["_Rot" in n for n in model.names.dofs])
    low = np.where(np.isfinite(model.q_lower), model.q_lower, np.where(rotation_dof, -np.pi, -1))
    high = np.where(np.isfinite(model.q_upper), model.q_upper, np.where(rotation_dof, np.pi, 1))
    return rng.uniform(low, high)


@pytest.fixture(scope="module", params=["fixed thorax", "free thorax", "biobuddy-written"])
def model(request, tmp_path_factory):
    if request.param == "fixed thorax":
        return BiomechModel.default(ModelOptions(muscles=False))
    free = BiomechModel.default(ModelOptions(thorax="free", muscles=False))
    if request.param == "free thorax":
        return free
    path = tmp_path_factory.mktemp("urdf") / "written.bioMod"
    write_model(read_model(free.path), path)  # a `base` and a `root` segment above the thorax
    return BiomechModel.load(path)


def test_urdf_forward_kinematics_is_biorbds(model):
    text = urdf.urdf_text(model)
    rng = np.random.default_rng(3)
    b = model.biorbd
    for _ in range(5):
        q = random_pose(model, rng)
        frames = link_frames(text, dict(zip(model.names.dofs, q, strict=True)))
        for i in range(b.nbSegment()):
            expected = b.globalJCS(q, i).to_array()
            np.testing.assert_allclose(frames[b.segment(i).name().to_string()], expected, atol=1e-9)


def test_joints_are_named_as_the_joint_states_with_the_ranges_as_limits(model):
    robot = ElementTree.fromstring(urdf.urdf_text(model))
    moving = [j for j in robot.iter("joint") if j.get("type") != "fixed"]
    assert [j.get("name") for j in moving] == list(model.names.dofs)
    for joint, low, high in zip(moving, model.q_lower, model.q_upper, strict=True):
        limit = joint.find("limit")
        if np.isfinite(low):
            assert (float(limit.get("lower")), float(limit.get("upper"))) == (low, high)
        elif joint.get("type") == "revolute":
            raise AssertionError(f"{joint.get('name')}: a rotation without range is continuous")
    masses = [float(m.get("value")) for m in robot.iter("mass")]
    assert sum(masses) == pytest.approx(model.biorbd.mass(), rel=1e-12)


def test_the_command_writes_the_urdf(tmp_path, capsys):
    model = BiomechModel.default(ModelOptions(muscles=False))
    assert urdf_command.main([str(model.path), "--out", str(tmp_path / "arm.urdf")]) == 0
    assert "10 joints" in capsys.readouterr().out
    assert (tmp_path / "arm.urdf").read_text(encoding="utf-8") == urdf.urdf_text(model)
    assert urdf_command.main([str(tmp_path / "missing.bioMod"), "--out", str(tmp_path / "x")]) == 2
