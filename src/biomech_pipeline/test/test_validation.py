"""Validation statistics on hand-computed examples and known transforms."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from biomech_pipeline.validation.agreement import (
    ValidationError,
    apply,
    apply_inverse,
    bland_altman,
    cycle_profiles,
    cycles,
    distribution,
    fill_frame_gaps,
    resample,
    rigid_registration,
    rmse,
    time_offset,
)


def test_distribution_by_hand_leaves_non_finite_values_out():
    # 1..20 with NaN and inf: median 10.5, p95 (linear) 19.05, mean 10.5, n 20
    values = [*range(20, 0, -1), float("nan"), float("inf")]
    assert distribution(values, "_ms") == pytest.approx(
        {"median_ms": 10.5, "p95_ms": 19.05, "mean_ms": 10.5, "n": 20}
    )
    empty = distribution([float("nan")])
    assert empty["n"] == 0 and np.isnan([empty["median"], empty["p95"], empty["mean"]]).all()


def test_bland_altman_by_hand():
    # differences 1, 0, 1, -1: mean 0.25; SD sqrt(2.75 / 3) = 0.957427...
    agreement = bland_altman([1, 2, 3, 4], [0, 2, 2, 5])
    assert agreement.bias == pytest.approx(0.25)
    assert agreement.sd == pytest.approx(0.9574271077563381)
    assert agreement.lower == pytest.approx(0.25 - 1.96 * 0.9574271077563381)
    assert agreement.upper == pytest.approx(0.25 + 1.96 * 0.9574271077563381)
    assert agreement.n == 4
    assert bland_altman([1, np.nan, 3], [0, 1, 2]).n == 2  # NaN pairs left out
    with pytest.raises(ValidationError, match="at least 2"):
        bland_altman([1.0], [0.0])


def test_rmse_by_hand():
    assert rmse([3, 0], [0, 4]) == pytest.approx(np.sqrt((9 + 16) / 2))
    assert rmse([1, np.nan], [0, 5]) == pytest.approx(1.0)
    assert np.isnan(rmse([np.nan], [1.0]))


def test_registration_recovers_a_known_transform_with_noise():
    rng = np.random.default_rng(0)
    rotation = Rotation.from_euler("xyz", [20, -35, 110], degrees=True).as_matrix()
    translation = np.array([0.4, -1.2, 0.9])
    source = rng.uniform(-0.3, 0.3, (60, 13, 3)) + np.array([0, 0, 1.0])  # camera frame
    target = apply(rotation, translation, source) + rng.normal(0, 0.0002, source.shape)
    source[3, 5] = np.nan  # a missing marker is skipped
    r, t = rigid_registration(source, target)
    assert np.linalg.det(r) == pytest.approx(1.0)
    probe = rng.uniform(-0.5, 0.5, (100, 3))
    moved = apply(r, t, probe) - apply(rotation, translation, probe)
    assert np.abs(moved).max() < 1e-4  # < 0.1 mm over the whole working volume
    np.testing.assert_allclose(apply_inverse(r, t, apply(r, t, probe)), probe, atol=1e-12)
    with pytest.raises(ValidationError, match="at least 3"):
        rigid_registration(source[:1, :2], target[:1, :2])


def test_gaps_are_interpolated_from_frame_numbers():
    numbers = np.array([10, 11, 13, 14, 60])
    values = np.array([[0.0], [1.0], [3.0], [4.0], [50.0]])
    full, filled = fill_frame_gaps(numbers, values, max_gap=5)
    assert full.tolist() == list(range(10, 61))
    assert filled[2, 0] == pytest.approx(2.0)  # frame 12, one missing frame
    assert np.isnan(filled[20, 0])  # frame 30: inside a 45-frame gap
    assert filled[-1, 0] == 50.0
    nan_inside = np.array([[0.0], [np.nan], [2.0]])
    _, filled = fill_frame_gaps(np.array([0, 1, 2]), nan_inside)
    assert filled[1, 0] == pytest.approx(1.0)


def test_resampling_60_to_120_hz_is_exact_on_a_ramp():
    t60 = np.arange(60) / 60.0
    ramp = np.column_stack([2.0 * t60, -t60])
    t120 = np.arange(118) / 120.0
    out = resample(t60, ramp, t120)
    np.testing.assert_allclose(out, np.column_stack([2.0 * t120, -t120]), atol=1e-12)
    assert np.isnan(resample(t60, ramp, np.array([2.0]))).all()  # outside the data


def test_cross_correlation_finds_a_known_lag():
    rate = 120.0
    t = np.arange(600) / rate
    a = np.sin(2 * np.pi * 1.0 * t) + 0.3 * np.sin(2 * np.pi * 2.7 * t)
    shifted = np.sin(2 * np.pi * 1.0 * (t + 0.125)) + 0.3 * np.sin(2 * np.pi * 2.7 * (t + 0.125))
    assert time_offset(a, shifted, rate, max_lag_s=0.4) == pytest.approx(0.125, abs=1 / rate)


def test_cycles_of_a_sine():
    rate = 60.0
    t = np.arange(int(5.2 * rate)) / rate
    signal = np.sin(2 * np.pi * t - 0.3)
    starts = cycles(signal, rate)  # upward crossings at t = 0.3 / (2 pi) + k s, k = 0..5
    assert starts.tolist() == [3, 63, 123, 183, 243, 303]
    np.testing.assert_allclose(np.diff(starts), rate, atol=1)
    profiles = cycle_profiles(np.column_stack([signal]), starts)
    assert profiles.shape == (5, 101, 1)
    np.testing.assert_allclose(profiles.std(axis=0), 0.0, atol=0.02)  # identical cycles


def _series(name, t, offset_deg=0.0, turn=0.0):
    from biomech_pipeline.validation.reading import Series

    dofs = ("humerus_RotZ", "ulna_RotZ")
    q = np.column_stack([0.5 * np.sin(2 * np.pi * t), 1.2 + 0.6 * np.sin(2 * np.pi * t)])
    q = q + np.radians(offset_deg) + turn
    force = np.column_stack([100 + 50 * np.sin(2 * np.pi * t)])
    return Series(
        name, {"q": (t, q, dofs), "tau": (t, q * 10, dofs), "force": (t, force, ("biceps",))}
    )


def test_run_comparison_by_hand():
    """A constant 2 deg offset (and a whole turn on top, which is not an error) gives RMSD 2,
    bias 2, zero spread; the second run is interpolated at the first's times."""
    from biomech_pipeline.validation.metrics import compare_series

    t = np.arange(0, 4, 1 / 60)
    a = _series("a", t, offset_deg=2.0, turn=2 * np.pi)
    b = _series("b", np.arange(0, 4, 1 / 120))
    c = compare_series(a, b)
    assert c["q"].rmsd == pytest.approx(2.0, abs=1e-3)
    assert c["q"].bias == pytest.approx(2.0, abs=1e-3) and c["q"].sd < 1e-2
    assert c["q"].rmsd_sd == pytest.approx(0.0, abs=1e-3)  # both DoFs 2 deg off
    assert c["force"].rmsd < 0.05 and c["force"].frames == t.size


