"""The one C3D reader: units, gaps, analogs; the writer's files read back."""

import ezc3d
import numpy as np
import pytest

from biomech_pipeline.c3d import C3dError, read_c3d_file, write_c3d_file

POINTS_M = np.array(
    [[[0.1, 0.2, 0.3], [1.0, -0.5, 0.25]], [[0.11, 0.21, 0.31], [np.nan, np.nan, np.nan]]]
)


def c3d_in(unit: str, path) -> None:
    """POINTS_M written by ezc3d directly, in `unit` (its spelling kept), with analogs."""
    factor = {"mm": 1000.0, "cm": 100.0, "m": 1.0}[unit.strip().lower()] if unit != "in" else 1.0
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = ("a", "b")
    c3d["parameters"]["POINT"]["UNITS"]["value"] = [unit]
    data = np.ones((4, 2, 2))
    data[:3] = np.nan_to_num(np.transpose(POINTS_M, (2, 1, 0)) * factor, nan=0.0)
    c3d["data"]["points"] = data
    c3d["parameters"]["ANALOG"]["RATE"]["value"] = [1000.0]
    c3d["parameters"]["ANALOG"]["LABELS"]["value"] = ("emg1", "emg2")
    c3d["data"]["analogs"] = np.arange(40.0).reshape(1, 2, 20)
    c3d.write(str(path))


@pytest.mark.parametrize("unit", ["mm", "cm", "m", "MM", " mm "])
def test_points_in_metres_whatever_the_unit_and_gaps_nan(tmp_path, unit):
    c3d_in(unit, tmp_path / "t.c3d")
    data = read_c3d_file(tmp_path / "t.c3d")
    assert data.labels == ["a", "b"] and data.rate_hz == 100.0
    np.testing.assert_allclose(data.points_m, POINTS_M, atol=1e-6)  # the gap (zeros): NaN
    assert data.analog_labels == ["emg1", "emg2"] and data.analog_rate_hz == 1000.0
    np.testing.assert_array_equal(data.analogs, np.arange(40.0).reshape(2, 20))


def test_an_unknown_unit_or_an_unreadable_file_is_an_error(tmp_path):
    c3d_in("in", tmp_path / "inches.c3d")
    with pytest.raises(C3dError, match="POINT:UNITS is 'in'"):
        read_c3d_file(tmp_path / "inches.c3d")
    (tmp_path / "bad.c3d").write_bytes(b"not a c3d")
    with pytest.raises(C3dError, match="cannot read"):
        read_c3d_file(tmp_path / "bad.c3d")


def test_the_writers_files_read_back(tmp_path):
    write_c3d_file(
        tmp_path / "w.c3d", ["a", "b"], POINTS_M, 100.0, ("x",), np.linspace(0, 1, 10)[None], 500.0
    )
    data = read_c3d_file(tmp_path / "w.c3d")
    np.testing.assert_allclose(data.points_m, POINTS_M, atol=1e-6)
    assert data.analog_labels == ["x"] and data.analog_rate_hz == 500.0
    np.testing.assert_allclose(data.analogs, np.linspace(0, 1, 10)[None], atol=1e-6)
