"""Hand-written numpy models, independent of mechcal's code generation (not a benchmark).

Baselines for the benchmarks that compare mechcal with scipy: each model is
written from the formulas its mechanism documents, vectorised over poses (no
Python loop per pose; the serial arm loops over its joints), and none calls
mechcal.  :func:`scipy_harness.check_model` compares each with mechcal's own
``f_and_df_dd`` and times both in the same run.

* :class:`TrijointModel`: ``mechcal/mechanisms/trijoint_900h.py`` (no encoder);
* :class:`SerialModel`: ``serial_mdh`` (modified DH, ``R``/``P`` joints, base frame
  ``Trans·Rz·Ry·Rx``, tool point; position or pose measured; no tool orientation);
* :class:`HexapodModel`: the hexapod's leg constraints (6 or 7 legs).

Every model has ``jacobians(d, S, V) -> (f, df/dd, df/dV, df/dS)`` (``df/dV``,
``df/dS`` may be None where a fit does not need them) and
``f_and_df_dd(d, S, V) -> (f, df/dd)``, with mechcal's shapes ``(n, m)``,
``(n, m, p)``, and ``explicit`` (``f = V - g(d, S)``) as mechcal's mechanism.
Units: those of the mechanism (mm, rad).
"""

from __future__ import annotations

import numpy as np


# ---------------------------------------------------------------------------- Trijoint 900H
class TrijointModel:
    """Trijoint 900H, ``f = V - g(d, S)``; parameters ``x1P2 y1P2 x1P5 y1P5 beta2 beta5 l3 l4 x4V y4V``.

    ``D = O23 - O54``, ``r = |D|``, ``gamma = mode acos((l4² + r² - l3²) / (2 l4 r))``,
    ``theta = atan2(Dy, Dx) - gamma`` (= ``beta5 + delta - gamma``), ``a = l4 - x4V``,
    ``xV = O54x + a cos(theta) + y4V sin(theta)``, ``yV = O54y + a sin(theta) - y4V cos(theta)``.
    """

    explicit = True
    p = 10

    def __init__(self, assembly_mode: int = 1):
        self.mode = float(assembly_mode)

    def f_and_df_dd(self, d, S, V):
        x2, y2, x5, y5, b2, b5, l3, l4, x4, y4 = (float(v) for v in d)
        s12, s15 = S[:, 0], S[:, 1]
        c2, n2, c5, n5 = np.cos(b2), np.sin(b2), np.cos(b5), np.sin(b5)
        ox, oy = x5 + s15 * c5, y5 + s15 * n5                 # O54
        Dx, Dy = x2 + s12 * c2 - ox, y2 + s12 * n2 - oy       # O23 - O54
        r2 = Dx * Dx + Dy * Dy
        r = np.sqrt(r2)
        num = l4 * l4 + r2 - l3 * l3
        cg = num / (2 * l4 * r)
        sg = np.sqrt(1.0 - cg * cg)                            # sin |gamma|
        ang = np.arctan2(Dy, Dx) - self.mode * np.arccos(cg)
        ct, st = np.cos(ang), np.sin(ang)
        a = l4 - x4
        f = np.empty((len(S), 2))
        f[:, 0] = V[:, 0] - (ox + a * ct + y4 * st)
        f[:, 1] = V[:, 1] - (oy + a * st - y4 * ct)
        # d theta = d atan2(Dy, Dx) + (mode / sin|gamma|) d cos(gamma)
        w = self.mode / sg
        k = w * (r2 - l4 * l4 + l3 * l3) / (2 * l4 * r2 * r)  # (d cg / d r) / r, times w
        tx = -Dy / r2 + k * Dx                                  # d theta / d Dx
        ty = Dx / r2 + k * Dy                                   # d theta / d Dy
        gx, gy = -a * st + y4 * ct, a * ct + y4 * st           # d (xV, yV) / d theta
        J = np.empty((len(S), 2, 10))
        dth = (tx, ty, -tx, -ty, s12 * (ty * c2 - tx * n2), s15 * (tx * n5 - ty * c5),
               -w * l3 / (l4 * r), w * (l4 * l4 - r2 + l3 * l3) / (2 * l4 * l4 * r))
        for j, t in enumerate(dth):
            J[:, 0, j] = -gx * t
            J[:, 1, j] = -gy * t
        J[:, 0, 2] -= 1.0                                        # O54 moves with P5
        J[:, 1, 3] -= 1.0
        J[:, 0, 5] += s15 * n5
        J[:, 1, 5] -= s15 * c5
        J[:, 0, 7] -= ct                                         # a = l4 - x4V
        J[:, 1, 7] -= st
        J[:, 0, 8], J[:, 1, 8] = ct, st
        J[:, 0, 9], J[:, 1, 9] = -st, ct
        return f, J

    def jacobians(self, d, S, V):
        f, J = self.f_and_df_dd(d, S, V)
        return f, J, np.broadcast_to(np.eye(2), (len(S), 2, 2)), None


