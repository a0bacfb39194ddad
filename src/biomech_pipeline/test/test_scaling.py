"""The default model's scaling configuration recovers known factors from a synthetic static
trial, and scales the model exactly as the model generator does with those factors."""

from dataclasses import replace

import numpy as np
import pytest

from biomech_pipeline import model_data as data
from biomech_pipeline.c3d import write_c3d_file
from biomech_pipeline.model import BiomechModel
from biomech_pipeline.model_builder import ModelBuildError, ModelOptions, SegmentScales
from biomech_pipeline.scaling import (
    ScalingConfig,
    ScalingError,
    read_model,
    scale_model,
    solve_factors,
    write_model,
)

TRUE = SegmentScales(
    thorax=1.06, thorax_depth=0.95, clavicle=1.10, scapula=1.21, humerus=0.97, forearm=1.03
)  # paper Table 1 magnitudes
SUBJECT = ModelOptions(height_m=1.72, mass_kg=65.0, muscles=False)
REFERENCE_ONLY = {m.name for m in data.REFERENCE_MARKERS} | {"hand_grip"}


def scale_default_model(markers, names, options, caliper=None):
    """Factors of the default model (default configuration) for a trial."""
    config = ScalingConfig.load()
    if caliper is not None:
        config = config.with_distance(("C7", "ster"), caliper)
    generic = BiomechModel.default(replace(options, reference_markers=True))
    return solve_factors(config, read_model(generic.path), markers, names)


def scaled_default_model(markers, names, options, tmp_path):
    """The default model scaled for a trial, written and loaded."""
    config = ScalingConfig.load()
    generic = read_model(BiomechModel.default(options).path)
    scaled = scale_model(generic, config, solve_factors(config, generic, markers, names))
    write_model(scaled, tmp_path / "scaled.bioMod")
    return BiomechModel.load(tmp_path / "scaled.bioMod")


@pytest.fixture(scope="module")
def static_trial():
    subject = BiomechModel.default(
        ModelOptions(height_m=1.72, mass_kg=65.0, scales=TRUE, muscles=False)
    )
    q = np.zeros(10)
    q[8] = 0.3  # slightly flexed elbow: pair distances do not depend on pose
    rng = np.random.default_rng(0)
    markers = subject.markers(q)[None] + rng.normal(0, 0.001, (120, len(subject.names.markers), 3))
    return subject, markers, list(subject.names.markers)


def test_all_factors_are_recovered_with_reference_markers(static_trial):
    _, markers, names = static_trial
    result = scale_default_model(markers, names, SUBJECT)
    for field, value in TRUE.__dict__.items():
        assert result.factors[field] == pytest.approx(value, rel=0.01), field


def test_rgbd_marker_set_with_caliper(static_trial):
    subject, markers, names = static_trial
    keep = [i for i, n in enumerate(names) if n not in REFERENCE_ONLY]
    q = np.zeros(10)
    q[8] = 0.3
    positions = dict(zip(names, subject.markers(q), strict=True))
    caliper = float(np.linalg.norm(positions["C7"] - positions["ster"]))
    result = scale_default_model(markers[:, keep], [names[i] for i in keep], SUBJECT, caliper)
    assert result.factors["thorax_depth"] == pytest.approx(TRUE.thorax_depth, rel=0.01)
    assert result.factors["humerus"] == pytest.approx(TRUE.humerus, rel=0.01)
    # no scapula landmark pair in the RGBD set: the clavicle's factor, flagged
    assert not result.measured["scapula"] and result.measured["clavicle"]
    assert result.factors["scapula"] == result.factors["clavicle"]
    assert result.factors["clavicle"] == pytest.approx(TRUE.clavicle, rel=0.01)


