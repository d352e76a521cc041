"""An independent numpy Gauss-Newton for the hexapod's self-calibration (the reference of selfcal_scale.py).

Hand-written from the model's equations (mechcal/mechanisms/hexapod.py's
docstring), numpy only; nothing of mechcal is called.  Leg ``i`` of pose
``j``::

    w_ji = p_j + R(phi_j) a_i - b_i,   f_ji = |w_ji| - (l0_i + s_ji),   R = Rz Ry Rx

with the parameters ``d`` in mechcal's order (``b1..b6``, ``a1..a6``,
``l0_1..l0_6``, then leg 7's ``b7, a7, l0_7``) and the pose ``v_j = (x, y, z,
phi_x, phi_y, phi_z)``.  With ``u_ji = w_ji / |w_ji|``::

    df/db_i = -u,   df/da_i = Rᵀ u,   df/dl0_i = -1,   df/dp = u,   df/dphi_k = u · (dR/dphi_k a_i)

Every pose is unmeasured: the unknowns are the free parameters and 6 per
pose, the residuals ``f / sigma``.  Each Gauss-Newton iteration linearises all
poses at once and eliminates the poses by the Schur complement, batched: per
pose the 6x6 normal block ``H_vv``, one ``numpy.linalg.solve`` over all poses
for ``H_vv⁻¹ [H_vd | g_v]``, the reduced system in the free parameters (one
BLAS product over all poses), its solve, and the poses' back-substitution.
``df/dd`` is kept in its leg-block form (``(n, legs, 7)``: leg ``i``'s row
touches only leg ``i``'s seven parameters).
"""

from __future__ import annotations

import numpy as np

#: Per leg ``i`` (0-based) its parameters' places in ``d``: ``b_i (3), a_i (3), l0_i``.
LEG_COLUMNS = np.array([[*range(3 * i, 3 * i + 3), *range(18 + 3 * i, 21 + 3 * i), 36 + i] for i in range(6)]
                       + [[42, 43, 44, 45, 46, 47, 48]])
HOME = np.array([0.0, 0.0, 700.0, 0.0, 0.0, 0.0])


def rotation_and_axes(phi):
    """``R (n, 3, 3)`` of ``R = Rz Ry Rx`` and ``E (n, 3, 3)``, whose column ``k`` is the base-frame axis
    ``ω_k`` of ``dR/dphi_k = [ω_k]ₓ R``: ``Rz Ry e_x``, ``Rz e_y``, ``e_z``."""
    c, s = np.cos(phi), np.sin(phi)
    cx, cy, cz, sx, sy, sz = c[:, 0], c[:, 1], c[:, 2], s[:, 0], s[:, 1], s[:, 2]
    R = np.empty((len(phi), 3, 3))
    R[:, 0, 0] = cz * cy
    R[:, 1, 0] = sz * cy
    R[:, 2, 0] = -sy
    R[:, 0, 1] = cz * sy * sx - sz * cx
    R[:, 1, 1] = sz * sy * sx + cz * cx
    R[:, 2, 1] = cy * sx
    R[:, 0, 2] = cz * sy * cx + sz * sx
    R[:, 1, 2] = sz * sy * cx - cz * sx
    R[:, 2, 2] = cy * cx
    E = np.zeros_like(R)
    E[:, :, 0] = R[:, :, 0]                 # Rz Ry e_x: R's first column (Rx leaves e_x)
    E[:, 0, 1], E[:, 1, 1] = -sz, cz        # Rz e_y
    E[:, 2, 2] = 1.0
    return R, E


def joints(d, legs=7):
    """``B (legs, 3)``, ``A (legs, 3)``, ``l0 (legs,)`` from ``d``."""
    cols = LEG_COLUMNS[:legs]
    return d[cols[:, 0:3]], d[cols[:, 3:6]], d[cols[:, 6]]


def legs_model(d, S, V, jacobians=True):
    """``f (n, legs)``; with ``jacobians`` also ``G (n, legs, 7)`` (df/dd in leg-block form) and
    ``Jv (n, legs, 6)`` (df/dv)."""
    legs = S.shape[1]
    B, A, l0 = joints(d, legs)
    R, E = rotation_and_axes(V[:, 3:])
    RA = (R @ A.T).transpose(0, 2, 1)                          # R a_i  (n, legs, 3)
    w = V[:, None, :3] + RA - B
    length = np.sqrt(np.sum(w * w, axis=2))
    f = length - (l0 + S)
    if not jacobians:
        return f
    u = w / length[..., None]
    G = np.empty(f.shape + (7,))
    G[..., 0:3] = -u
    G[..., 3:6] = u @ R                                         # Rᵀ u
    G[..., 6] = -1.0
    Jv = np.empty(f.shape + (6,))
    Jv[..., :3] = u
    Jv[..., 3:] = np.cross(RA, u) @ E                           # u · (ω_k × R a) = ω_k · (R a × u)
    return f, G, Jv


def dense_dd(G, p=49):
    """``df/dd (n, legs, p)`` from the leg-block form (for checks)."""
    n, legs, _ = G.shape
    out = np.zeros((n, legs, p))
    for i in range(legs):
        out[:, i, LEG_COLUMNS[i]] = G[:, i]
    return out


def forward(d, S, V0=None, tol=1e-12, iterations=50):
    """Poses ``(n, 6)`` from legs 1-6 by Newton's method from ``V0`` (default: home), batched."""
    V = np.tile(HOME, (len(S), 1)) if V0 is None else np.array(V0, float, copy=True)
    for _ in range(iterations):
        f, _, Jv = legs_model(d, S[:, :6], V)
        dv = -np.linalg.solve(Jv, f[..., None])[..., 0]
        V += dv
        if np.abs(dv).max() <= tol * (1.0 + np.abs(V).max()):
            return V
    raise RuntimeError("forward kinematics did not converge")


