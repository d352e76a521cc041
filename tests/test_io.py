"""Reading measurements: units, netCDF, CSV layout; writing results atomically."""

from __future__ import annotations

import numpy as np
import pytest

import mechcal
from mechcal.io.measurements import write_measurements_csv


@pytest.fixture(scope="module")
def simulated(trijoint, plate):
    return mechcal.simulate(trijoint, plate, noise=0.002, machine_seed=3, seed=4)


def test_csv_round_trip(tmp_path, trijoint, simulated):
    path = tmp_path / "cal.csv"
    write_measurements_csv(path, trijoint, simulated.data, "a comment")
    data = mechcal.read_measurements(path, trijoint)
    np.testing.assert_array_equal(data.S, simulated.data.S)
    np.testing.assert_array_equal(data.V, simulated.data.V)
    assert (data.length_unit, data.angle_unit) == ("mm", "rad")
    assert len(data.sha256) == 64


def test_units_in_metres_give_the_same_calibration(tmp_path, trijoint, simulated):
    """The same data written in m: converted on reading; residuals come back in m."""
    d = simulated.data
    lines = ["# units: length=m, angle=rad", "pose,xV,yV,s12,s15"]
    for j in range(d.n):
        lines.append(f"{j},{float(d.V[j, 0]) / 1000!r},{float(d.V[j, 1]) / 1000!r},"
                     f"{float(d.S[j, 0]) / 1000!r},{float(d.S[j, 1]) / 1000!r}")
    path = tmp_path / "metres.csv"
    path.write_text("\n".join(lines) + "\n")
    in_m = mechcal.read_measurements(path, trijoint)
    np.testing.assert_allclose(in_m.S, d.S, rtol=1e-15)
    r_mm = mechcal.calibrate(trijoint, d)
    r_m = mechcal.calibrate(trijoint, in_m)
    np.testing.assert_allclose(r_m.d, r_mm.d, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(r_m.residual * 1000, r_mm.residual, rtol=1e-6, atol=1e-9)
    assert r_m.length_unit == "m"


def test_units_from_the_pipeline_when_the_file_has_none(tmp_path, trijoint):
    path = tmp_path / "plain.csv"
    path.write_text("s12,s15,xV,yV\n900,700,0.1,0.2\n")
    with pytest.raises(mechcal.UserError, match="unit not declared"):
        mechcal.read_measurements(path, trijoint)
    data = mechcal.read_measurements(path, trijoint, {"length": "m"})
    np.testing.assert_allclose(data.S, [[900e3, 700e3]])


def test_conflicting_units_are_an_error(tmp_path, trijoint):
    path = tmp_path / "mm.csv"
    path.write_text("# units: length=mm\ns12,s15,xV,yV\n900,700,0.1,0.2\n")
    with pytest.raises(mechcal.UserError, match="declares length unit 'mm'"):
        mechcal.read_measurements(path, trijoint, {"length": "m"})


def test_netcdf_measurements(tmp_path, trijoint, simulated):
    import xarray as xr

    d = simulated.data
    ds = xr.Dataset(
        {name: ("pose", col, {"units": "mm"}) for name, col in
         zip(("s12", "s15", "xV", "yV"), np.hstack([d.S, d.V]).T)},
        coords={"pose": np.arange(100, 100 + d.n)})
    path = tmp_path / "cal.nc"
    ds.to_netcdf(path, engine="h5netcdf")
    data = mechcal.read_measurements(path, trijoint)
    np.testing.assert_array_equal(data.S, d.S)
    np.testing.assert_array_equal(data.pose, np.arange(100, 100 + d.n))
    r = mechcal.calibrate(trijoint, data)
    assert list(r.dataset.pose.values[:2]) == [100, 101]


def test_netcdf_without_units_needs_them(tmp_path, trijoint, simulated):
    import xarray as xr

    d = simulated.data
    ds = xr.Dataset({n: ("pose", c) for n, c in zip(("s12", "s15", "xV", "yV"), np.hstack([d.S, d.V]).T)})
    path = tmp_path / "bare.nc"
    ds.to_netcdf(path, engine="h5netcdf")
    with pytest.raises(mechcal.UserError, match="unit not declared"):
        mechcal.read_measurements(path, trijoint)


def test_results_written_atomically_and_readable(tmp_path, trijoint, simulated):
    import xarray as xr

    from mechcal.io.results import write_results

    r = mechcal.calibrate(trijoint, simulated.data)
    files = write_results(r, tmp_path / "out")
    assert [f.name for f in files] == ["results.nc", "parameters.csv"]
    assert not list((tmp_path / "out").glob(".*tmp"))       # no temporary left behind
    with xr.open_dataset(files[0]) as ds:
        np.testing.assert_array_equal(ds["d"].values, r.d)
        assert ds.attrs["mechanism"] == "trijoint_900h"
