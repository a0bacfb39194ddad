"""A bioMod as a URDF robot, for RViz and robot_state_publisher next to a lab's robots.

The command: `python -m biomech_pipeline.commands.urdf model.bioMod --out arm.urdf`.

Each segment is a link (its mass, centre of mass and inertia about it, a
cylinder to its first child's joint as a mesh-free shape); each DoF is a joint
named as in the bioMod and in `/biomech/joint_states` (biorbd's DoF names:
`humerus_RotZ`, `thorax_TransX`), so robot_state_publisher turns the biomech
node's joint states into the segments' TF frames with no extra mapping. A
segment with several DoFs becomes a chain of joints through massless links
(`<segment>__<dof>`), translations first, then rotations about the segment's
own moving axes, as biorbd composes them; its first joint carries the
segment's offset from its parent. Ranges become joint limits (a rotation
without one is `continuous`); the root hangs on the `lab` link (the biomech
node's `lab_frame`). The biomech node publishes the text on
`robot_description` (std_msgs/String, transient local).
"""

from __future__ import annotations

import warnings
import xml.etree.ElementTree as ElementTree

import numpy as np

from biomech_pipeline.model import BiomechModel

UNIT_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
TRANSLATION_LIMIT_M = 10.0  # URDF prismatic joints need limits; a free root's is this
EFFORT, VELOCITY = 1000.0, 100.0  # limit fields URDF requires; not used by this project


def _numbers(values: object) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(values))


def _rpy(rotation: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z) of a rotation matrix. At a pitch of +-90 deg
    scipy warns that the angles are not unique and picks one set; it is still exact."""
    from scipy.spatial.transform import Rotation

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Gimbal lock detected", UserWarning)
        return Rotation.from_matrix(rotation).as_euler("xyz")


def _origin(element: ElementTree.Element, matrix: np.ndarray) -> None:
    ElementTree.SubElement(
        element, "origin", xyz=_numbers(matrix[:3, 3]), rpy=_numbers(_rpy(matrix[:3, :3]))
    )


def _shape(link: ElementTree.Element, towards: np.ndarray | None) -> None:
    """A thin cylinder from the link's origin to `towards` (m, in its frame), or a sphere."""
    visual = ElementTree.SubElement(link, "visual")
    length = float(np.linalg.norm(towards)) if towards is not None else 0.0
    if length < 1e-6:
        ElementTree.SubElement(visual, "origin", xyz="0 0 0", rpy="0 0 0")
        ElementTree.SubElement(ElementTree.SubElement(visual, "geometry"), "sphere", radius="0.03")
        return
    z = towards / length  # the cylinder's axis is its frame's z
    x = np.cross(z, (1.0, 0.0, 0.0) if abs(z[0]) < 0.9 else (0.0, 1.0, 0.0))
    x /= np.linalg.norm(x)
    frame = np.eye(4)
    frame[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    frame[:3, 3] = towards / 2
    _origin(visual, frame)
    ElementTree.SubElement(
        ElementTree.SubElement(visual, "geometry"), "cylinder", radius="0.02", length=repr(length)
    )


def urdf_text(model: BiomechModel, name: str = "arm", lab_frame: str = "lab") -> str:
    """The URDF of `model` (see the module docstring)."""
    b = model.biorbd
    segments = [b.segment(i) for i in range(b.nbSegment())]
    names = [s.name().to_string() for s in segments]
    robot = ElementTree.Element("robot", name=name)
    ElementTree.SubElement(robot, "link", name=lab_frame)
    first_child: dict[str, np.ndarray] = {}
    for i, segment in enumerate(segments):
        parent = segment.parent().to_string()
        if parent in names and parent not in first_child:
            first_child[parent] = b.localJCS(i).to_array()[:3, 3]
    dof = 0
    for i, segment in enumerate(segments):
        parent = segment.parent().to_string()
        parent = parent if parent in names else lab_frame
        offset = b.localJCS(i).to_array()
        axes = [("prismatic", a) for a in segment.seqT().to_string()]
        axes += [("revolute", a) for a in segment.seqR().to_string()]
        chain = [f"{names[i]}__{model.names.dofs[dof + k]}" for k in range(len(axes) - 1)]
        links = [parent, *chain, names[i]]
        if not axes:
            joint = ElementTree.SubElement(robot, "joint", name=f"{names[i]}_fixed", type="fixed")
            ElementTree.SubElement(joint, "parent", link=parent)
            ElementTree.SubElement(joint, "child", link=names[i])
            _origin(joint, offset)
        for k, (kind, axis) in enumerate(axes):
            lower, upper = model.q_lower[dof + k], model.q_upper[dof + k]
            bounded = bool(np.isfinite(lower) and np.isfinite(upper))
            if kind == "revolute" and not bounded:
                kind = "continuous"
            joint = ElementTree.SubElement(
                robot, "joint", name=model.names.dofs[dof + k], type=kind
            )
            ElementTree.SubElement(joint, "parent", link=links[k])
            ElementTree.SubElement(joint, "child", link=links[k + 1])
            _origin(joint, offset if k == 0 else np.eye(4))
            ElementTree.SubElement(joint, "axis", xyz=_numbers(UNIT_AXES[axis]))
            if kind != "continuous":
                low, high = (
                    (lower, upper) if bounded else (-TRANSLATION_LIMIT_M, TRANSLATION_LIMIT_M)
                )
                ElementTree.SubElement(
                    joint,
                    "limit",
                    lower=repr(float(low)),
                    upper=repr(float(high)),
                    effort=repr(EFFORT),
                    velocity=repr(VELOCITY),
                )
        for link_name in chain:
            ElementTree.SubElement(robot, "link", name=link_name)
        link = ElementTree.SubElement(robot, "link", name=names[i])
        characteristics = segment.characteristics()
        inertial = ElementTree.SubElement(link, "inertial")
        ElementTree.SubElement(
            inertial, "origin", xyz=_numbers(characteristics.CoM().to_array()), rpy="0 0 0"
        )
        ElementTree.SubElement(inertial, "mass", value=repr(float(characteristics.mass())))
        inertia = characteristics.inertia().to_array()
        ElementTree.SubElement(
            inertial,
            "inertia",
            **{
                key: repr(float(inertia[r, c]))
                for key, (r, c) in (
                    ("ixx", (0, 0)),
                    ("ixy", (0, 1)),
                    ("ixz", (0, 2)),
                    ("iyy", (1, 1)),
                    ("iyz", (1, 2)),
                    ("izz", (2, 2)),
                )
            },
        )
        _shape(link, first_child.get(names[i]))
        dof += len(axes)
    ElementTree.indent(robot)
    return '<?xml version="1.0"?>\n' + ElementTree.tostring(robot, encoding="unicode") + "\n"
