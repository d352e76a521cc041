"""Reading measurement files: the columnar CSV reader, its one-line errors, unmeasured outputs, netCDF.

Every error is a :class:`mechcal.UserError` with one line that names the file
and, for a CSV row, its line; random bytes and random edits of a good file
raise nothing else.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import mechcal
from mechcal.io.measurements import read_measurements, write_measurements_csv

HEADER = "pose,s12,s15,xV,yV"
ROWS = ["0,900.5,700.25,-10.5,20.125", "1,901.5,701.25,-11.5,21.125", "2,902.5,702.25,-12.5,22.125"]
GOOD = "# units: length=mm, angle=rad\n" + HEADER + "\n" + "\n".join(ROWS) + "\n"
S_GOOD = [[900.5, 700.25], [901.5, 701.25], [902.5, 702.25]]
V_GOOD = [[-10.5, 20.125], [-11.5, 21.125], [-12.5, 22.125]]


def write(tmp_path, text, name="m.csv"):
    path = tmp_path / name
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


def read_error(path, mech, **kw) -> str:
    with pytest.raises(mechcal.UserError) as info:
        read_measurements(path, mech, **kw)
    msg = str(info.value)
    assert "\n" not in msg and "\r" not in msg, msg
    assert str(path) in msg, msg
    return msg


def assert_needles(msg, *needles):
    for needle in needles:
        assert needle in msg, f"{needle!r} not in {msg!r}"


# --------------------------------------------------------------------------- good files
def test_plain_file(tmp_path, trijoint):
    path = write(tmp_path, GOOD)
    data = read_measurements(path, trijoint)
    np.testing.assert_array_equal(data.S, S_GOOD)
    np.testing.assert_array_equal(data.V, V_GOOD)
    np.testing.assert_array_equal(data.pose, [0, 1, 2])
    assert data.pose.dtype == np.int64 and data.unmeasured == () and data.line is None
    assert (data.length_unit, data.angle_unit, data.source) == ("mm", "rad", str(path))
    import hashlib
    assert data.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()


def test_comments_blank_lines_bom_quotes_spaces_crlf(tmp_path, trijoint):
    text = ("\ufeff# a comment\n\n   \n"
            " yV , xV,s15 ,  s12,pose \r\n"
            "# a comment in the body\r\n"
            '  20.125,"-10.5", 700.25 ,900.5, 0\r\n'
            "\r\n  \t \r\n"
            "   # units: length=mm\r\n"
            '21.125,-11.5,"701.25",901.5,1\r\n'
            "22.125,\t-12.5,702.25,902.5,2")
    data = read_measurements(write(tmp_path, text), trijoint, {"angle": "rad"})
    np.testing.assert_array_equal(data.S, S_GOOD)
    np.testing.assert_array_equal(data.V, V_GOOD)
    np.testing.assert_array_equal(data.pose, [0, 1, 2])


def test_lone_carriage_returns_and_no_final_newline(tmp_path, trijoint):
    data = read_measurements(write(tmp_path, GOOD.replace("\n", "\r").rstrip("\r")), trijoint)
    np.testing.assert_array_equal(data.V, V_GOOD)


def test_line_labels_and_other_units(tmp_path, trijoint):
    text = ("# units: length=m\npose,s12,s15,xV,yV,line\n"
            '7,0.9,0.7,0.01,0.02, h0 \n8,0.9,0.7,0.01,0.02,"v, 1"\n9,0.9,0.7,0.01,0.02,"say ""x"""\n')
    data = read_measurements(write(tmp_path, text), trijoint)
    assert list(data.line) == ["h0", "v, 1", 'say "x"']
    np.testing.assert_allclose(data.S[0], [900.0, 700.0])
    np.testing.assert_array_equal(data.pose, [7, 8, 9])
    text = text.replace("\n7,", "\n0x7,")
    assert_needles(read_error(write(tmp_path, text), trijoint), "line 3:", "'0x7' is not an integer label")


