"""Segment-wise scaling recovers known factors from a synthetic static trial."""

import numpy as np
import pytest

from biomech_pipeline import model_data as data
from biomech_pipeline.model import BiomechModel
from biomech_pipeline.model_builder import ModelBuildError, ModelOptions, SegmentScales
from biomech_pipeline.scaling import ScalingError, scale_default_model

TRUE = SegmentScales(
    thorax=1.06, thorax_depth=0.95, clavicle=1.10, scapula=1.21, humerus=0.97, forearm=1.03
)  # fmt: skip (paper Table 1 magnitudes)
SUBJECT = ModelOptions(height_m=1.72, mass_kg=65.0, muscles=False)
REFERENCE_ONLY = {m.name for m in data.REFERENCE_MARKERS} | {"hand_grip"}


@pytest.fixture(scope="module")
def static_trial():
    subject = BiomechModel.default(ModelOptions(height_m=1.72, mass_kg=65.0, scales=TRUE,
                                                muscles=False))  # fmt: skip
    q = np.zeros(10)
    q[8] = 0.3  # slightly flexed elbow: pair distances do not depend on pose
    rng = np.random.default_rng(0)
    markers = subject.markers(q)[None] + rng.normal(0, 0.001, (120, len(subject.names.markers), 3))
    return subject, markers, list(subject.names.markers)


def test_all_factors_are_recovered_with_reference_markers(static_trial):
    _, markers, names = static_trial
    result = scale_default_model(markers, names, SUBJECT)
    for field, value in TRUE.__dict__.items():
        assert getattr(result.scales, field) == pytest.approx(value, rel=0.01), field


def test_rgbd_marker_set_with_caliper(static_trial):
    subject, markers, names = static_trial
    keep = [i for i, n in enumerate(names) if n not in REFERENCE_ONLY]
    q = np.zeros(10)
    q[8] = 0.3
    positions = dict(zip(names, subject.markers(q), strict=True))
    caliper = float(np.linalg.norm(positions["C7"] - positions["ster"]))
    result = scale_default_model(markers[:, keep], [names[i] for i in keep], SUBJECT, caliper)
    assert result.scales.thorax_depth == pytest.approx(TRUE.thorax_depth, rel=0.01)
    assert result.scales.humerus == pytest.approx(TRUE.humerus, rel=0.01)
    assert result.scales.scapula == 1.0  # no scapula landmarks in the RGBD set: generic


def test_scaled_model_fits_the_trial_and_keeps_segment_masses(static_trial):
    subject, markers, names = static_trial
    scaled = scale_default_model(markers, names, SUBJECT).build()
    q = np.zeros(10)
    q[8] = 0.3
    fit = np.linalg.norm(scaled.markers(q) - subject.markers(q), axis=1).max()
    generic = np.linalg.norm(BiomechModel.default(SUBJECT).markers(q) - subject.markers(q),
                             axis=1).max()  # fmt: skip
    assert fit < 0.004 < generic
    # mass: published fractions of the subject's body mass, not the body mass itself
    fractions = sum(f for f, _, _ in data.SEGMENT_INERTIA.values()) + data.THORAX_MASS_FRACTION
    expected = fractions * 65.0 + data.CLAVICLE_MASS_KG + data.SCAPULA_MASS_KG
    assert scaled.biorbd.mass() == pytest.approx(expected, rel=1e-9)
    assert scaled.biorbd.mass() < 0.3 * 65.0


def test_errors():
    with pytest.raises(ScalingError, match=r"expected \(n_frames, 2, 3\)"):
        scale_default_model(np.zeros((5, 3, 3)), ["a", "b"], SUBJECT)
    with pytest.raises(ScalingError, match="no marker pair"):
        scale_default_model(np.zeros((5, 2, 3)), ["a", "b"], SUBJECT)
    with pytest.raises(ModelBuildError, match="scale factor humerus = 3"):
        SegmentScales(humerus=3)