def normal_blocks(f, G, Jv, sigma):
    """Whitened normal blocks ``Hdd (p, p)``, ``gd (p,)``, ``Hvd (n, 6, p)``, ``Hvv (n, 6, 6)``, ``gv (n, 6)``
    (``g = Jᵀ r``)."""
    n, legs, _ = G.shape
    w = 1.0 / sigma**2
    Gl = G.transpose(1, 2, 0)                                   # (legs, 7, n)
    blocks = (Gl @ G.transpose(1, 0, 2)) * w                    # each leg's 7x7 block
    gblocks = (Gl @ f.T[..., None])[..., 0] * w                 # (legs, 7)
    Hdd = np.zeros((49, 49))
    gd = np.zeros(49)
    cols = LEG_COLUMNS[:legs]
    for i in range(legs):
        Hdd[np.ix_(cols[i], cols[i])] = blocks[i]
    gd[cols] = gblocks
    Hvd = np.zeros((n, 6, 49))
    Hvd[:, :, cols] = (Jv[:, :, :, None] * G[:, :, None, :]).transpose(0, 2, 1, 3) * w
    JvT = Jv.transpose(0, 2, 1)
    Hvv = (JvT @ Jv) * w
    gv = (JvT @ f[..., None])[..., 0] * w
    return Hdd, gd, Hvd, Hvv, gv


def gn_step(f, G, Jv, sigma, free):
    """The joint Gauss-Newton step ``(dd_free, dv (n, 6), predicted decrease of the cost)``.

    The poses are eliminated by the Schur complement: ``X = H_vv⁻¹ [H_vd | g_v]`` for every pose in
    one batched solve, ``S = H_dd - Σ_j H_vdᵀ X_d`` in one BLAS product.
    """
    Hdd, gd, Hvd, Hvv, gv = normal_blocks(f, G, Jv, sigma)
    Hvd = Hvd[:, :, free]
    n, k = len(Hvv), int(free.sum())
    X = np.linalg.solve(Hvv, np.concatenate([Hvd, gv[..., None]], axis=2))   # (n, 6, k + 1)
    Xd, Xg = X[:, :, :k], X[:, :, k]
    Hvd2 = Hvd.reshape(n * 6, k)
    S = Hdd[np.ix_(free, free)] - Hvd2.T @ Xd.reshape(n * 6, k)
    r = gd[free] - Hvd2.T @ Xg.reshape(n * 6)
    dd = -np.linalg.solve(S, r)
    dv = -(Xg + np.einsum("nvk,k->nv", Xd, dd))
    # The linear model's decrease of Σ r²: -2 gᵀΔ - ΔᵀHΔ = -gᵀΔ at the Gauss-Newton step (g = Jᵀr).
    pred = -(dd @ gd[free] + np.einsum("nv,nv->", dv, gv))
    return dd, dv, float(pred)


def cost(d, S, V, sigma):
    """``Σ (f / sigma)²`` (mechcal's objective: its whitened residual sum of squares)."""
    f = legs_model(d, S, V, jacobians=False)
    return float(np.einsum("ij,ij->", f, f)) / sigma**2


def solve(d0, S, sigma, free, ftol=1e-10, max_iterations=30):
    """Joint Gauss-Newton on ``(d[free], V)`` from ``d0`` and its forward kinematics.

    Stops where the step's predicted decrease of the cost is below ``ftol``
    relative (at the optimum: no step would help); a step that raises the cost
    (beyond rounding, 1e-8 relative) is halved, at most 10 times.
    Returns ``(d, V, cost, linearisations)``.
    """
    free = np.asarray(free, bool)
    d = np.array(d0, float, copy=True)
    V = forward(d, S)
    f, G, Jv = legs_model(d, S, V)
    c = float(np.einsum("ij,ij->", f, f)) / sigma**2
    nlin = 1
    for _ in range(max_iterations):
        dd, dv, pred = gn_step(f, G, Jv, sigma, free)
        if pred <= ftol * c:
            return d, V, c, nlin
        for _ in range(11):
            d_new = d.copy()
            d_new[free] += dd
            V_new = V + dv
            f_new, G_new, Jv_new = legs_model(d_new, S, V_new)
            nlin += 1
            c_new = float(np.einsum("ij,ij->", f_new, f_new)) / sigma**2
            if c_new <= c * (1 + 1e-8):
                break
            dd, dv = dd / 2, dv / 2
        else:
            raise RuntimeError("no step lowers the cost")
        d, V, f, G, Jv, c = d_new, V_new, f_new, G_new, Jv_new, c_new
    raise RuntimeError("Gauss-Newton did not converge")


def jacobian_check(d, S, V, h_len=1e-4, h_ang=1e-6):
    """Largest relative column errors of ``df/dd`` and ``df/dv`` against central differences."""
    _, G, Jv = legs_model(d, S, V)
    Jd = dense_dd(G, d.size)
    num_d = np.empty_like(Jd)
    for k in range(d.size):
        e = np.zeros(d.size)
        e[k] = h_len
        num_d[:, :, k] = (legs_model(d + e, S, V, False) - legs_model(d - e, S, V, False)) / (2 * h_len)
    num_v = np.empty_like(Jv)
    for k in range(6):
        e = np.zeros(6)
        e[k] = h_len if k < 3 else h_ang
        num_v[:, :, k] = (legs_model(d, S, V + e, False) - legs_model(d, S, V - e, False)) / (2 * e[k])

    def rel(a, b):
        scale = np.abs(a).max(axis=(0, 1))
        used = scale > 0
        return float((np.abs(a - b).max(axis=(0, 1))[used] / scale[used]).max())

    return rel(Jd, num_d), rel(Jv, num_v)
