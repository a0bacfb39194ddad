"""Session mappings: names checked against the model, reordering, clear errors."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from biomech_pipeline.mapping import MappingError, SessionMapping
from biomech_pipeline.model_builder import ModelOptions, build_biomod
from biomech_pipeline.model_data import RGBD_MARKERS

CONFIG = Path(__file__).resolve().parents[1] / "config" / "default_mapping.yaml"


def base_content():
    return yaml.safe_load(CONFIG.read_text(encoding="utf-8"))


def write(tmp_path, content):
    path = tmp_path / "mapping.yaml"
    path.write_text(yaml.safe_dump(content), encoding="utf-8")
    return path


def test_shipped_mapping_loads_and_equals_the_default():
    shipped = SessionMapping.load(CONFIG)
    default = SessionMapping.default()
    assert shipped.markers == default.markers
    assert shipped.emg == default.emg
    assert shipped.model.names == default.model.names
    assert shipped.hand.segment == "radius"


def test_markers_are_reordered_into_model_order(tmp_path):
    content = base_content()
    content["markers"] = {f"LAB_{k}": v for k, v in content["markers"].items()}
    mapping = SessionMapping.load(write(tmp_path, content))
    session_names = [f"LAB_{m.name}" for m in reversed(RGBD_MARKERS)] + ["EXTRA"]
    positions = np.arange(len(session_names) * 3, dtype=float).reshape(-1, 3)
    ordered = mapping.model_markers(positions, mapping.marker_index(session_names))
    for i, name in enumerate(mapping.model.names.technical_markers):
        np.testing.assert_array_equal(ordered[i], positions[session_names.index(f"LAB_{name}")])


def test_null_marker_runs_without_it(tmp_path):
    content = base_content()
    content["markers"]["M3"] = None  # declared: this session has no M3
    mapping = SessionMapping.load(write(tmp_path, content))
    index = mapping.marker_index(list(content["markers"]))
    assert index[mapping.model.names.technical_markers.index("M3")] == -1


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda c: c["markers"].update(xiph="XIPHOID"), r"markers map to \['XIPHOID'\]"),
        (lambda c: c["markers"].pop("styl_u"), r"model markers \['styl_u'\] receive no"),
        (lambda c: c["markers"].update(extra="ster"), r"several session markers map to"),
        (lambda c: c["emg"].update(biceps_long_head="BIC"), r"unknown muscles \['BIC'\]"),
        (lambda c: c.update(force_sensor={"segment": "hand"}), "segment 'hand' is not"),
        (lambda c: c.update(camera_to_lab=[[1, 0, 0]]), r"camera_to_lab has shape \(1, 3\)"),
        (lambda c: c.update(unactuated_dofs=["pelvis_RotX"]), r"\['pelvis_RotX'\] are not"),
        (lambda c: c.update(modle="default"), r"unknown mapping keys \['modle'\]"),
        (lambda c: c.update(mvc_v={"nope": 1.0}), r"mvc_v names channels \['nope'\]"),
    ],
)
def test_mapping_errors(tmp_path, edit, match):
    content = base_content()
    edit(content)
    with pytest.raises(MappingError, match=match):
        SessionMapping.load(write(tmp_path, content))


def test_user_biomod_with_non_affine_muscles_is_refused(tmp_path):
    (tmp_path / "user.bioMod").write_text(
        build_biomod(ModelOptions()).replace("type hilldegroote", "type hill"), encoding="utf-8"
    )
    content = base_content()
    content["model"] = "user.bioMod"  # relative to the mapping file
    with pytest.raises(MappingError, match="not of an affine type"):
        SessionMapping.load(write(tmp_path, content))


def test_user_biomod_is_loaded_relative_to_the_mapping(tmp_path):
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "left.bioMod").write_text(
        build_biomod(ModelOptions(side="left")), encoding="utf-8"
    )
    content = base_content()
    content["model"] = "models/left.bioMod"
    mapping = SessionMapping.load(write(tmp_path, content))
    assert mapping.model.path == tmp_path / "models" / "left.bioMod"


def test_emg_channels_must_be_in_the_session():
    mapping = SessionMapping.default()
    with pytest.raises(MappingError, match=r"EMG channels \[.*\] are not in the session"):
        mapping.emg_index(["biceps_long_head"])
    rows = mapping.emg_index(list(reversed(mapping.emg)))
    assert rows[0] == len(mapping.emg) - 1
