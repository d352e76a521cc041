"""Frames a mechanism declares: its base frame and the points (markers, tool points) it is measured at.

A robot stands somewhere in the measuring instrument's frame and is measured
at points fixed on its last link.  Where a mechanism says which parameters
place its base frame and which place each measured point, the engine can
estimate them in closed form before the full fit (:func:`estimate_frames`):
real machines start far from their calibrated values mostly there (a base
frame 0.3 m and 40° away from the instrument's origin, a marker whose
position on the hand nobody measured).

The declaration (``Mechanism.frames``, default ``None``)::

    Frames(base=("base_x", "base_y", "base_z", "base_rz", "base_ry", "base_rx"),
           points=(FramePoint(outputs=("x", "y", "z"),
                              parameters=("tool_x", "tool_y", "tool_z")),))

``base`` are six parameters in the convention ``T = Trans(x, y, z) Rz Ry Rx``
(lengths in the mechanism's length unit, angles in its angle unit); each
point's model position is affine in its three parameters:
``p = T_base (o(s) + R(s) t)`` with ``o``, ``R`` the last link's frame in the
base frame.  A point measured in pose (position and rotation vector) names
its rotation outputs and, where the mechanism has them, the three tool
rotation parameters (``Rz Ry Rx``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .common import svd_of
from .rotations import frame_jacobian, matrix_to_rpy, rotvec_to_matrix, rpy_to_matrix

#: The only base-frame convention so far: translation, then rotations about z, y and x.
CONVENTIONS = ("Trans·Rz·Ry·Rx",)


@dataclass(frozen=True)
class FramePoint:
    """One measured point fixed on the last link.

    Attributes
    ----------
    outputs : tuple of 3 str
        The output columns of its position (``x, y, z`` in the measuring frame).
    parameters : tuple of 3 str
        The parameters of its position in the last link's frame.
    rotation_outputs : tuple of 3 str, optional
        Output columns of the measured orientation (rotation vector), if measured.
    rotation_parameters : tuple of 3 str, optional
        The tool frame's rotation parameters ``(rz, ry, rx)``, if the model has them.
    """

    outputs: tuple
    parameters: tuple
    rotation_outputs: tuple | None = None
    rotation_parameters: tuple | None = None

    def __post_init__(self):
        for name in ("outputs", "parameters", "rotation_outputs", "rotation_parameters"):
            value = getattr(self, name)
            if value is None:
                continue
            value = tuple(value)
            if len(value) != 3 or not all(isinstance(v, str) for v in value):
                raise TypeError(f"FramePoint.{name}: expected three names, got {value!r}")
            object.__setattr__(self, name, value)
        if self.rotation_parameters is not None and self.rotation_outputs is None:
            raise TypeError("FramePoint: rotation_parameters need rotation_outputs (a measured orientation)")


@dataclass(frozen=True)
class Frames:
    """A mechanism's base frame and measured points (see the module docstring).

    Attributes
    ----------
    base : tuple of 6 str
        ``x, y, z, rz, ry, rx`` of the base frame.
    points : tuple of FramePoint
    convention : str
        ``"Trans·Rz·Ry·Rx"``.
    """

    base: tuple
    points: tuple
    convention: str = CONVENTIONS[0]

    def __post_init__(self):
        base, points = tuple(self.base), tuple(self.points)
        if len(base) != 6 or not all(isinstance(b, str) for b in base):
            raise TypeError(f"Frames.base: expected six parameter names, got {base!r}")
        if not points or not all(isinstance(p, FramePoint) for p in points):
            raise TypeError("Frames.points: expected one or more FramePoint")
        if self.convention not in CONVENTIONS:
            raise TypeError(f"Frames.convention: one of {', '.join(CONVENTIONS)}, got {self.convention!r}")
        object.__setattr__(self, "base", base)
        object.__setattr__(self, "points", points)

    @property
    def parameter_names(self) -> tuple:
        """Every parameter the frames place: the base's, then each point's (rotation last)."""
        out = list(self.base)
        for p in self.points:
            out += list(p.parameters) + list(p.rotation_parameters or ())
        return tuple(out)

    def check(self, mechanism) -> list[str]:
        """Problems of this declaration against ``mechanism``'s names (empty if none)."""
        problems = []
        params, outs = set(mechanism.parameter_names), set(mechanism.output_names)
        for n in self.parameter_names:
            if n not in params:
                problems.append(f"frames: {n!r} is not a parameter")
        for p in self.points:
            for n in p.outputs + (p.rotation_outputs or ()):
                if n not in outs:
                    problems.append(f"frames: {n!r} is not an output")
        names = self.parameter_names
        if len(set(names)) != len(names):
            problems.append("frames: a parameter is named twice")
        return problems


