"""The URDF chain on a tape: the joints' origins with their corrections, the joints' motions, the markers.

World frame of the measuring instrument, then for each movable joint ``J``
(``pre``: the fixed joints before it, multiplied out)::

    T <- T pre Trans(xyz_J + (J_x, J_y, J_z)) Rz(J_rz) Ry(J_ry) Rx(J_rx) R(rpy_J) M_J(q_J + J_offset)

with ``M_J`` the turn about (revolute, continuous) or the shift along
(prismatic) the joint's axis, starting from the base frame
``Trans(base_x, base_y, base_z) Rz(base_rz) Ry(base_ry) Rx(base_rx)``; after the
last joint the fixed joints up to ``tip`` (``post``), then the measured points
``o + R t_k`` (the tool point ``tool_x ... tool_z``, or the markers
``marker<k>_x ...``) and, measured in pose, the tool frame
``R Rz(tool_rz) Ry(tool_ry) Rx(tool_rx)``.  The corrections are zero in the
URDF's own model: its numbers are the constants :class:`Constants` names.
"""

from __future__ import annotations

import numpy as np

from ..chain_code.tape import TOOL_ROTATION_NAMES, base_frame, col, matmul, point_on, tape_mat, turn_zyx


class Constants:
    """The URDF's numbers in the generated code: 0 and +-1 as such, every other value a named constant
    (defined once at the module's top, exactly as read), or, inline, a 17-digit sympy float."""

    def __init__(self, inline: bool = False):
        self.values: dict = {}
        self.inline = inline
        self._names: dict = {}

    def __call__(self, x):
        import sympy as sp

        x = float(x)
        if x in (0.0, 1.0, -1.0):
            return sp.Integer(int(x))
        if self.inline:
            return sp.Float(repr(x), 17)
        if x not in self._names:
            name = f"_k{len(self._names)}"
            self._names[x] = sp.Symbol(name, real=True)
            self.values[name] = x
        return self._names[x]

    def mat(self, M):
        return [[self(M[i][j]) for j in range(3)] for i in range(3)]

    def vec(self, v):
        return [self(v[j]) for j in range(3)]


def _identity(T) -> bool:
    return bool(np.array_equal(np.asarray(T, float), np.eye(4)))


def urdf_chain(mech, d, s, let, constants: Constants):
    """The measured points, the tool frame and every parameter's and joint's motion."""
    import sympy as sp

    K = constants
    motion = {}
    R, o = base_frame(d, let, motion)
    for i, joint in enumerate(mech.chain.joints):
        J = joint.name
        if not _identity(joint.pre):
            pre = joint.pre
            o = [let(f"_f{i}_{a}", o[a] + sum(R[a][b] * K(pre[b][3]) for b in range(3))) for a in range(3)]
            R = tape_mat(let, f"_F{i}", matmul(R, K.mat(pre)))
        xyz = K.vec(joint.origin[:3, 3])
        delta = [d[f"{J}_{k}"] for k in "xyz"]
        for k, c in enumerate("xyz"):
            motion[f"{J}_{c}"] = ("shift", col(R, k))
        o = [let(f"_oj{i}_{a}", o[a] + sum(R[a][b] * (xyz[b] + delta[b]) for b in range(3)))
             for a in range(3)]
        names = (f"{J}_rz", f"{J}_ry", f"{J}_rx")
        R = turn_zyx(let, f"j{i}", R, o, [d[n] for n in names], names, motion)
        R = tape_mat(let, f"_G{i}", matmul(R, K.mat(joint.origin)))
        axis = K.vec(joint.axis)
        w = [let(f"_w{i}_{a}", sum(R[a][b] * axis[b] for b in range(3))) for a in range(3)]
        value = s[J] + d[f"{J}_offset"]
        if joint.kind == "R":
            motion[J] = motion[f"{J}_offset"] = ("rot", w, o)
            c, sn = let(f"_cq{i}", sp.cos(value)), let(f"_sq{i}", sp.sin(value))
            A = [[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]]
            turn = [[(c if a == b else 0) + sn * A[a][b] + (1 - c) * axis[a] * axis[b] for b in range(3)]
                    for a in range(3)]
            R = tape_mat(let, f"_R{i}", matmul(R, turn))
        else:
            motion[J] = motion[f"{J}_offset"] = ("shift", w)
            o = [let(f"_o{i}_{a}", o[a] + w[a] * value) for a in range(3)]
    if not _identity(mech.chain.post):
        post = mech.chain.post
        o = [let(f"_ft_{a}", o[a] + sum(R[a][b] * K(post[b][3]) for b in range(3))) for a in range(3)]
        R = tape_mat(let, "_Ft", matmul(R, K.mat(post)))
    points = []
    for k, names in enumerate(mech.point_parameters):
        points.append(point_on(let, f"_p{k}", R, o, [d[n] for n in names]))
        for j, name in enumerate(names):
            # One point: it alone moves (shift of every point); several: each marker only its own.
            motion[name] = ("shift", col(R, j)) if len(mech.point_parameters) == 1 else \
                ("shift", col(R, j), k)
    if mech.measure == "pose":
        R = turn_zyx(let, "t", R, points[0], [d[n] for n in TOOL_ROTATION_NAMES], TOOL_ROTATION_NAMES,
                     motion)
    return {"points": points, "R": R, "motion": motion}
