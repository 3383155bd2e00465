"""The ECU map helpers: crank grid, sampling, CSV, and the DCM KENNFELD writer (read back with
the dcmreader library)."""

from __future__ import annotations

import numpy as np
import pytest

from camless.io import ecu
from camless.simulation.current import CurrentTable


def test_crank_grid_covers_the_fastest_speed_in_whole_degrees():
    g = ecu.crank_grid(248.0, 2e-3, 2e-3, [1000.0, 7000.0])
    assert g[0] == -84.0 and g[-1] == 332.0 and len(g) == 417
    assert np.all(np.diff(g) == 1.0)
    g2 = ecu.crank_grid(248.0, 2e-3, 2e-3, [3100.0], step_deg=0.5)
    assert g2[0] == -37.5 and g2[-1] == 285.5


def test_sampling_holds_the_table_ends():
    t = CurrentTable(np.array([-1e-3, 0.0, 1e-3]), np.array([-0.003, 0.03, -0.003]))
    crank = np.array([-30.0, -18.0, 0.0, 9.0, 18.0, 40.0])  # at 3000 rpm, 1 ms = 18 deg
    np.testing.assert_allclose(
        ecu.sample_table(t, 3000.0, crank), [-0.003, -0.003, 0.03, 0.0135, -0.003, -0.003]
    )
    m = ecu.current_map({3000.0: t, 1500.0: t}, crank)
    assert m.shape == (6, 2)
    np.testing.assert_allclose(m[:, 1], ecu.sample_table(t, 3000.0, crank))  # ascending speed


def test_map_csv_round_trip(tmp_path):
    crank = np.arange(-3.0, 5.0)
    vals = np.random.default_rng(1).normal(size=(8, 3)) * 0.01
    p = tmp_path / "m.csv"
    p.write_text(ecu.map_csv(crank, [1000.0, 1500.0, 2000.0], vals))
    c, r, v = ecu.read_map_csv(p)
    assert r == [1000.0, 1500.0, 2000.0] and np.array_equal(c, crank)
    np.testing.assert_allclose(v, vals, rtol=1e-9)


def test_dcm_text_has_the_format_2_kennfeld_layout():
    txt = ecu.dcm_kennfeld(
        "my map",
        [1, 2, 3, 4, 5, 6, 7],
        [-1.5, 0.0],
        np.arange(14.0).reshape(2, 7),
        "rpm",
        "deg",
        "A",
        description="d",
        comment=["hello"],
    )
    lines = txt.splitlines()
    assert lines[0] == "* hello"
    assert "KONSERVIERUNG_FORMAT 2.0" in lines
    assert "KENNFELD my_map 7 2" in lines
    assert sum(ln.strip().startswith("ST/X") for ln in lines) == 2  # 6 values a line
    assert sum(ln.strip().startswith("ST/Y") for ln in lines) == 2
    assert sum(ln.strip().startswith("WERT") for ln in lines) == 4
    assert lines[-1] == "END"
    with pytest.raises(ValueError):
        ecu.dcm_kennfeld("x", [2, 1], [0], np.zeros((1, 2)), "", "", "")
    with pytest.raises(ValueError):
        ecu.dcm_kennfeld("x", [1, 2], [0], np.zeros((2, 2)), "", "", "")


def test_dcm_reads_back_with_dcmreader(tmp_path):
    dcm_reader = pytest.importorskip("dcmReader.dcm_reader")
    rpms = [1000.0, 1500.0, 2000.0, 2500.0, 3000.0, 3500.0, 4000.0, 4500.0]
    crank = np.arange(-10.0, 20.0)
    vals = np.random.default_rng(7).uniform(-0.03, 0.03, size=(len(crank), len(rpms)))
    vals[0, 0] = 0.0
    vals[1, 1] = -0.003
    p = tmp_path / "map.dcm"
    p.write_text(ecu.map_dcm("intake test", crank, rpms, vals, 6e6, comment=["c"]))
    rd = dcm_reader.DcmReader()
    rd.read(str(p))
    (kf,) = rd.get_characteristic_maps()
    assert kf.name == "camless_intake_test_i_coil"
    assert (kf.x_dimension, kf.y_dimension) == (8, 30)
    assert kf.unit_values == "A" and "6 MPa" in kf.description
    got = np.array([[kf.values[th][n] for n in rpms] for th in crank])
    np.testing.assert_allclose(got, vals, rtol=1e-9, atol=1e-15)