# ---------------------------------------------------------------------- the closed-form estimate
def nearest_rotation(M) -> np.ndarray:
    """The rotation nearest to ``M (3, 3)`` in the Frobenius norm (its polar factor, det +1)."""
    # LAPACK directly and the determinant by hand: numpy's wrappers cost more than a 3x3 SVD, and the
    # closed-form start calls this once per alternation.
    U, _, Vt = svd_of(np.asarray(M, float))
    (a, b, c), (d, e, f), (g, h, i) = (U @ Vt).tolist()
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)     # +-1: orthogonal
    return (U * np.array([1.0, 1.0, 1.0 if det >= 0 else -1.0])) @ Vt


def kabsch(P, Y, centred=None):
    """``(R, p)`` minimising ``Σ |R P_i + p - Y_i|²`` over rotations (Kabsch; Horn's closed form).

    ``centred``: ``(Y - mean, mean)`` of ``Y`` where the caller has them (an alternation fitting
    to the same points again and again)."""
    cp = P.mean(axis=0)
    Yc, cy = (Y - (m := Y.mean(axis=0)), m) if centred is None else centred
    return (R := nearest_rotation(Yc.T @ (P - cp))), cy - R @ cp


@dataclass(frozen=True)
class FrameEstimate:
    """The closed-form estimate of a mechanism's frames.

    Attributes
    ----------
    d : ndarray (p,)
        The given values with the estimated frame parameters replaced.
    estimated : tuple of str
        The parameters it set.
    note : str
        What was not estimated and why ("" where everything was).
    """

    d: np.ndarray
    estimated: tuple
    note: str = ""


#: Alternations of the base-frame and point estimates (each a closed-form step).
FRAME_ITERATIONS = 200