def test_round_trip_many_blocks_with_comments(tmp_path, trijoint):
    """60 000 rows (several pyarrow blocks), comments between them: values and line numbers exact."""
    rng = np.random.default_rng(1)
    n = 60_000
    S, V = rng.uniform(100, 1600, (n, 2)), rng.uniform(-500, 500, (n, 2))
    lines = ["# units: length=mm, angle=rad", HEADER]
    for i in range(n):
        if i % 9000 == 5:
            lines.append("# checkpoint")
        lines.append(",".join([str(i)] + [repr(float(x)) for x in (*S[i], *V[i])]))
    path = write(tmp_path, "\n".join(lines) + "\n")
    data = read_measurements(path, trijoint)
    np.testing.assert_array_equal(data.S, S)
    np.testing.assert_array_equal(data.V, V)
    k = next(i for i in range(len(lines) - 1, 0, -1) if lines[i].startswith("59990,"))
    lines[k] = lines[k].replace("59990,", "59990,abc", 1)
    msg = read_error(write(tmp_path, "\n".join(lines) + "\n"), trijoint)
    assert_needles(msg, f"line {k + 1}:", "column 's12'", "is not a number")


def test_simulated_data_round_trip(tmp_path, trijoint, plate):
    sim = mechcal.simulate(trijoint, plate, noise=0.002, machine_seed=3, seed=4)
    path = tmp_path / "sim.csv"
    write_measurements_csv(path, trijoint, sim.data, "two\ncomment lines")
    data = read_measurements(path, trijoint)
    np.testing.assert_array_equal(data.S, sim.data.S)
    np.testing.assert_array_equal(data.V, sim.data.V)


def test_long_lines_are_handled(tmp_path, trijoint):
    """A label longer than the csv module's field limit, a comment of 3 MB: read."""
    label = "h" * 200_000
    text = GOOD.replace(HEADER, HEADER + ",line").replace("\n0,", "\n# " + "c" * 3_000_000 + "\n0,")
    text = "\n".join(line + (f",{label}" if line[:1].isdigit() else "") for line in text.split("\n"))
    data = read_measurements(write(tmp_path, text), trijoint)
    assert data.line[0] == label and data.n == 3
    bad = GOOD.replace("0,900.5,", "0," + "9" * 150_000 + "x,")
    assert_needles(read_error(write(tmp_path, bad), trijoint), "line 3:", "column 's12'", "is not a number")
    huge = GOOD.replace("0,900.5,", "0," + "1" * 4_000_000 + ",")
    assert_needles(read_error(write(tmp_path, huge), trijoint), "line 3:", "column 's12'")


def test_reading_imports_pyarrow_lazily():
    code = "import sys, mechcal.io.measurements; print('pyarrow' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# --------------------------------------------------------------------------- header errors
def test_unknown_column_did_you_mean_names_header_line(tmp_path, trijoint):
    msg = read_error(write(tmp_path, GOOD.replace(HEADER, "pose,s12,s15,XV,yV")), trijoint)
    assert_needles(msg, "m.csv: line 2:", "unknown column 'XV'", "did you mean 'xV'",
                   "expected s12, s15, xV, yV")


def test_column_twice(tmp_path, trijoint):
    msg = read_error(write(tmp_path, "\n\n" + GOOD.replace(HEADER, HEADER + ",xV")), trijoint)
    assert_needles(msg, "line 4:", "column 'xV' appears twice")


def test_missing_columns_listed(tmp_path, trijoint):
    msg = read_error(write(tmp_path, "# units: length=mm\ns12,xV\n1,2\n"), trijoint)
    assert_needles(msg, "missing column(s) 's15', 'yV'")


