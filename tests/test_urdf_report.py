"""The report of a urdf calibration: measured outputs' errors of a pose-measured arm far from its design,
lost markers never counted as errors of zero, each marker's own 3-D distance."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _urdf_util import ARM, ARM_OPTIONS, with_values

POINTS = [[0.06, 0.0, 0.03], [-0.03, 0.05, 0.03], [-0.03, -0.05, 0.05]]
FAR = dict(base_x=1.0, base_y=-0.5, base_z=0.3, base_rz=2.6, base_ry=0.3, base_rx=-0.2)


def calibrated(mech, d_true, n, seed, noise, blank=None):
    import mechcal

    rng = np.random.default_rng(seed)
    S = mech.random_inputs(n, rng)
    sim = mechcal.simulate(mech, None, inputs=S, d_true=d_true, noise=noise, seed=seed)
    data = sim.data
    if blank is not None:
        V = data.V.copy()
        V[blank] = np.nan
        from mechcal.core.data import from_arrays

        data = from_arrays(mech, S, V)
    sigma = dict(zip(mech.output_names, noise))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return mechcal.calibrate(mech, data, free="identifiable", sigma=sigma), data


@pytest.fixture(scope="module")
def pose_far():
    import mechcal

    mech = mechcal.load_mechanism("urdf", ARM, **ARM_OPTIONS, measure="pose")
    d = with_values(mech, {**FAR, "tool_x": 0.05, "tool_z": 0.1})
    r, data = calibrated(mech, d, 30, 1, [1e-5] * 3 + [2e-5] * 3)
    return mech, r, data


def test_a_pose_measured_arm_far_from_its_design_reports_its_measured_errors(pose_far):
    """The base frame 1 m and 2.6 rad from the instrument's origin: the outputs' errors at the design
    values come from the forward kinematics (a Newton solve from the measured pose fails there), and
    the headline never calls pose data a self-calibration."""
    from mechcal.report.text import format_report

    mech, r, data = pose_far
    text = format_report(r, mechanism=mech, data=data)
    assert "self-calibration" not in text
    assert "Calibration data (30 poses), distance RMS: " in text
    U = mech.forward(r.d_nominal, data.S)[:, :3] - data.V[:, :3]
    dist = np.sqrt(np.mean(np.sum(U**2, axis=1))) * 1e3
    assert f"distance RMS: {dist:.4g} mm at the design values" in text


def test_the_residuals_headline_says_self_calibration_only_for_self_calibration(pose_far):
    """Where the outputs' errors are not known, the constraint residuals head the report, as such."""
    from mechcal.stages.calibration.report_errors import SetErrors, headline, headline_text

    mech, r, data = pose_far
    errors = [SetErrors("calibration", r.pose, r.residual, r.residual * 10)]
    text = headline_text(headline(r, errors, None))
    assert text.startswith("The constraint residuals are ") and "self-calibration" not in text


@pytest.fixture(scope="module")
def markers_lost():
    import mechcal

    mech = mechcal.load_mechanism("urdf", ARM, **ARM_OPTIONS, markers=3, marker_points=POINTS)
    rng = np.random.default_rng(5)
    d = mech.nominal + rng.uniform(-5e-4, 5e-4, mech.nominal.size)
    blank = np.zeros((30, 9), bool)
    blank[:12, 3:6] = True                    # marker 2 lost in the first 12 poses
    r, data = calibrated(mech, d, 30, 2, [1e-5] * 9, blank)
    return mech, r, data, blank


def test_lost_markers_are_no_errors_of_zero(markers_lost):
    """The fit gives a lost reading a residual of 0; the report's sets hold NaN there, and the
    RMS of the marker's channels is over the readings measured."""
    from mechcal.report.evidence import collect
    from mechcal.stages.calibration.report_errors import rms_max

    mech, r, data, blank = markers_lost
    assert (r.residual[blank] == 0).all()
    ev = collect(r, mech, data)
    e = ev.sets[0].errors
    assert np.isnan(e.after[blank]).all() and np.isfinite(e.after[~blank]).all()
    assert np.isnan(e.before[blank]).all()
    rms, _ = rms_max(e.after[:, 3])
    assert rms == pytest.approx(np.sqrt(np.mean(r.residual[12:, 3] ** 2)))


def test_each_marker_has_its_own_3d_distance(markers_lost):
    """The errors table gives each marker's 3-D distance, over the poses that measure it."""
    from mechcal.report.evidence import collect
    from mechcal.report.text import format_report
    from mechcal.stages.calibration.report_errors import distance, quantity

    mech, r, data, blank = markers_lost
    text = format_report(r, mechanism=mech, data=data)
    assert "9-D" not in text
    U = collect(r, mech, data).sets[0].errors.outputs
    for k, cols in enumerate(((0, 1, 2), (3, 4, 5), (6, 7, 8))):
        dist = distance(U, cols)
        assert np.isnan(dist).sum() == (12 if k == 1 else 0)
        rms = np.sqrt(np.nanmean(dist**2))
        names = ", ".join(f"{c}{k + 1}" for c in "xyz")
        line = next(t for t in text.splitlines() if t.strip().startswith(f"distance {names}"))
        assert quantity(rms, "m") in line, line