def estimate_frames(mechanism, d, S, V, free=None) -> FrameEstimate:
    """The base frame (Kabsch) and the measured points (linear least squares) in closed form.

    The model's points are ``p_ik = T_base (o_ik + R_ik t_k)``, with ``o_ik``,
    ``R_ik`` the last link's frame in the base frame at pose ``i`` (the model
    at ``d`` with the base at the identity, from four forward evaluations: the
    model is affine in each ``t_k``).  The estimate alternates the rotation and
    translation fitting the points to the measured ones (Kabsch/Horn) and the
    points ``t_k`` given the base (linear least squares: ``R_ik`` is a
    rotation, so each is a mean), until they settle.  With a measured
    orientation and tool rotation parameters, the tool rotation is the nearest
    rotation to the mean of ``(R_base R_ik)ᵀ R_measured``.  Only parameters in
    ``free`` change: where some of the base frame's are fixed, the others are
    fitted with them held (a small least-squares problem over at most six
    values, from the Kabsch fit with the fixed ones reset); a point's free
    coordinates are fitted with its fixed ones held (linear least squares).
    Empty cells (NaN) of ``V`` leave their point out at that pose.
    """
    from . import units as _units

    frames = mechanism.frames
    names = list(mechanism.parameter_names)
    at = {n: i for i, n in enumerate(names)}
    free = np.ones(len(names), bool) if free is None else np.asarray(free, bool)
    d = np.asarray(d, float)
    ang = _units.factor(mechanism.angle_unit, "rad")
    base = [at[n] for n in frames.base]
    outs = list(mechanism.output_names)
    pts = [([at[n] for n in p.parameters], [outs.index(n) for n in p.outputs]) for p in frames.points]
    base_free = free[base]
    fit_base = bool(base_free.any())
    point_free = [free[pi] for pi, _ in pts]
    fit_point = [bool(f.any()) for f in point_free]
    held = [n for n, f in zip(frames.base, base_free) if not f] + \
        [n for k, f in enumerate(point_free) for n, fk in zip(frames.points[k].parameters, f) if not fk]
    skipped = [f"{', '.join(held)} (fixed: the other frame parameters fitted with them held)"] if held else []
    if not fit_base and not any(fit_point):
        return FrameEstimate(d.copy(), (), "nothing to estimate: " + ", ".join(held) + " fixed")
    S = np.asarray(S, float)
    d0 = d.copy()
    d0[base] = 0.0
    for pi, _ in pts:
        d0[pi] = 0.0
    cols = [oi for _, oi in pts]
    Og = np.stack([mechanism.forward(d0, S)[:, oi] for oi in cols], axis=1)           # (n, K, 3)
    scale = max(1.0, float(np.abs(Og).max(initial=0.0)))
    R = np.empty(Og.shape + (3,))                                                        # (n, K, 3, 3)
    for j in range(3):
        dj = d0.copy()
        for pi, _ in pts:
            dj[pi[j]] = scale
        Vj = mechanism.forward(dj, S)
        R[..., j] = (np.stack([Vj[:, oi] for oi in cols], axis=1) - Og) / scale
    Y = np.stack([np.asarray(V, float)[:, oi] for oi in cols], axis=1)                  # (n, K, 3)
    ok = np.isfinite(Y).all(axis=-1) & np.isfinite(Og).all(axis=-1) & np.isfinite(R).all(axis=(-2, -1))
    if ok.sum() < 3:
        return FrameEstimate(d.copy(), (), "too few measured points for a closed-form start")
    t = np.stack([d[pi] for pi, _ in pts])                                              # (K, 3)
    Rb = rpy_to_matrix(*(d[base[3:]] * ang)[::-1])      # (rz, ry, rx): the rpy reversed
    pb = d[base[:3]].copy()
    held_base = (np.concatenate([pb, d[base[3:]] * ang]), ~base_free) if not base_free.all() else None
    base_values = None          # with some held: the fitted (x, y, z, rz, ry, rx), m and rad
    # What every alternation reads the same: the measured points used, centred; each point's poses.
    Y_ok = Y[ok]
    centred = (Y_ok - (mean := Y_ok.mean(axis=0)), mean)
    R_ok = [R[ok[:, k], k] for k in range(len(pts))]
    for _ in range(FRAME_ITERATIONS):
        Q = Og + np.einsum("nkij,kj->nki", R, t)
        if fit_base and held_base is None:
            Rb, pb = kabsch(Q[ok], Y_ok, centred)
        elif fit_base:
            base_values = _base_with_held(Q[ok], Y_ok, held_base, base_values)
            Rb, pb = rpy_to_matrix(*base_values[3:][::-1]), base_values[:3]
        Z = np.einsum("ji,nkj->nki", Rb, Y - pb) - Og            # R_bᵀ (y - p_b) - o
        t_new = t.copy()
        for k, fit in enumerate(fit_point):
            if fit:
                t_new[k] = _point(R_ok[k], Z[ok[:, k], k], t[k], point_free[k])
        moved = float(np.abs(t_new - t).max())
        t = t_new
        if moved <= 1e-12 * scale:
            break
    out = d.copy()
    estimated = []
    if fit_base:
        # With angles held, the fitted angles themselves: a decomposition of the matrix would take
        # another of the equivalent angle triples (pitch within ±π/2), inconsistent with the held ones.
        values = np.concatenate([pb, np.array(matrix_to_rpy(Rb)[::-1]) / ang]) if base_values is None \
            else np.concatenate([base_values[:3], base_values[3:] / ang])
        out[base] = np.where(base_free, values, d[base])       # (held ones are unchanged anyway)
        estimated += [n for n, f in zip(frames.base, base_free) if f]
    for k, (pi, _) in enumerate(pts):
        if fit_point[k]:
            out[pi] = t[k]
            estimated += [n for n, f in zip(frames.points[k].parameters, point_free[k]) if f]
    estimated += _tool_rotation(mechanism, frames, out, S, V, Rb, R, free, at, ang, skipped)
    return FrameEstimate(out, tuple(estimated), "; ".join(f"not estimated: {s}" for s in skipped))