# ---------------------------------------------------------------------------- serial arm, modified DH
def _rot_zyx(rz, ry, rx):
    cz, sz, cy, sy, cx, sx = np.cos(rz), np.sin(rz), np.cos(ry), np.sin(ry), np.cos(rx), np.sin(rx)
    return np.array([[cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
                     [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
                     [-sy, cy * sx, cy * cx]])


def _skew(r):
    K = np.zeros(r.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -r[..., 2], r[..., 1], -r[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = r[..., 2], -r[..., 1], r[..., 0]
    return K


def _rodrigues(r):
    """``exp([r]x)`` ``(n, 3, 3)`` and the right Jacobian ``Jr(r)`` (``exp(r + dr) = exp(r) exp(Jr dr)``)."""
    t2 = np.einsum("ij,ij->i", r, r)
    t = np.sqrt(t2)
    small = t2 < 1e-6
    ts = np.where(small, 1.0, t)
    A = np.where(small, 1 - t2 / 6 + t2 * t2 / 120, np.sin(ts) / ts)                 # sin t / t
    B = np.where(small, 0.5 - t2 / 24 + t2 * t2 / 720, (1 - np.cos(ts)) / (ts * ts))  # (1 - cos t) / t²
    C = np.where(small, 1 / 6 - t2 / 120 + t2 * t2 / 5040, (ts - np.sin(ts)) / ts**3)  # (t - sin t) / t³
    K = _skew(r)
    K2 = K @ K
    eye = np.eye(3)
    R = eye + A[:, None, None] * K + B[:, None, None] * K2
    Jr = eye - B[:, None, None] * K + C[:, None, None] * K2
    return R, Jr


class SerialModel:
    """A serial arm in modified DH: ``A_i = Rx(alpha_i) Tx(a_i) Rz(theta_i [+ q_i]) Tz(d_i [+ q_i])``.

    ``p = T_base A_1 ... A_n [tool; 1]``, ``T_base = Trans(x, y, z) Rz Ry Rx``; parameters in
    serial_mdh's order (``alpha1 a1 theta1 d1 ... base_x ... base_rx tool_x tool_y tool_z``).
    ``measure='pose'`` adds ``vee(skew(R_model^T R_measured))`` with ``R_measured = exp([rx ry rz]x)``.
    Derivatives: a parameter that turns the distal arm about a world axis ``w`` through ``c``
    moves the tool point by ``w x (p - c)`` and turns the tool frame by ``w``; a shift moves it.
    The local rotations ``Rx(alpha_i) Rz(angle_i)`` of all joints are built at once; the chain
    is one batched 3x3 product per joint, the origins one product and a cumulative sum.
    """

    def __init__(self, joints, measure: str = "position"):
        self.joints = tuple(joints)
        if measure not in ("position", "pose"):
            raise ValueError(f"measure: position or pose, got {measure!r}")
        self.measure = measure
        self.pose = measure == "pose"
        self.explicit = not self.pose
        self.n = len(self.joints)
        self.p = 4 * self.n + 9
        self.prismatic = np.array([j == "P" for j in self.joints])
        self._any_p = bool(self.prismatic.any())

    @classmethod
    def of(cls, mech):
        if getattr(mech, "tool_orientation", False):
            raise ValueError("SerialModel: tool_orientation is not modelled")
        return cls(mech.joints, mech.measure)

    def _chain(self, d, S):
        """Frames ``R (n, J+1, 3, 3)`` and origins ``o (n, J+1, 3)`` (index 0: the base), tool point."""
        d = np.asarray(d, float)
        N, J = len(S), self.n
        dh = d[:4 * J].reshape(J, 4)
        base = d[4 * J:4 * J + 6]
        tool = d[4 * J + 6:4 * J + 9]
        ca, sa = np.cos(dh[:, 0]), np.sin(dh[:, 0])
        if self._any_p:
            angle = np.where(self.prismatic, dh[:, 2], dh[:, 2] + S)
            offset = np.where(self.prismatic, dh[:, 3] + S, dh[:, 3])
        else:
            angle, offset = dh[:, 2] + S, np.broadcast_to(dh[:, 3], (N, J))
        ct, st = np.cos(angle), np.sin(angle)
        L = np.empty((N, J, 3, 3))                        # Rx(alpha) Rz(angle)
        L[..., 0, 0], L[..., 0, 1], L[..., 0, 2] = ct, -st, 0.0
        L[..., 1, 0], L[..., 1, 1], L[..., 1, 2] = ca * st, ca * ct, -sa
        L[..., 2, 0], L[..., 2, 1], L[..., 2, 2] = sa * st, sa * ct, ca
        t = np.empty((N, J, 3))                           # Tx(a) then Tz(offset) along Rx(alpha) z
        t[..., 0], t[..., 1], t[..., 2] = dh[:, 1], -sa * offset, ca * offset
        R = np.empty((N, J + 1, 3, 3))
        R[:, 0] = _rot_zyx(base[3], base[4], base[5])
        for i in range(J):
            np.matmul(R[:, i], L[:, i], out=R[:, i + 1])
        o = np.empty((N, J + 1, 3))
        o[:, 0] = base[:3]
        np.cumsum((R[:, :J] @ t[..., None])[..., 0], axis=1, out=o[:, 1:])
        o[:, 1:] += base[:3]
        p = o[:, J] + R[:, J] @ tool
        return p, R, o, base

    def _columns(self, d, S):
        """``dp/d(d) (n, 3, p)``, the turn ``omega (n, 3, p)`` (pose only) and the frames."""
        p, R, o, base = self._chain(d, S)
        N, J = len(S), self.n
        X, Z = R[:, :J, :, 0], R[:, 1:, :, 2]             # x of frame i-1, joint axis z_i
        va = p[:, None, :] - o[:, :J]                     # from the origin of frame i-1
        vt = p[:, None, :] - o[:, 1:]                     # from the origin of frame i
        dp = np.zeros((N, 3, self.p))
        dj = dp[:, :, :4 * J].reshape(N, 3, J, 4)
        for r, (u, w) in enumerate(((1, 2), (2, 0), (0, 1))):
            dj[:, r, :, 0] = X[..., u] * va[..., w] - X[..., w] * va[..., u]     # alpha_i: x × (p - o)
            dj[:, r, :, 1] = X[..., r]                                            # a_i
            dj[:, r, :, 2] = Z[..., u] * vt[..., w] - Z[..., w] * vt[..., u]     # theta_i: z × (p - o)
            dj[:, r, :, 3] = Z[..., r]                                            # d_i
        k = 4 * J
        dp[:, 0, k], dp[:, 1, k + 1], dp[:, 2, k + 2] = 1.0, 1.0, 1.0
        cz, sz, cy, sy = np.cos(base[3]), np.sin(base[3]), np.cos(base[4]), np.sin(base[4])
        W = np.array([[0.0, 0.0, 1.0], [-sz, cz, 0.0], [cz * cy, sz * cy, -sy]])   # rz, ry, rx axes
        vb = p - base[:3]
        dp[:, :, k + 3:k + 6] = np.cross(W[None, :, :], vb[:, None, :]).transpose(0, 2, 1)
        dp[:, :, k + 6:k + 9] = R[:, J]
        om = None
        if self.pose:
            om = np.zeros((N, 3, self.p))
            oj = om[:, :, :k].reshape(N, 3, J, 4)
            oj[..., 0] = X.transpose(0, 2, 1)
            oj[..., 2] = Z.transpose(0, 2, 1)
            om[:, :, k + 3:k + 6] = W.T
        return p, R[:, J], dp, om, dj, Z

    def jacobians(self, d, S, V):
        """``f (n, m)``, ``df/dd (n, m, p)``, ``df/dV (n, m, q)`` and ``df/dS (n, m, r)``."""
        S = np.asarray(S, float)
        V = np.asarray(V, float)
        p, R, dp, om, dj, Z = self._columns(d, S)
        N = len(S)
        # dp/dq_j: as theta_j (revolute) or d_j (prismatic)
        qj = np.where(self.prismatic[None, None, :], dj[..., 3], dj[..., 2])
        if not self.pose:
            return V - p, -dp, np.broadcast_to(np.eye(3), (N, 3, 3)), -qj
        f, Jd, G, E, GRt = self._pose_rows(p, R, dp, om, V)
        Jv = np.zeros((N, 6, 6))
        Jv[:, 0, 0] = Jv[:, 1, 1] = Jv[:, 2, 2] = 1.0
        Jv[:, 3:, 3:] = G @ E @ _rodrigues(V[:, 3:6])[1]   # Rm -> Rm exp([Jr dr]x): E -> E + E[u]x
        Js = np.empty((N, 6, self.n))
        Js[:, :3] = -qj
        qw = np.where(self.prismatic[None, :, None], 0.0, Z).transpose(0, 2, 1)    # turn of joint j
        Js[:, 3:] = -(GRt @ qw)
        return f, Jd, Jv, Js

    def _pose_rows(self, p, R, dp, om, V):
        N = len(V)
        f = np.empty((N, 6))
        f[:, :3] = V[:, :3] - p
        Rm = _rodrigues(V[:, 3:6])[0]
        E = R.transpose(0, 2, 1) @ Rm
        f[:, 3] = (E[:, 2, 1] - E[:, 1, 2]) / 2
        f[:, 4] = (E[:, 0, 2] - E[:, 2, 0]) / 2
        f[:, 5] = (E[:, 1, 0] - E[:, 0, 1]) / 2
        tr = E[:, 0, 0] + E[:, 1, 1] + E[:, 2, 2]
        G = -0.5 * E
        G[:, 0, 0] += tr / 2
        G[:, 1, 1] += tr / 2
        G[:, 2, 2] += tr / 2
        GRt = G @ R.transpose(0, 2, 1)
        Jd = np.empty((N, 6, self.p))
        np.negative(dp, out=Jd[:, :3])
        np.matmul(GRt, om, out=Jd[:, 3:])
        np.negative(Jd[:, 3:], out=Jd[:, 3:])             # a world turn w of the tool frame: -G R^T w
        return f, Jd, G, E, GRt

    def f_and_df_dd(self, d, S, V):
        S = np.asarray(S, float)
        V = np.asarray(V, float)
        p, R, dp, om, _, _ = self._columns(d, S)
        if self.pose:
            return self._pose_rows(p, R, dp, om, V)[:2]
        np.negative(dp, out=dp)
        return V - p, dp

    def forward(self, d, S):
        """The tool point ``(n, 3)`` and the tool frame ``(n, 3, 3)``."""
        p, R, _, _ = self._chain(d, np.asarray(S, float))
        return p, R[:, -1]


# ---------------------------------------------------------------------------- hexapod
def _rot_xyz_fixed(phi):
    """The 9 entries ``r[i][j]`` ``(n,)`` of ``Rz(phi_z) Ry(phi_y) Rx(phi_x)`` and the trig values."""
    cx, cy, cz = np.cos(phi.T)
    sx, sy, sz = np.sin(phi.T)
    r = [[cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
         [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
         [-sy, cy * sx, cy * cx]]
    return r, (cy, cz, sy, sz)


def _diagonal(J, col0, width):
    """The writable view ``(n, k, width)`` of ``J[:, i, col0 + width i + c]`` for legs ``i < k`` (<= 6)."""
    s0, s1, s2 = J.strides
    k = min(J.shape[1], 6)
    return np.lib.stride_tricks.as_strided(J[:, :, col0:], shape=(J.shape[0], k, width),
                                           strides=(s0, s1 + width * s2, s2), writeable=True)


class HexapodModel:
    """Leg constraints ``f_i = |p + R(phi) a_i - b_i| - (l0_i + s_i)`` of a 6- or 7-leg hexapod.

    ``R = Rz Ry Rx``; parameters in the hexapod's order (``b1..b6`` xyz, ``a1..a6`` xyz,
    ``l0_1..l0_6``, then ``b7, a7, l0_7``).  ``df/db_i = -u_i``, ``df/da_i = R^T u_i``,
    ``df/dl0_i = -1``, ``df/dp = u_i``, ``df/dphi_k = u_i . (w_k x R a_i)`` with the turn axes
    ``w_x = Rz Ry x``, ``w_y = Rz y``, ``w_z = z``; ``df/ds_i = -1``.  Written entry by entry
    on ``(legs, n)`` arrays (poses the inner, contiguous axis: numpy's stacked 3x3 products and
    an inner axis of 7 legs are both slow).
    """

    explicit = False

    def __init__(self, legs: int = 7):
        self.legs = int(legs)
        self.p = 7 * self.legs
        k = np.arange(min(self.legs, 6))
        b, a, l0 = [3 * k[:, None] + np.arange(3)], [18 + 3 * k[:, None] + np.arange(3)], [36 + k]
        if self.legs == 7:
            b.append(np.array([[42, 43, 44]]))
            a.append(np.array([[45, 46, 47]]))
            l0.append(np.array([48]))
        self.b_idx, self.a_idx, self.l0_idx = np.vstack(b), np.vstack(a), np.concatenate(l0)

    def _legs(self, d, V):
        d = np.asarray(d, float)
        B, A, l0 = d[self.b_idx], d[self.a_idx], d[self.l0_idx]
        r, trig = _rot_xyz_fixed(V[:, 3:6])
        Ac = [A[:, c, None] for c in range(3)]
        RA = [r[i][0] * Ac[0] + r[i][1] * Ac[1] + r[i][2] * Ac[2] for i in range(3)]   # (legs, n)
        w = [RA[i] + V[:, i] - B[:, i, None] for i in range(3)]
        L = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        u = [w[i] / L for i in range(3)]
        return r, trig, RA, L, u, l0

    def _f_dd(self, d, S, V):
        r, trig, RA, L, u, l0 = self._legs(d, np.asarray(V, float))
        f = (L - l0[:, None]).T - S
        n, k = S.shape
        J = np.zeros((n, k, self.p))
        jb, ja, jl = _diagonal(J, 0, 3), _diagonal(J, 18, 3), _diagonal(J, 36, 1)
        six = min(k, 6)
        for c in range(3):
            Rtu = r[0][c] * u[0] + r[1][c] * u[1] + r[2][c] * u[2]              # (R^T u)_c
            jb[:, :, c] = -u[c][:six].T
            ja[:, :, c] = Rtu[:six].T
            if k == 7:
                J[:, 6, 42 + c] = -u[c][6]
                J[:, 6, 45 + c] = Rtu[6]
        jl[:, :, 0] = -1.0
        if k == 7:
            J[:, 6, 48] = -1.0
        return f, J, (r, trig, RA, u)

    def f_and_df_dd(self, d, S, V):
        return self._f_dd(d, S, V)[:2]

    def jacobians(self, d, S, V):
        f, Jd, Jv = self._jacobians(d, S, V)
        k = Jd.shape[1]
        return f, Jd, Jv, np.broadcast_to(-np.eye(k), (len(f), k, k))

    def _jacobians(self, d, S, V):
        f, Jd, (r, (cy, cz, sy, sz), RA, u) = self._f_dd(d, S, V)
        n, k = S.shape
        Jv = np.empty((n, k, 6))
        for c in range(3):
            Jv[:, :, c] = u[c].T
        wx = (r[0][0], r[1][0], r[2][0])                  # Rz Ry x: the first column of R
        wy = (-sz, cz, 0.0)
        for j, wv in enumerate((wx, wy)):
            cr = (wv[1] * RA[2] - wv[2] * RA[1], wv[2] * RA[0] - wv[0] * RA[2], wv[0] * RA[1] - wv[1] * RA[0])
            Jv[:, :, 3 + j] = (u[0] * cr[0] + u[1] * cr[1] + u[2] * cr[2]).T
        Jv[:, :, 5] = (u[1] * RA[0] - u[0] * RA[1]).T      # z x RA = (-RA_y, RA_x, 0)
        return f, Jd, Jv