def test_cycle_figures_of_every_run(tmp_path):
    """Mean ± SD cycle plots: one PNG per quantity, every run drawn."""
    from biomech_pipeline.validation.figures import cycle_figures

    t = np.arange(0, 6, 1 / 60)
    written = cycle_figures(
        tmp_path, [_series("rgbd", t), _series("minimal", t, 1.0)], _series("ground truth", t)
    )
    assert written == [
        "joint_angle_cycles.png",
        "joint_torque_cycles.png",
        "muscle_force_cycles.png",
    ]
    assert all((tmp_path / f).stat().st_size > 10_000 for f in written)
    assert cycle_figures(tmp_path, [_series("rgbd", t[:60])], None) == []  # < 2 cycles


def test_recovery_frames_by_hand():
    """Marker a: visible 0-4, hidden 5-7, back at 8, tracked PREDICTED 8-9 and DETECTED from
    10 (2 frames); marker b: hidden at 3-4, back at 5 but never found before the end."""
    from types import SimpleNamespace

    from biomech_pipeline.validation.metrics import recovery_frames
    from rgbd_camera.frames import LabelledMarkers

    def markers(number, pixels, status):
        return LabelledMarkers(
            number,
            number,
            ("a", "b"),
            np.array(pixels, dtype=float),
            np.zeros((2, 3)),
            np.array(status, dtype=np.uint8),
            np.ones(2, np.float32),
        )

    tracked, truth = {}, {}
    for n in range(13):
        a_visible, b_visible = not 5 <= n <= 7, not 3 <= n <= 4
        truth[n] = markers(n, [[10, 10], [50, 50]], [int(a_visible), int(b_visible)])
        a_status = 1 if (n <= 4 or n >= 10) else 2
        b_status = 1 if n <= 2 else 2
        tracked[n] = (0, markers(n, [[10, 10], [50, 50]], [a_status, b_status]))
    result = recovery_frames(SimpleNamespace(markers=tracked, truth_markers=truth))
    assert result.as_dict() == {
        "episodes": 2,
        "median": 2.0,
        "p95": 2.0,
        "max": 2,
        "unrecovered": 1,
    }