def test_a_moving_trial_in_another_frame_gives_the_same_factors():
    """Per-frame pair distances: poses that change every frame, and every marker moved by
    one rigid transform (a camera frame), scale the same as the static lab trial."""
    subject = BiomechModel.default(
        ModelOptions(height_m=1.72, mass_kg=65.0, scales=TRUE, muscles=False)
    )
    names = list(subject.names.markers)
    rng = np.random.default_rng(1)
    poses = np.zeros((80, 10))
    poses[:, 5:9] = rng.uniform(-0.6, 0.9, (80, 4))  # humerus rotations and elbow flexion
    angle = 0.7
    rotation = np.array(
        [[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]]
    )
    moving = np.array([subject.markers(q) @ rotation.T + [0.4, -1.2, 0.9] for q in poses])
    moving[::7, names.index("epic_l")] = np.nan  # occasional gaps
    result = scale_default_model(moving, names, SUBJECT)
    for field, value in TRUE.__dict__.items():  # every pair solved with the chain it spans
        assert result.factors[field] == pytest.approx(value, rel=1e-5), field


def test_scaled_model_fits_the_trial_and_keeps_segment_masses(static_trial, tmp_path):
    subject, markers, names = static_trial
    scaled = scaled_default_model(markers, names, SUBJECT, tmp_path)
    q = np.zeros(10)
    q[8] = 0.3
    ours = dict(zip(scaled.names.markers, scaled.markers(q), strict=True))  # biobuddy's order
    fit = max(np.linalg.norm(ours[n] - p) for n, p in zip(names, subject.markers(q), strict=True))
    generic = np.linalg.norm(
        BiomechModel.default(SUBJECT).markers(q) - subject.markers(q), axis=1
    ).max()
    assert fit < 0.004 < generic
    # mass: published fractions of the subject's body mass, not the body mass itself
    fractions = sum(f for f, _, _ in data.SEGMENT_INERTIA.values()) + data.THORAX_MASS_FRACTION
    expected = fractions * 65.0 + data.CLAVICLE_MASS_KG + data.SCAPULA_MASS_KG
    assert scaled.biorbd.mass() == pytest.approx(expected, rel=1e-9)
    assert scaled.biorbd.mass() < 0.3 * 65.0


def test_the_default_configuration_scales_as_the_generator_does(tmp_path):
    """The generic scaling of the generated default model with given factors is the model
    the generator builds with them: every marker and every musculotendon length at any
    pose (the generator writes muscle points to 0.1 mm); the fibre and tendon slack lengths
    follow the musculotendon length at q = 0 (written to 0.1 mm by biobuddy)."""
    options = ModelOptions(height_m=1.72, mass_kg=65.0, thorax="free")
    regenerated = BiomechModel.default(replace(options, scales=TRUE))
    generic_model = BiomechModel.default(options)
    config = ScalingConfig.load()
    generic = read_model(generic_model.path)
    subject_markers = regenerated.markers(np.zeros(16))[None]
    factors = solve_factors(config, generic, subject_markers, list(regenerated.names.markers))
    write_model(scale_model(generic, config, factors), tmp_path / "scaled.bioMod")
    scaled = BiomechModel.load(tmp_path / "scaled.bioMod")
    b, r, g = scaled.biorbd, regenerated.biorbd, generic_model.biorbd
    rng = np.random.default_rng(2)
    for q in [np.zeros(16), *rng.uniform(-0.5, 0.5, (3, 16))]:
        ours = dict(zip(scaled.names.markers, scaled.markers(q), strict=True))
        for name, position in zip(regenerated.names.markers, regenerated.markers(q), strict=True):
            np.testing.assert_allclose(ours[name], position, atol=1e-5, err_msg=name)  # 6 digits
        for model in (b, r):
            model.updateMuscles(q, True)
        assert scaled.names.muscles == regenerated.names.muscles
        for i in range(b.nbMuscles()):
            assert b.muscle(i).musculoTendonLength(b, q, False) == pytest.approx(
                r.muscle(i).musculoTendonLength(r, q, False), abs=3e-4
            )
    zero = np.zeros(16)
    g.updateMuscles(zero, True)
    b.updateMuscles(zero, True)
    for i in range(b.nbMuscles()):
        ratio = b.muscle(i).musculoTendonLength(b, zero, False) / g.muscle(i).musculoTendonLength(
            g, zero, False
        )
        generic_fibre = g.muscle(i).characteristics().optimalLength()
        assert b.muscle(i).characteristics().optimalLength() == pytest.approx(
            generic_fibre * ratio, abs=1e-4
        )