@pytest.mark.parametrize("text, needle", [
    ("", "no header row and no data"),
    ("# only\n\n  # comments\n", "no header row and no data"),
    ("# units: length=mm\n" + HEADER + "\n", "no data rows after the header"),
    ("# units: length=mm\n" + HEADER, "no data rows after the header"),
    ("# units: length=mm\n" + HEADER + "\n# c\n\n   \n", "no data rows after the header"),
])
def test_no_rows(tmp_path, trijoint, text, needle):
    assert_needles(read_error(write(tmp_path, text), trijoint), needle)


# --------------------------------------------------------------------------- cell errors
def edited(row: int, cells: str):
    """GOOD with data row ``row`` replaced (it is on line ``row + 3``)."""
    rows = list(ROWS)
    rows[row] = cells
    return "# units: length=mm, angle=rad\n" + HEADER + "\n" + "\n".join(rows) + "\n"


@pytest.mark.parametrize("row, cells, needles", [
    (1, "1,901.5,701.25,-11.5", ["line 4:", "4 cells, but the header has 5"]),
    (2, "2,902.5,702.25,-12.5,22.1,7", ["line 5:", "6 cells, but the header has 5"]),
    (0, "0,abc,700.25,-10.5,20.125", ["line 3:", "column 's12': 'abc' is not a number"]),
    (1, "1,901.5,701.25,1_0,21.125", ["line 4:", "column 'xV': '1_0' is not a number"]),
    (2, "2,902.5,702.25,-12.5,nan", ["line 5:", "column 'yV': 'nan' is not a finite number"]),
    (1, "1,901.5,inf,-11.5,21.125", ["line 4:", "column 's15': 'inf' is not a finite number"]),
    (0, "0,900.5,700.25,-Infinity,20.125", ["line 3:", "column 'xV': '-Infinity' is not a finite number"]),
    (0, "0,1e500,700.25,-10.5,20.125", ["line 3:", "column 's12': '1e500' is not a finite number"]),
    (2, "2,902.5,702.25,,22.125",
     ["line 5:", "empty cell in column 'xV'", "column 'xV': '' is not a number"]),
    (2, "2,902.5,702.25,  ,22.125", ["line 5:", "empty cell in column 'xV'"]),
    (1, '1,901.5,701.25,"",21.125', ["line 4:", "empty cell in column 'xV'"]),
    (1, '1,"901.5,701.25,-11.5,21.125', ["line 4:", "quoted cell is not closed"]),
    (0, "1e20,900.5,700.25,-10.5,20.125", ["line 3:", "column 'pose': '1e20' is not an integer label"]),
    (0, "1.5,900.5,700.25,-10.5,20.125", ["line 3:", "column 'pose': '1.5' is not an integer label"]),
    (0, "12.0,900.5,700.25,-10.5,20.125", ["line 3:", "column 'pose': '12.0' is not an integer label"]),
    (1, "abc,901.5,701.25,-11.5,21.125", ["line 4:", "column 'pose': 'abc' is not an integer label"]),
    (1, "0x7fff,901.5,701.25,-11.5,21.125", ["line 4:", "column 'pose': '0x7fff' is not an integer label"]),
    (1, "+1,901.5,701.25,-11.5,21.125", ["line 4:", "column 'pose': '+1' is not an integer label"]),
    (2, "2,902.5,702.25,-12.5,0x10", ["line 5:", "column 'yV': '0x10' is not a number"]),
    (1, ",901.5,701.25,-11.5,21.125", ["line 4:", "empty cell in column 'pose'"]),
    (2, "9999999999999999999999,902.5,702.25,-12.5,22.125",
     ["line 5:", "column 'pose': '9999999999999999999999' is out of range"]),
    (2, "9223372036854775808,902.5,702.25,-12.5,22.125",
     ["line 5:", "'9223372036854775808' is out of range"]),
])
def test_bad_cell_names_line_and_column(tmp_path, trijoint, row, cells, needles):
    assert_needles(read_error(write(tmp_path, edited(row, cells)), trijoint), "m.csv: ", *needles)