def test_each_comparison_sits_beside_the_papers_figure_of_the_same_comparison():
    """The summary and report.md take the paper's figures from one table keyed by what the
    paper compared: the rgbd vs redundant row shows Table 2's RGBD vs redundant figure, a
    pair the paper does not have shows none, and metrics.json leaves out the CSV rows and
    the error array."""
    from biomech_pipeline.validation.metrics import (
        FrameCounts,
        JointTruth,
        Metrics,
        ReferenceComparison,
        compare_series,
        method_comparison,
    )
    from biomech_pipeline.validation.report import PAPER, paper_table, report, summary

    t = np.arange(0, 4, 1 / 60)
    runs = [_series("rgbd", t, 1.0), _series("redundant", t), _series("mine", t, 3.0)]
    methods = method_comparison(runs, None)
    assert set(methods.pairs) == {"rgbd vs redundant", "rgbd vs mine", "redundant vs mine"}
    nan = float("nan")
    stage = {"median": 1.0, "p95": 2.0, "mean": 1.0, "n": 3}
    reference = ReferenceComparison(
        markers=("a", "b", "c"),
        time_offset_s=0.0,
        registration_frames=60,
        registration_residual_mm=0.1,
        rmse_mm={"all": 1.0, "image_plane": 0.5, "depth": 0.5},
        bland_altman_mm={
            a: {"bias": 0.0, "sd": 1.0, "loa_lower": -2.0, "loa_upper": 2.0} for a in "xyz"
        },
        rmse_by_depth_mm={},
        errors_m=np.zeros((5, 3, 3)),
    )
    joints = JointTruth(10, 2.0, nan, {"bias": 0.0}, rows=({"dof": "a"},))
    metrics = Metrics(
        FrameCounts(10, 9, 8),
        None,
        reference,
        joints,
        methods,
        {},
        {},
        {"tracker.total": stage, "biomech.ik": stage},
        None,
    )
    text = summary(metrics)
    rgbd_vs_redundant = PAPER["rgbd vs redundant"]["q"]
    line = next(x for x in text.splitlines() if "joint angles: rgbd vs redundant" in x)
    assert line.rstrip().endswith(f"{rgbd_vs_redundant.value:.2f} deg (RGBD vs redundant)")
    line = next(x for x in text.splitlines() if "joint angles: rgbd vs mine" in x)
    assert "(" not in line.split("deg", 1)[1]  # no paper figure for that pair
    assert "| joint angles RMSD, rgbd vs redundant run | 1.00 deg | 4.50 deg (RGBD vs" in (
        report(metrics, [])
    )
    assert compare_series(runs[0], runs[1])["q"].rmsd == pytest.approx(1.0, abs=1e-3)
    content = metrics.as_dict(paper_table())
    assert content["frames"] == {"in": 10, "tracked": 9, "processed": 8, "dropped": 1}
    assert "rows" not in content["joints_vs_ground_truth"]
    assert content["markers_vs_ground_truth"] == {} and content["latency_ms"] is None
    assert "errors_m" not in content["markers_vs_reference"]
    assert content["markers_vs_reference"]["markers"] == ["a", "b", "c"]
    assert content["paper"]["rgbd vs minimal"]["q"]["value"] == 2.34