def test_errors():
    with pytest.raises(ScalingError, match=r"expected \(n_frames, 2, 3\)"):
        scale_default_model(np.zeros((5, 3, 3)), ["a", "b"], SUBJECT)
    with pytest.raises(ScalingError, match="no marker pair"):
        scale_default_model(np.zeros((5, 2, 3)), ["a", "b"], SUBJECT)
    with pytest.raises(ScalingError, match=r"mass\.total_kg needs mass\.rule volume"):
        config = ScalingConfig.from_dict(
            {
                "factors": {"t": {"pairs": [["xiph", "ster"]], "scales": {"thorax": "xyz"}}},
                "mass": {"total_kg": 30.0},
            }
        )
        generic = read_model(BiomechModel.default(SUBJECT).path)
        trial = np.array([[[0, 0, 0], [0, 0, 0.2]]] * 2)
        scale_model(generic, config, solve_factors(config, generic, trial, ["xiph", "ster"]))
    with pytest.raises(ModelBuildError, match="scale factor humerus = 3"):
        SegmentScales(humerus=3)


def test_scale_tool_writes_a_mapping_the_pipeline_loads(static_trial, tmp_path, capsys):
    """`biomech_pipeline scale` on a C3D with the redundant marker set: the written
    mapping runs on the written model.bioMod, scaling.json records the factors."""
    import json

    import yaml

    from biomech_pipeline.commands import scale
    from biomech_pipeline.mapping import SessionMapping

    _, markers, names = static_trial
    keep = [i for i, n in enumerate(names) if n != "hand_grip"]
    write_c3d_file(tmp_path / "static.c3d", [names[i] for i in keep], markers[:, keep], 120.0)
    mapping = {
        "model": "default",
        "model_options": {"height_m": 1.72, "mass_kg": 65.0, "technical_reference_markers": True},
        "markers": {names[i]: names[i] for i in keep},
    }
    (tmp_path / "mapping.yaml").write_text(yaml.safe_dump(mapping), encoding="utf-8")
    out = tmp_path / "scaled"
    code = scale.main(
        [
            str(tmp_path / "static.c3d"),
            "--mapping",
            str(tmp_path / "mapping.yaml"),
            "--out",
            str(out),
        ]
    )
    assert code == 0
    assert "scapula" in capsys.readouterr().out
    scaled = SessionMapping.load(out / "mapping.yaml")
    assert scaled.model.path == out / "model.bioMod"
    record = json.loads((out / "scaling.json").read_text(encoding="utf-8"))
    for field, value in TRUE.__dict__.items():
        assert record["scales"][field] == pytest.approx(value, rel=0.01)
    assert record["frames"] == markers.shape[0] and all(record["measured"].values())
    truth = BiomechModel.default(replace(SUBJECT, scales=TRUE, technical_reference_markers=True))
    q = np.zeros(10)
    ours = dict(zip(scaled.model.names.markers, scaled.model.markers(q), strict=True))
    for name, position in zip(truth.names.markers, truth.markers(q), strict=True):
        np.testing.assert_allclose(ours[name], position, atol=0.002)
    from_file = scaled.model

    mapping["model"] = "other.bioMod"  # a user model needs its scaling configuration
    (tmp_path / "user.yaml").write_text(yaml.safe_dump(mapping), encoding="utf-8")
    (tmp_path / "other.bioMod").write_text(
        from_file.path.read_text(encoding="utf-8"), encoding="utf-8"
    )
    assert (
        scale.main(
            [
                str(tmp_path / "static.c3d"),
                "--mapping",
                str(tmp_path / "user.yaml"),
                "--out",
                str(tmp_path / "x"),
            ]
        )
        == 2
    )
    assert "give its scaling configuration with --scaling" in capsys.readouterr().err
    missing = [str(tmp_path / "missing.c3d"), "--mapping", str(tmp_path / "mapping.yaml")]
    assert scale.main([*missing, "--out", str(tmp_path / "y")]) == 2
    assert "does not exist" in capsys.readouterr().err