def test_first_bad_line_is_named(tmp_path, trijoint):
    text = edited(1, "1,901.5,701.25,-11.5,nan").replace(ROWS[2], "2,x,702.25,-12.5,22.125")
    assert_needles(read_error(write(tmp_path, text), trijoint), "line 4:", "'nan' is not a finite number")


def test_int64_pose_extremes_and_duplicates(tmp_path, trijoint):
    text = edited(0, "-9223372036854775808,900.5,700.25,-10.5,20.125").replace(
        ROWS[2], "9223372036854775807,902.5,702.25,-12.5,22.125")
    np.testing.assert_array_equal(read_measurements(write(tmp_path, text), trijoint).pose,
                                  [-2 ** 63, 1, 2 ** 63 - 1])
    dup = "# units: length=mm\n" + HEADER + "\n" + "\n".join([ROWS[0], ROWS[1], "# c", "0" + ROWS[2][1:]])
    assert_needles(read_error(write(tmp_path, dup), trijoint), "line 6:",
                   "pose label 0 appears more than once (first on line 3)")


def test_not_utf8_names_the_line(tmp_path, trijoint):
    raw = GOOD.encode().replace(b"-11.5", b"-11\xff5")
    assert_needles(read_error(write(tmp_path, raw), trijoint), "line 4:", "not a UTF-8 text file")


def test_long_bad_value_is_shortened(tmp_path, trijoint):
    msg = read_error(write(tmp_path, edited(0, "0,900.5,700.25,-10.5," + "z" * 5000)), trijoint)
    assert "is not a number" in msg and len(msg) < 300


# --------------------------------------------------------------------------- units comments
def test_units_comments_that_disagree_name_the_second(tmp_path, trijoint):
    text = GOOD.replace(ROWS[1], ROWS[1] + "\n  # units: length=m")
    msg = read_error(write(tmp_path, text), trijoint)
    assert_needles(msg, "line 5:", "length=m disagrees with length=mm on line 1")
    same = "# units: length=mm\n# units: angle=rad, length=mm\n" + GOOD
    assert read_measurements(write(tmp_path, same), trijoint).length_unit == "mm"
    body = GOOD.replace("# units: length=mm, angle=rad\n", "")
    body = body.replace(ROWS[2], "# units: length=um\n" + ROWS[2])
    data = read_measurements(write(tmp_path, body), trijoint)
    np.testing.assert_allclose(data.S[0], [0.9005, 0.70025])


def test_bad_units_comment(tmp_path, trijoint):
    msg = read_error(write(tmp_path, "\n# units: length=inch\n" + HEADER + "\n" + ROWS[0]), trijoint)
    assert_needles(msg, "line 2:", "'inch' is not a length unit")


# --------------------------------------------------------------------------- the file itself
def test_missing_directory_fifo(tmp_path, trijoint):
    assert_needles(read_error(tmp_path / "none.csv", trijoint), "file not found")
    (tmp_path / "dir.csv").mkdir()
    assert_needles(read_error(tmp_path / "dir.csv", trijoint), "cannot read", "directory")
    os.mkfifo(tmp_path / "fifo.csv")
    assert_needles(read_error(tmp_path / "fifo.csv", trijoint), "cannot read", "not a regular file")
    os.mkfifo(tmp_path / "fifo.nc")
    assert_needles(read_error(tmp_path / "fifo.nc", trijoint), "cannot read")


def test_permission_denied(tmp_path, trijoint, monkeypatch):
    path = write(tmp_path, GOOD)
    real_open = os.open

    def refusing_open(file, *args, **kw):      # every user file is opened by mechcal.io.userfiles
        if str(file) == str(path):
            raise PermissionError(13, "Permission denied", str(file))
        return real_open(file, *args, **kw)

    monkeypatch.setattr("os.open", refusing_open)
    assert_needles(read_error(path, trijoint), "cannot read the file (Permission denied)")


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root reads anything")
def test_permission_denied_for_real(tmp_path, trijoint):
    path = write(tmp_path, GOOD)
    path.chmod(0)
    assert_needles(read_error(path, trijoint), "cannot read")


