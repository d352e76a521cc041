"""The built-in error norms against plain-loop reference implementations.

The references below loop over individuals, poses and lines in Python and are
written independently of the vectorised code (eigen-decomposition instead of
SVD for the line direction, ``numpy.polyfit`` for the best-fit line, the full
q-vector across the line instead of a basis of the complement).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import mechcal.plugins
from mechcal.errors import UserError
from mechcal.objectives.builtin import MaxAbs, MeanAbs, Percentile, Rms, Straightness

NAMES = ["mean_abs", "max_abs", "rms", "percentile", "straightness"]
SHAPES = [(7, 30, 2), (3, 20, 3)]


# ---------------------------------------------------------------- references

def ref_mean_abs(e):
    n = len(e)
    return sum(abs(float(v)) for row in e for v in row) / n


def ref_max_abs(e):
    return max(abs(float(v)) for row in e for v in row)


def ref_rms(e):
    vals = [float(v) for row in e for v in row]
    return math.sqrt(sum(v * v for v in vals) / len(vals))


def ref_percentile(e, p):
    return float(np.percentile([abs(float(v)) for row in e for v in row], p))


def ref_straightness(e, positions, lines):
    """Per line: direction by eigh, across part of e as a full vector, polyfit per coordinate."""
    worst = 0.0
    for lab in dict.fromkeys(lines):
        if lab == "":
            continue
        rows = [j for j, x in enumerate(lines) if x == lab]
        X = positions[rows]
        c = X.mean(axis=0)
        w, V = np.linalg.eigh(np.cov((X - c).T))
        u = V[:, np.argmax(w)]
        t = np.array([(x - c) @ u for x in X])
        across = np.array([e[j] - (e[j] @ u) * u for j in rows])
        resid = np.zeros_like(across)
        for k in range(across.shape[1]):
            coef = np.polyfit(t, across[:, k], 1)
            resid[:, k] = across[:, k] - np.polyval(coef, t)
        worst = max(worst, max(math.sqrt(float(r @ r)) for r in resid))
    return worst


def line_data(rng, q, per_line=(8, 7, 5), n_free=0, noise=1e-3):
    """Positions on a few random straight lines (plus free poses), labels 'L0', 'L1', ... and ''."""
    pos, lab = [], []
    for i, m in enumerate(per_line):
        start = rng.uniform(-100, 100, q)
        d = rng.normal(size=q)
        d /= np.linalg.norm(d)
        s = np.sort(rng.uniform(-50, 50, m))
        pos.append(start + s[:, None] * d + noise * rng.normal(size=(m, q)))
        lab += [f"L{i}"] * m
    pos.append(rng.uniform(-100, 100, (n_free, q)))
    lab += [""] * n_free
    order = rng.permutation(len(lab))  # lines interleaved, not contiguous
    return np.concatenate(pos)[order], np.array(lab, dtype=object)[order].astype(str)


def make(name, **opts):
    return mechcal.plugins.objective_class(name)(**opts)


# ---------------------------------------------------------------- simple norms

@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("cls, ref", [(MeanAbs, ref_mean_abs), (MaxAbs, ref_max_abs), (Rms, ref_rms)])
def test_norms_match_loops(shape, cls, ref):
    E = np.random.default_rng(1).normal(scale=5e-3, size=shape)
    got = cls().evaluate(E)
    assert got.shape == (shape[0],)
    np.testing.assert_allclose(got, [ref(E[i]) for i in range(shape[0])], rtol=1e-12, atol=0)


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("p", [95, 50, 100, 0.5, 33.3])
def test_percentile_matches_numpy_per_individual(shape, p):
    E = np.random.default_rng(2).normal(size=shape)
    got = Percentile(p=p).evaluate(E)
    assert got.shape == (shape[0],)
    np.testing.assert_allclose(got, [ref_percentile(E[i], p) for i in range(shape[0])], rtol=1e-12)


def test_percentile_default_and_extremes():
    E = np.random.default_rng(3).normal(size=(4, 10, 2))
    assert Percentile().settings == {"p": 95}
    assert Percentile().label == "percentile(p=95)"
    np.testing.assert_allclose(Percentile(p=100).evaluate(E), MaxAbs().evaluate(E))


@pytest.mark.parametrize("q", [1, 2, 3])
@pytest.mark.parametrize("c", [2.5e-3, -0.7])
def test_constant_errors_closed_form(q, c):
    E = np.full((3, 11, q), c)
    np.testing.assert_allclose(MeanAbs().evaluate(E), q * abs(c), rtol=1e-14)
    np.testing.assert_allclose(MaxAbs().evaluate(E), abs(c), rtol=1e-14)
    np.testing.assert_allclose(Rms().evaluate(E), abs(c), rtol=1e-14)
    np.testing.assert_allclose(Percentile(p=37).evaluate(E), abs(c), rtol=1e-14)


def test_mean_abs_is_the_papers_norm():
    """sum_j (|dx_j| + |dy_j|) / n for q=2."""
    dx, dy = np.array([1.0, -2.0, 3.0]), np.array([-0.5, 0.0, 0.25])
    E = np.stack([dx, dy], axis=1)[None]
    assert MeanAbs().evaluate(E)[0] == pytest.approx((6.0 + 0.75) / 3)
    assert MaxAbs().evaluate(E)[0] == 3.0


def test_single_individual():
    rng = np.random.default_rng(4)
    E = rng.normal(size=(1, 12, 2))
    pos, lines = line_data(rng, 2, per_line=(6, 6))
    for name in NAMES[:4]:
        assert make(name).evaluate(E).shape == (1,)
    got = Straightness().evaluate(E, pos, lines)
    assert got.shape == (1,)
    assert got[0] == pytest.approx(ref_straightness(E[0], pos, lines), rel=1e-10)


# ---------------------------------------------------------------- straightness

@pytest.mark.parametrize("shape", SHAPES)
def test_straightness_matches_loops(shape):
    P, n, q = shape
    rng = np.random.default_rng(5)
    pos, lines = line_data(rng, q, per_line=(9, 8, 7) if n == 30 else (7, 5, 4), n_free=n - 24 if n == 30
                           else n - 16)
    assert pos.shape == (n, q)
    E = rng.normal(scale=1e-2, size=shape)
    got = Straightness().evaluate(E, pos, lines)
    assert got.shape == (P,)
    np.testing.assert_allclose(got, [ref_straightness(E[i], pos, lines) for i in range(P)], rtol=1e-10)


@pytest.mark.parametrize("q", [2, 3])
@pytest.mark.parametrize("noise", [0.0, 1e-3])
def test_straightness_ignores_offset_and_tilt(q, noise):
    rng = np.random.default_rng(6)
    pos, lines = line_data(rng, q, n_free=4, noise=noise)
    E = np.zeros((5, len(lines), q))
    for lab in set(lines) - {""}:
        rows = lines == lab
        X = pos[rows]
        if noise:  # t of the principal direction, computed independently
            c = X.mean(axis=0)
            w, V = np.linalg.eigh((X - c).T @ (X - c))
            t = (X - c) @ V[:, -1]
        else:  # exactly on the line: any affine function of the position is affine in t
            t = X @ rng.normal(size=q)
        for i in range(5):
            a, b = rng.normal(size=(2, q))
            E[i, rows] = a + np.outer(t, b)
    E[:, lines == ""] = rng.normal(size=(5, 4, q))  # off-line poses: ignored
    assert np.all(E != 0)
    np.testing.assert_allclose(Straightness().evaluate(E, pos, lines), 0, atol=1e-12)


@pytest.mark.parametrize("q", [2, 3])
def test_straightness_ignores_errors_along_the_line(q):
    """Positioning errors along the line are not straightness (positions exactly on the line)."""
    rng = np.random.default_rng(7)
    pos, lines = line_data(rng, q, noise=0.0)
    E = np.zeros((4, len(lines), q))
    for lab in set(lines):
        rows = np.flatnonzero(lines == lab)
        u = pos[rows[1]] - pos[rows[0]]
        u /= np.linalg.norm(u)
        E[:, rows] = rng.normal(size=(4, len(rows), 1)) * u
    np.testing.assert_allclose(Straightness().evaluate(E, pos, lines), 0, atol=1e-12)
    assert MaxAbs().evaluate(E).min() > 0.1


def test_straightness_parabolic_bow():
    """A bow a (s/L)^2 across a line: max deviation from its best-fit line, exact for the points."""
    m, L, a = 11, 200.0, 4e-3
    theta = 0.3
    u, nrm = np.array([np.cos(theta), np.sin(theta)]), np.array([-np.sin(theta), np.cos(theta)])
    s = np.linspace(-L / 2, L / 2, m)
    pos = np.array([10.0, -20.0]) + s[:, None] * u
    lines = np.array(["h"] * m)
    amps = np.array([a, -2 * a, 0.5 * a])
    E = (amps[:, None] * (s / L) ** 2)[:, :, None] * nrm
    # symmetric points: the best-fit line of (s/L)^2 is its mean (no slope)
    w = (s / L) ** 2
    closed = np.abs(amps) * np.max(np.abs(w - w.mean()))
    got = Straightness().evaluate(E, pos, lines)
    np.testing.assert_allclose(got, closed, rtol=1e-12)
    # a tilt, an offset and along-line errors on top change nothing
    E2 = E + (1e-3 + 2e-5 * s)[None, :, None] * nrm + 3e-3 * np.sin(s)[None, :, None] * u
    np.testing.assert_allclose(Straightness().evaluate(E2, pos, lines), closed, rtol=1e-10)


def test_straightness_bow_on_noisy_line_matches_polyfit():
    """Uneven points, measured positions slightly off the line: polyfit per individual."""
    rng = np.random.default_rng(8)
    m = 15
    s = np.sort(rng.uniform(0, 300, m))
    d = np.array([0.6, 0.8])
    pos = np.array([5.0, 5.0]) + s[:, None] * d + 1e-3 * rng.normal(size=(m, 2))
    lines = np.array(["v"] * m)
    nrm = np.array([-0.8, 0.6])
    amps = rng.uniform(-1e-2, 1e-2, 6)
    E = amps[:, None, None] * ((s - 150) / 150)[None, :, None] ** 2 * nrm
    E = E + 1e-4 * rng.normal(size=E.shape)
    expected = []
    for i in range(len(amps)):
        c = pos.mean(axis=0)
        w, V = np.linalg.eigh((pos - c).T @ (pos - c))
        uu = V[:, -1]
        t = (pos - c) @ uu
        en = E[i] @ np.array([-uu[1], uu[0]])
        expected.append(np.max(np.abs(en - np.polyval(np.polyfit(t, en, 1), t))))
    np.testing.assert_allclose(Straightness().evaluate(E, pos, lines), expected, rtol=1e-9)


def test_straightness_max_over_lines_and_per_line():
    m = 9
    s = np.linspace(0, 100, m)
    bow = ((s - 50) / 50) ** 2
    dev = np.max(np.abs(bow - bow.mean()))
    pos = np.concatenate([np.stack([s, 0 * s], 1), np.stack([0 * s + 7, s], 1), [[1.0, 2.0], [3.0, 4.0]]])
    lines = np.array(["h"] * m + ["v"] * m + ["", ""])
    E = np.zeros((2, 2 * m + 2, 2))
    E[0, :m, 1] = 1e-3 * bow   # h bows in y (across h)
    E[0, m:2 * m, 0] = 3e-3 * bow  # v bows in x (across v)
    E[1, :m, 1] = 5e-3 * bow
    E[1, m:2 * m, 0] = 2e-3 * bow
    E[:, 2 * m:] = 1.0  # huge errors at the off-line poses: ignored
    obj = Straightness()
    np.testing.assert_allclose(obj.evaluate(E, pos, lines), [3e-3 * dev, 5e-3 * dev], rtol=1e-12)
    labels, per = obj.per_line(E, pos, lines)
    assert labels == ("h", "v")
    np.testing.assert_allclose(per, [[1e-3 * dev, 3e-3 * dev], [5e-3 * dev, 2e-3 * dev]], rtol=1e-12)


def test_straightness_prepared_once_then_called():
    rng = np.random.default_rng(9)
    pos, lines = line_data(rng, 2, n_free=3)
    f = Straightness().prepare(pos, lines)
    E = rng.normal(size=(3, len(lines), 2))
    np.testing.assert_allclose(f(E), [ref_straightness(E[i], pos, lines) for i in range(3)], rtol=1e-10)
    with pytest.raises(ValueError, match="expected shape"):
        f(E[:, :-1])


# ---------------------------------------------------------------- vectorisation

@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("q", [2, 3])
def test_population_equals_one_by_one(name, q):
    rng = np.random.default_rng(10)
    pos, lines = line_data(rng, q, n_free=5)
    E = rng.normal(scale=1e-2, size=(200, len(lines), q))
    f = make(name).prepare(pos, lines)
    together = f(E)
    assert together.shape == (200,)
    one_by_one = np.array([f(E[i:i + 1])[0] for i in range(200)])
    np.testing.assert_allclose(together, one_by_one, rtol=1e-13, atol=1e-16)


# ---------------------------------------------------------------- errors

def test_needs_lines_without_labels():
    pos = np.random.default_rng(11).normal(size=(10, 2))
    E = np.zeros((1, 10, 2))
    assert Straightness.needs_lines and not any(mechcal.plugins.objective_class(n).needs_lines
                                                for n in NAMES[:4])
    for lines in (None, np.array([""] * 10)):
        with pytest.raises(UserError, match="straightness.*line labels"):
            Straightness().evaluate(E, pos, lines)


def test_line_with_too_few_poses():
    rng = np.random.default_rng(12)
    pos, lines = line_data(rng, 2, per_line=(6, 2))
    with pytest.raises(UserError, match="'L1' has 2 pose"):
        Straightness().prepare(pos, lines)


def test_degenerate_lines():
    pos = np.array([[1.0, 2.0]] * 4 + [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    lines = np.array(["p"] * 4 + [""] * 4)
    with pytest.raises(UserError, match="'p'.*same position"):
        Straightness().prepare(pos, lines)
    lines = np.array([""] * 4 + ["sq"] * 4)
    with pytest.raises(UserError, match="'sq'.*not lie on a straight line"):
        Straightness().prepare(pos, lines)
    with pytest.raises(UserError, match="2 output channels"):
        Straightness().prepare(pos[:, :1], np.array(["a"] * 8))
    with pytest.raises(UserError, match="7 line labels for 8 poses"):
        Straightness().prepare(pos, np.array(["a"] * 7))


@pytest.mark.parametrize("name", NAMES)
def test_unknown_option(name):
    with pytest.raises(UserError, match=rf"objective '{name}': unknown option 'q'"):
        make(name, q=3)


@pytest.mark.parametrize("p", [0, 101, -5, "x", "95", None, True, float("nan")])
def test_bad_percentile(p):
    with pytest.raises(UserError, match=r"objective 'percentile': option 'p' must be a number in \(0, 100\]"):
        Percentile(p=p)


# ---------------------------------------------------------------- registry

def test_registry_finds_all_five():
    mechcal.plugins.registry.cache_clear()
    expected = {"mean_abs": MeanAbs, "max_abs": MaxAbs, "rms": Rms, "percentile": Percentile,
                "straightness": Straightness}
    for name, cls in expected.items():
        assert mechcal.plugins.objective_class(name) is cls
        assert cls.name == name and cls.description
    with pytest.raises(UserError) as err:
        mechcal.plugins.objective_class("l2")
    msg = str(err.value)
    assert "unknown objective 'l2'" in msg
    for name in expected:
        assert name in msg