def _point(R, Z, t, free):
    """A point's coordinates ``t`` from ``Z_i ≈ R_i t`` (its free ones; the others held)."""
    local = np.einsum("nji,nj->ni", R, Z)                      # R_iᵀ Z_i
    if free.all():                                             # R_i rotations: the normal matrix is n I
        return local.mean(axis=0)
    out = t.copy()
    rhs = Z - np.einsum("nij,j->ni", R[..., ~free], t[~free])
    A = R[..., free]                                           # (n, 3, f)
    out[free] = np.linalg.lstsq(A.reshape(-1, int(free.sum())), rhs.reshape(-1), rcond=None)[0]
    return out


def _base_with_held(P, Y, held, previous):
    """``(x, y, z, rz, ry, rx)`` (lengths, rad) of ``T = Trans(x, y, z) Rz Ry Rx`` minimising
    ``Σ |R P_i + p - Y_i|²`` over its free values, the others held at ``held = (values (6,) in that
    order, mask of the held)``.

    Started from the Kabsch fit with the held values reset (or ``previous``,
    the alternation's last values): a local fit over at most six values.
    """
    from scipy.optimize import least_squares

    values, fixed = held
    if previous is None:
        Rk, pk = kabsch(P, Y)
        # Of the rotation's two angle triples, the one whose held angles lie nearest the held values
        # (resetting them in the other would start the fit a half-turn away).
        rz, ry, rx = matrix_to_rpy(Rk)[::-1]
        triples = np.array([[rz, ry, rx], [rz + np.pi, np.pi - ry, rx + np.pi]])
        off = np.angle(np.exp(1j * (triples - values[3:])))[:, fixed[3:]]
        best = triples[int(np.argmin(np.abs(off).sum(axis=1)))] if off.size else triples[0]
        x0 = np.where(fixed, values, np.concatenate([pk, best]))
    else:
        x0 = previous

    def residual(x):
        full = np.where(fixed, values, 0.0)
        full[~fixed] = x
        return (P @ rpy_to_matrix(*full[3:][::-1]).T + full[:3] - Y).ravel()

    def jacobian(x):
        """Analytic: ``∂(R P_i + p)/∂p = I``, ``∂/∂angle = (∂R/∂angle) P_i`` (finite differences would
        be most of a serial arm's calibration time here)."""
        full = np.where(fixed, values, 0.0)
        full[~fixed] = x
        return frame_jacobian(P, full[3:])[:, ~fixed]

    x = least_squares(residual, x0[~fixed], jac=jacobian,
                      method="lm" if P.size >= (~fixed).sum() else "trf", xtol=1e-12, ftol=1e-12).x
    full = values.copy()
    full[~fixed] = x
    return full


def _tool_rotation(mechanism, frames, out, S, V, Rb, R, free, at, ang, skipped) -> list:
    """Set the tool rotation parameters of pose-measured points in ``out``; their names."""
    done = []
    outs = list(mechanism.output_names)
    for k, p in enumerate(frames.points):
        if p.rotation_parameters is None:
            continue
        ri = [at[n] for n in p.rotation_parameters]
        if not free[ri].all():
            skipped.append(f"tool rotation {', '.join(p.rotation_parameters)} (fixed)")
            continue
        r = np.asarray(V, float)[:, [outs.index(n) for n in p.rotation_outputs]] * ang
        good = np.isfinite(r).all(axis=1)
        if not good.any():
            continue
        Rm = rotvec_to_matrix(*r[good].T)
        M = np.einsum("nji,njk->ik", R[good, k], np.einsum("ji,njk->nik", Rb, Rm))  # Σ (R_b R_i)ᵀ R_m
        out[ri] = np.array(matrix_to_rpy(nearest_rotation(M))[::-1]) / ang
        done += list(p.rotation_parameters)
    return done