# --------------------------------------------------------------------------- unmeasured outputs
NO_YV = "# units: length=mm\npose,s12,s15,xV\n0,900.5,700.25,-10.5\n1,901.5,701.25,-11.5\n"


def test_unmeasured_outputs(tmp_path, trijoint):
    path = write(tmp_path, NO_YV)
    assert_needles(read_error(path, trijoint), "missing column(s) 'yV'")
    for spec in ("outputs", ["yV"], ("yV",)):
        data = read_measurements(path, trijoint, unmeasured=spec)
        assert data.unmeasured == ("yV",)
        np.testing.assert_array_equal(data.V[:, 0], [-10.5, -11.5])
        assert np.isnan(data.V[:, 1]).all() and data.V.shape == (2, 2)
    both = read_measurements(write(tmp_path, "# units: length=mm\ns15,s12\n1,2\n", "inputs.csv"), trijoint,
                             unmeasured=["yV", "xV"])
    assert both.unmeasured == ("xV", "yV") and np.isnan(both.V).all()
    full = read_measurements(write(tmp_path, GOOD, "all.csv"), trijoint, unmeasured="outputs")
    assert full.unmeasured == ()


def test_unmeasured_errors(tmp_path, trijoint):
    good = write(tmp_path, GOOD)
    msg = read_error(good, trijoint, unmeasured=["yV"])
    assert_needles(msg, "line 2:", "column 'yV' is declared unmeasured but the file has it")
    for spec, needle in [(["s12"], "'s12' is an input: inputs are always measured"),
                         (["yv"], "unknown output 'yv' (did you mean 'yV'?)"),
                         ("xV", "expected None, 'outputs' or a list of output names"),
                         (3, "expected None, 'outputs' or a list")]:
        with pytest.raises(mechcal.UserError, match="unmeasured") as info:
            read_measurements(good, trijoint, unmeasured=spec)
        assert needle in str(info.value)
    lacking_input = write(tmp_path, "# units: length=mm\ns12,xV\n1,2\n", "s.csv")
    assert_needles(read_error(lacking_input, trijoint, unmeasured="outputs"), "missing column(s) 's15'")


@pytest.mark.parametrize("spec", [None, "outputs"])
def test_partly_empty_output_is_an_error(tmp_path, trijoint, spec):
    text = NO_YV.replace("pose,s12,s15,xV", "pose,s12,s15,xV,yV").replace("-10.5\n", "-10.5,3\n")
    text = text.replace("-11.5\n", "-11.5,\n")
    assert_needles(read_error(write(tmp_path, text), trijoint, unmeasured=spec),
                   "line 4:", "empty cell in column 'yV'")


# --------------------------------------------------------------------------- netCDF
def netcdf(tmp_path, name="m.nc", pose=None, **override):
    import xarray as xr

    cols = dict(zip(("s12", "s15", "xV", "yV"), np.hstack([S_GOOD, V_GOOD]).T))
    cols.update(override)
    ds = xr.Dataset({k: ("pose", v, {"units": "mm"}) for k, v in cols.items() if v is not None},
                    coords=None if pose is None else {"pose": pose})
    ds.to_netcdf(tmp_path / name, engine="h5netcdf")
    return tmp_path / name


def test_netcdf_good_and_unmeasured(tmp_path, trijoint):
    data = read_measurements(netcdf(tmp_path, pose=np.array([5.0, 6.0, 7.0])), trijoint)
    np.testing.assert_array_equal(data.pose, [5, 6, 7])
    np.testing.assert_array_equal(data.V, V_GOOD)
    data = read_measurements(netcdf(tmp_path, "u.nc", yV=None), trijoint, unmeasured="outputs")
    assert data.unmeasured == ("yV",) and np.isnan(data.V[:, 1]).all()
    with pytest.raises(mechcal.UserError, match="variable 'xV' is declared unmeasured"):
        read_measurements(netcdf(tmp_path, "v.nc"), trijoint, unmeasured=["xV"])


