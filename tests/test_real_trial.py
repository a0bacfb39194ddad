"""A real subject: `analyze` on a real optoelectronic trial with the default model.

tests/data/markers_analogs.c3d (see tests/data/NOTICE.md): 100 Hz, 580 frames,
real marker noise, gaps and soft-tissue motion, real EMG of the paper's 8
muscles; a subject the generic model does not fit (17 anatomical markers on
the model's markers of the same landmarks, unscaled). What is asserted is what
holds for any real trial whose markers move smoothly: every frame solved, the
angles continuous, the filter never restarted by the model mismatch, the
mismatch itself reported, the optimization solved with activations in [0, 1],
EMG-informed with MVCs from the trial itself. Expected values come from the
C3D and the model, not from the code under test.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import TESTS_DIR
from rosbags.highlevel import AnyReader

from rgbd_camera.typestore import rgbd_typestore

TRIAL = TESTS_DIR / "data" / "markers_analogs.c3d"
MAPPING = TESTS_DIR / "data" / "markers_analogs_default_mapping.yaml"
SCALING = TESTS_DIR / "data" / "markers_analogs_scaling.yaml"
FRAMES = 580
STATUS_SOLVED = 0  # rgbd_msgs/MuscleForces


def table(path):
    """(header, rows as float array) of an analyze CSV."""
    with path.open(encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    return rows[0], np.array(rows[1:], dtype=float)


def run(module: str, *args) -> subprocess.CompletedProcess:
    """`python -m biomech_pipeline.commands.MODULE ARGS`, which must succeed."""
    result = subprocess.run(
        [sys.executable, "-m", f"biomech_pipeline.commands.{module}", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    return result


def analyzed(out, mapping):
    result = run(
        "analyze", TRIAL, "--mapping", mapping, "--mvc-c3d", TRIAL, "--out", out, "--quiet"
    )
    return out, result.stdout


@pytest.fixture(scope="module")
def unscaled(tmp_path_factory):
    return analyzed(tmp_path_factory.mktemp("real_trial") / "unscaled", MAPPING)


@pytest.fixture(scope="module")
def scaled(tmp_path_factory):
    """Scaled on the trial itself: factors from every frame, markers placed on the first 30
    (the subject nearly still: every marker within 2 cm of its mean)."""
    folder = tmp_path_factory.mktemp("real_trial_scaled")
    run(
        "scale",
        TRIAL,
        "--mapping",
        MAPPING,
        "--scaling",
        SCALING,
        "--static-frames",
        "0:30",
        "--out",
        folder / "scale",
    )
    return analyzed(folder / "analysis", folder / "scale" / "mapping.yaml")


def steps_deg(out):
    """Largest rotational step between consecutive frames, per frame (deg)."""
    header, q = table(out / "q.csv")
    rotation = [i for i, name in enumerate(header) if "_Rot" in name]
    return np.degrees(np.abs(np.diff(q[:, rotation], axis=0))).max(axis=1)


def test_every_frame_is_solved_emg_informed(unscaled):
    out, _ = unscaled
    timing = json.loads((out / "timing.json").read_text(encoding="utf-8"))
    assert timing["frames_in"] == FRAMES and timing["frames_processed"] == FRAMES
    assert timing["emg_informed"]


def forearm_gap() -> tuple[int, int]:
    """First and one past the last frame (plus one: the frame after a return) where the
    trial lacks the lateral forearm or ulnar styloid marker (NaN or zeros in the C3D)."""
    import ezc3d

    c3d = ezc3d.c3d(str(TRIAL))
    labels = list(c3d["parameters"]["POINT"]["LABELS"]["value"])
    points = c3d["data"]["points"][
        :3, [labels.index("Daphnee:LARMl"), labels.index("Daphnee:STYLu")]
    ]
    missing = np.flatnonzero((~np.isfinite(points) | (points == 0)).any(axis=(0, 1)))
    return int(missing.min()), int(missing.max()) + 2


def steps_by_dof(out):
    """(DoF names, per-frame steps (frames - 1, n_rotations) deg, q rad) of q.csv."""
    header, q = table(out / "q.csv")
    rotation = [i for i, name in enumerate(header) if "_Rot" in name]
    steps = np.degrees(np.abs(np.diff(q[:, rotation], axis=0)))
    return [header[i] for i in rotation], steps, q[:, rotation]


def both_forearm_markers_missing() -> np.ndarray:
    """Per frame, whether the trial lacks both the lateral forearm and the ulnar styloid
    marker (the radial styloid alone on the forearm)."""
    import ezc3d

    c3d = ezc3d.c3d(str(TRIAL))
    labels = list(c3d["parameters"]["POINT"]["LABELS"]["value"])
    points = c3d["data"]["points"][
        :3, [labels.index("Daphnee:LARMl"), labels.index("Daphnee:STYLu")]
    ]
    return (~np.isfinite(points) | (points == 0)).any(axis=0).all(axis=0)


def test_the_angles_are_continuous(unscaled):
    """No step of a turn (before: 360 deg steps at restarts) and no restart at all: the
    markers move smoothly. The one DoF that steps is pronation: the lateral forearm and
    ulnar styloid markers come and go between frames 125 and 175; the radial styloid alone
    (frames 137-168, 1.2-1.7 cm/rad, against 2.3 with the ulnar one) cannot say where
    pronation is on a model 36 mm off: it is held from the third such frame in a row
    (before: the misfit turned it by 60 deg, and it stepped back by 60 when the ulnar
    styloid returned). What is left: 3 steps above 10 deg, at most 20 deg, where the
    markers come back (OpenSim's IK on the same model steps 19 times, see
    benchmarks/bench_opensim_ik.py). Every other DoF stays below 10 deg per frame."""
    out, _ = unscaled
    names, steps, q = steps_by_dof(out)
    pronation = names.index("radius_RotY")
    assert steps[:, pronation].max() < 25.0, steps[:, pronation].max()
    others = np.delete(steps, pronation, axis=1)
    assert others.max() < 10.0, names[int(np.argmax(others.max(axis=0)))]
    assert (steps[:, pronation] > 10.0).sum() <= 3
    header, ik = table(out / "ik.csv")
    held = ik[:, header.index("held_dofs")] > 0
    alone = both_forearm_markers_missing()
    third = alone & np.roll(alone, 1) & np.roll(alone, 2)
    assert third.sum() >= 20 and held[third].all()
    assert (np.diff(q[:, pronation])[third[1:] & np.roll(third, 1)[1:]] == 0).all()
    timing = json.loads((out / "timing.json").read_text(encoding="utf-8"))
    assert timing["ik"]["restarts"] == 0


def test_the_model_mismatch_is_reported(unscaled):
    """The IK's per-frame residual equals, at the output pose, the RMS distance the model's
    markers keep from the measured ones — centimetres for this unscaled subject — and the
    summary says so (ik.csv, timing.json, the command's output)."""
    out, stdout = unscaled
    header, ik = table(out / "ik.csv")
    residual = ik[:, header.index("residual_m")]
    assert len(residual) == FRAMES and np.isfinite(residual).all()
    assert 0.02 < np.median(residual) < 0.08
    timing = json.loads((out / "timing.json").read_text(encoding="utf-8"))
    assert timing["ik"]["residual_median_mm"] == pytest.approx(np.median(residual) * 1e3)
    assert f"{timing['ik']['residual_median_mm']:.1f} mm median" in stdout
    assert ik[:, header.index("markers_used")].max() == 17


def test_the_scaled_model_fits_the_subject_better(unscaled, scaled):
    """Scaling and marker placement on the trial: the residual the IK reaches at least 30 %
    below the unscaled model's (issue target; measured 36 -> 11 mm); no restart; angles
    continuous but for the forearm (pronation as unscaled, with elbow flexion where the
    forearm markers return) and the humerus's first and last angles near
    90 deg of abduction (humerus_RotX near -90 deg: a gimbal lock of its Z-X-Y sequence,
    where those two angles trade against each other while the humerus itself turns less
    than 10 deg per frame, computed here from the angles with scipy)."""
    from scipy.spatial.transform import Rotation

    residuals = []
    for out, _ in (unscaled, scaled):
        header, ik = table(out / "ik.csv")
        residuals.append(np.median(ik[:, header.index("residual_m")]))
    assert residuals[1] < 0.7 * residuals[0], residuals
    names, steps, q = steps_by_dof(scaled[0])
    assert steps.max() < 90.0, steps.max()
    humerus = [names.index(f"humerus_Rot{a}") for a in "ZXY"]
    turn = Rotation.from_euler("ZXY", q[:, humerus])  # intrinsic, as the bioMod's zxy
    humerus_steps = np.degrees((turn[:-1].inv() * turn[1:]).magnitude())
    assert humerus_steps.max() < 10.0, humerus_steps.max()
    gap = forearm_gap()
    for k, j in zip(*np.nonzero(steps > 10.0), strict=True):
        if names[j] in ("humerus_RotZ", "humerus_RotY"):
            assert abs(np.degrees(q[k + 1, humerus[1]])) > 75.0, (k + 1, names[j])
        elif names[j] == "ulna_RotZ":  # with pronation, when the forearm markers return
            assert gap[0] <= k + 1 < gap[1], (k + 1, names[j])
        else:
            assert names[j] == "radius_RotY", (k + 1, names[j])
    assert (steps[:, names.index("radius_RotY")] > 10.0).sum() <= 1  # 2 before the hold
    timing = json.loads((scaled[0] / "timing.json").read_text(encoding="utf-8"))
    assert timing["ik"]["restarts"] == 0 and timing["frames_processed"] == FRAMES


def test_the_static_pose_of_the_placement_is_within_the_joint_ranges(scaled):
    """The scaled model's markers were placed at a static pose inside the model's joint
    ranges (unbounded, that fit turned the clavicle half a turn: markers placed there make
    a model whose neutral pose is absurd)."""
    from biomech_pipeline.model import BiomechModel

    folder = scaled[0].parent / "scale"
    record = json.loads((folder / "scaling.json").read_text(encoding="utf-8"))
    model = BiomechModel.load(folder / "model.bioMod")
    q = np.array([record["placement"]["q"][name] for name in model.names.dofs])
    assert (q >= model.q_lower - 1e-9).all() and (q <= model.q_upper + 1e-9).all()
    assert record["placement"]["static_motion_mm"] < 20.0


@pytest.mark.parametrize("run_name", ["unscaled", "scaled"])
def test_every_output_pose_is_within_the_joint_ranges(run_name, request):
    """The model's ranges (its bioMod's `ranges`) hold on every frame of q.csv; what the IK
    put on a bound is counted per frame in ik.csv and over the run in timing.json (equal
    sums), and is rare (the ranges fit this subject)."""
    from biomech_pipeline.mapping import SessionMapping

    out, _ = request.getfixturevalue(run_name)
    mapping = MAPPING if run_name == "unscaled" else out.parent / "scale" / "mapping.yaml"
    model = SessionMapping.load(mapping).model
    header, q = table(out / "q.csv")
    q = q[:, [header.index(name) for name in model.names.dofs]]
    assert (q >= model.q_lower - 1e-9).all() and (q <= model.q_upper + 1e-9).all()
    header, ik = table(out / "ik.csv")
    timing = json.loads((out / "timing.json").read_text(encoding="utf-8"))
    per_frame = ik[:, header.index("at_bound_dofs")]
    assert timing["ik"]["at_bound_frames"] == per_frame.sum()
    assert per_frame.sum() < 0.02 * q.size


@pytest.mark.parametrize("run_name", ["unscaled", "scaled"])
def test_the_optimization_is_solved_with_activations_in_range(run_name, request):
    out, _ = request.getfixturevalue(run_name)
    _, activation = table(out / "activation.csv")
    values = activation[:, 3:]
    assert np.isfinite(values).all() and values.min() >= 0.0 and values.max() <= 1.0
    statuses = []
    with AnyReader([out / "biomech"], default_typestore=rgbd_typestore()) as reader:
        connections = [c for c in reader.connections if c.topic == "/biomech/muscle_forces"]
        for connection, _, raw in reader.messages(connections=connections):
            statuses.append(int(reader.deserialize(raw, connection.msgtype).status))
    assert len(statuses) == FRAMES and set(statuses) == {STATUS_SOLVED}
