"""A real subject: `analyze` on a real optoelectronic trial with the default model.

tests/data/markers_analogs.c3d (see tests/data/NOTICE.md): 100 Hz, 580 frames,
real marker noise, gaps and soft-tissue motion, real EMG of the paper's 8
muscles; a subject the generic model does not fit (the mapping's M1-M3 on the
acromion tip and two scapula landmarks, unscaled). What is asserted is what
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
    """`python -m biomech_pipeline.MODULE ARGS`, which must succeed."""
    result = subprocess.run([sys.executable, "-m", f"biomech_pipeline.{module}",
                             *map(str, args)], capture_output=True, text=True,
                            timeout=300)  # fmt: skip
    assert result.returncode == 0, result.stderr
    return result


def analyzed(out, mapping):
    result = run("analyze", TRIAL, "--mapping", mapping, "--mvc-c3d", TRIAL, "--out", out,
                 "--quiet")  # fmt: skip
    return out, result.stdout


@pytest.fixture(scope="module")
def unscaled(tmp_path_factory):
    return analyzed(tmp_path_factory.mktemp("real_trial") / "unscaled", MAPPING)


@pytest.fixture(scope="module")
def scaled(tmp_path_factory):
    """Scaled on the trial itself: factors from every frame, markers placed on the first 30
    (the subject nearly still: every marker within 2 cm of its mean)."""
    folder = tmp_path_factory.mktemp("real_trial_scaled")
    run("scale", TRIAL, "--mapping", MAPPING, "--scaling", SCALING, "--static-frames", "0:30",
        "--out", folder / "scale")  # fmt: skip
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


def test_the_angles_are_continuous(unscaled):
    """No step of a turn (before: 360 deg steps at restarts) and no restart at all: the
    markers move smoothly. Where the forearm's two ulna markers are missing (frames
    137-168) the radial styloid alone cannot tell pronation from elbow flexion: pronation
    is held (before: it drifted to 180 deg and stepped back by 70 deg); its refit when
    they return steps by ~11 deg: at most 1 such frame, none above 30 deg (target 0)."""
    out, _ = unscaled
    steps = steps_deg(out)
    assert steps.max() < 30.0, steps.max()
    assert (steps > 10.0).sum() <= 1, np.flatnonzero(steps > 10.0)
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
    assert ik[:, header.index("markers_used")].max() == 13


def test_the_scaled_model_fits_the_subject_better(unscaled, scaled):
    """Scaling and marker placement on the trial: the residual the IK reaches at least 30 %
    below the unscaled model's (issue target; measured 43 -> 11 mm); angles continuous (at
    most 3 steps above 10 deg, at the ulna markers' return); no restart."""
    residuals = []
    for out, _ in (unscaled, scaled):
        header, ik = table(out / "ik.csv")
        residuals.append(np.median(ik[:, header.index("residual_m")]))
    assert residuals[1] < 0.7 * residuals[0], residuals
    steps = steps_deg(scaled[0])
    assert steps.max() < 30.0 and (steps > 10.0).sum() <= 3, np.flatnonzero(steps > 10.0)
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


def test_poses_outside_the_joint_ranges_are_counted(unscaled):
    """The IK does not enforce the ranges yet: what it outputs outside them is counted, per
    frame in ik.csv and over the run in timing.json (equal sums)."""
    out, _ = unscaled
    header, ik = table(out / "ik.csv")
    timing = json.loads((out / "timing.json").read_text(encoding="utf-8"))
    per_frame = ik[:, header.index("outside_range_dofs")]
    assert timing["ik"]["outside_range_frames"] == per_frame.sum() > 0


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