@pytest.mark.parametrize("kw, needles", [
    ({"xV": np.array(["a", "b", "c"])}, ["variable 'xV'", "not numbers"]),
    ({"pose": np.array([0.0, 1.5, 2.0])}, ["variable 'pose'", "1.5", "not an integer"]),
    ({"pose": np.array([0.0, 1e20, 2.0])}, ["variable 'pose'", "not an integer"]),
    ({"pose": np.array([0, 2 ** 64 - 1, 2], dtype=np.uint64)}, ["variable 'pose'", "out of range"]),
    ({"pose": np.array(["a", "b", "c"])}, ["variable 'pose'", "must be integers"]),
    ({"pose": np.array([3, 4, 3])}, ["pose label 3 appears more than once"]),
])
def test_netcdf_bad_variables(tmp_path, trijoint, kw, needles):
    assert_needles(read_error(netcdf(tmp_path, **kw), trijoint), *needles)


def test_netcdf_garbage_is_a_user_error(tmp_path, trijoint):
    msg = read_error(write(tmp_path, b"\x89HDF\r\n\x1a\n" + bytes(range(256)) * 4, "bad.nc"), trijoint)
    assert "cannot read as netCDF" in msg


# --------------------------------------------------------------------------- properties
FUZZ = settings(derandomize=True, max_examples=200, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def only_user_errors(path, mech):
    try:
        data = read_measurements(path, mech, unmeasured="outputs")
    except mechcal.UserError as exc:
        msg = str(exc)
        assert "\n" not in msg and "\r" not in msg and msg.startswith(str(path)), msg
        assert "cannot read the rows" not in msg, msg     # every row error names its line
        return msg
    assert data.S.shape == (data.n, 2) and data.V.shape == (data.n, 2) and data.pose.shape == (data.n,)
    assert np.isfinite(data.S).all() and len(np.unique(data.pose)) == data.n
    return None


@FUZZ
@given(st.binary(max_size=400))
def test_random_bytes_raise_only_user_errors(tmp_path, trijoint, raw):
    only_user_errors(write(tmp_path, raw), trijoint)


PIECES = ["", ",", '"', '""', "#", " ", "\t", "\n", "\r", "\r\n", "nan", "-inf", "1e400", "1.5", "-", "abc",
          "9999999999999999999999", "1e20", "0", "0x1f", "\x00", "é", "\ufeff", "# units: length=m", "xV"]


@FUZZ
@given(st.lists(st.tuples(st.integers(0, len(GOOD)), st.integers(0, 6), st.sampled_from(PIECES)),
                min_size=1, max_size=4))
def test_random_edits_of_a_good_file_raise_only_user_errors(tmp_path, trijoint, edits):
    text = GOOD + "\n".join(f"{i},90{i}.5,70{i}.25,-1{i}.5,2{i}.125" for i in range(3, 12)) + "\n"
    for at, cut, piece in edits:
        at = min(at, len(text))
        text = text[:at] + piece + text[at + cut:]
    only_user_errors(write(tmp_path, text), trijoint)


@FUZZ
@given(st.text(alphabet="0123456789.eE+-naifINFty() _x", max_size=12))
def test_number_grammar_matches_pyarrow(tmp_path, trijoint, cell):
    """A cell is 'not a number' exactly when pyarrow cannot parse it."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    assume(cell.strip(" \t"))
    try:
        pacsv.read_csv(pa.BufferReader(f"a\n{cell}\n".encode()),
                       convert_options=pacsv.ConvertOptions(column_types={"a": pa.float64()}, null_values=[]))
        arrow_ok = True
    except pa.ArrowInvalid:
        arrow_ok = False
    from mechcal.io.csvfile import FLOAT, cell_problem

    problem = cell_problem("a", FLOAT, cell) or ""
    assert arrow_ok == ("is not a number" not in problem and "empty cell" not in problem), (cell, problem)