def test_the_parameters_are_grouped_by_joint(markers_lost):
    """The parameter table (text and HTML) comes joint by joint under the joint's name, then the base
    frame and each marker."""
    from mechcal.report.evidence import collect
    from mechcal.report.html_parts import parameter_section
    from mechcal.report.text import format_report

    mech, r, data, _ = markers_lost
    lines = format_report(r, mechanism=mech, data=data).splitlines()
    at = next(i for i, t in enumerate(lines) if t.startswith("Parameters ("))
    labels = [t.strip() for t in lines[at:] if t.strip().endswith(":") and not t.startswith("Parameters")]
    expected = [f"joint_{k} (revolute joint):" for k in range(1, 7)] + \
        ["base frame (in the instrument's frame):"] + [f"marker {k} (on tool0):" for k in (1, 2, 3)]
    assert labels[:len(expected)] == expected
    first = lines.index("  joint_2 (revolute joint):")
    assert [t.split()[0] for t in lines[first + 1:first + 8]] == \
        [f"joint_2_{c}" for c in ("x", "y", "z", "rx", "ry", "rz", "offset")]
    html = parameter_section(r, groups=collect(r, mech, data).groups)
    assert "joint_3 (revolute joint)" in html and "marker 2 (on tool0)" in html


def test_the_headline_is_the_markers_3d_distance(markers_lost):
    """The headline RMS is over each marker's 3-D distance in each pose that measures it (not the
    length of the 9-D vector of the three, which leaves out every pose with a lost marker)."""
    from mechcal.report.evidence import collect
    from mechcal.report.text import format_report
    from mechcal.stages.calibration.report_errors import distance, quantity

    mech, r, data, _ = markers_lost
    U = collect(r, mech, data).sets[0].errors.outputs
    dist = np.concatenate([distance(U, c) for c in ((0, 1, 2), (3, 4, 5), (6, 7, 8))])
    rms = np.sqrt(np.nanmean(dist**2))
    text = format_report(r, mechanism=mech, data=data)
    assert "3-D distance RMS of the 3 markers: " in text and f"{quantity(rms, 'm')} after calibration" in text


def test_the_worst_poses_are_those_of_the_farthest_marker(markers_lost):
    """Ranked by each pose's largest marker distance, poses with a lost marker included."""
    from mechcal.report.evidence import collect
    from mechcal.stages.calibration.report_errors import distance, worst_poses

    mech, r, data, _ = markers_lost
    ev = collect(r, mech, data)
    U = ev.sets[0].errors.outputs
    far = np.nanmax(np.stack([distance(U, c) for c in ((0, 1, 2), (3, 4, 5), (6, 7, 8))], axis=1), axis=1)
    rk = worst_poses(r, ev.sets[0].errors, ev.outputs)
    assert rk.by == "the largest marker's 3-D distance"
    assert list(rk.rows) == list(np.argsort(-far, kind="stable")[:5])


def test_the_truth_is_compared_as_the_machine_the_data_can_tell_apart():
    """A truth with errors in every joint, calibrated with `free: identifiable`: the held parameters'
    errors are absorbed by the free ones, so the truth is re-expressed before z is formed (before:
    RMS z in the hundreds for honest standard errors; after: about 1)."""
    import mechcal
    from mechcal.report.truth import Truth, equivalent_truth

    mech = mechcal.load_mechanism("urdf", ARM, **ARM_OPTIONS, markers=3, marker_points=POINTS)
    rng = np.random.default_rng(4)
    d_true = mech.nominal + rng.uniform(-5e-4, 5e-4, mech.nominal.size)     # every parameter moved
    result, data = calibrated(mech, d_true, 60, 3, [1e-5] * len(mech.output_names))
    free = np.asarray(result.free, bool)
    assert (~free).any()

    def rms_z(truth):
        z = (result.d[free] - truth.d_true[free]) / result.std_error[free]
        return float(np.sqrt(np.mean(z ** 2)))

    raw = Truth((), d_true)
    equivalent = equivalent_truth(result, raw, mech, data)
    assert rms_z(raw) > 20
    assert 0.5 < rms_z(equivalent) < 1.6, rms_z(equivalent)
    np.testing.assert_array_equal(equivalent.d_true[~free], result.d[~free])   # held where the fit held
    assert "re-expressed" in equivalent.equivalent
    # the equivalent machine is the true one: the same outputs at the calibration inputs
    np.testing.assert_allclose(mech.forward(equivalent.d_true, data.S), mech.forward(d_true, data.S),
                               atol=1e-12)


def test_the_truth_is_re_expressed_once_for_both_reports(tmp_path, monkeypatch):
    """The re-expression is a calibration of its own: done once (in the evidence), and the text
    report printed and the one inside the HTML page compare with the same equivalent machine."""
    import html as htmllib

    import yaml

    import mechcal
    import mechcal.report.evidence as evidence
    from mechcal.io.measurements import write_measurements_csv
    from mechcal.report.html import report_files
    from mechcal.report.text import format_report

    mech = mechcal.load_mechanism("serial_mdh")
    Q = np.random.default_rng(3).uniform(-1.2, 1.2, (60, 6))
    sim = mechcal.simulate(mech, None, inputs=Q, noise=0.005, machine_seed=4, seed=5)
    write_measurements_csv(tmp_path / "cal.csv", mech, sim.data)
    (tmp_path / "cal.truth.yaml").write_text(yaml.safe_dump({k: v for k, v in sim.truth.items()
                                                             if k in ("mechanism", "d_true")}))
    data = mechcal.read_measurements(str(tmp_path / "cal.csv"), mech)
    result = mechcal.calibrate(mech, data, free="identifiable")
    calls = []
    original = evidence.read_truth
    monkeypatch.setattr(evidence, "read_truth", lambda *a: calls.append(1) or original(*a))
    ev = evidence.collect(result, mech, {"calibration": data})
    assert ev.truth is not None and ev.truth.equivalent, "the test needs a truth to re-express"
    text = format_report(result, mechanism=mech, data={"calibration": data}, evidence=ev)
    page = report_files(result, mech, {"calibration": data}, evidence=ev)["report.html"].decode()
    assert len(calls) == 1
    table = text[text.index("Identified vs true"):].split("\n\n")[0]
    assert "re-expressed" in text and table in htmllib.unescape(page)
