"""Gough-Stewart hexapod: six legs of variable length between base and platform.

Leg ``i`` joins the base joint centre ``b_i`` (base frame) to the platform
joint centre ``a_i`` (platform frame); its reading ``s_i`` is the extension
beyond the leg offset ``l0_i``, so the joint-to-joint length is
``l0_i + s_i``.  The platform pose ``v = (x, y, z, phi_x, phi_y, phi_z)`` is
measured externally (e.g. by a laser tracker): the position ``p = (x, y, z)``
of the platform frame's origin and its orientation, both in the base frame.
Constraints per pose, one per leg (mm)::

    f_i = |p + R(phi) a_i - b_i| - (l0_i + s_i) = 0

Orientation convention: fixed-axis X-Y-Z (roll-pitch-yaw) angles::

    R(phi) = Rz(phi_z) @ Ry(phi_y) @ Rx(phi_x)

i.e. the platform turns about the base frame's x axis by ``phi_x``, then
about the base y axis by ``phi_y``, then about the base z axis by ``phi_z``
(the same as ``scipy.spatial.transform.Rotation.from_euler("xyz", phi)``,
lower case = extrinsic).  Smooth everywhere but at ``phi_y = +-pi/2``, far
outside a hexapod's tilt; ``phi = 0`` is the home orientation (no 0/0 as in a
rotation vector).

Parameters (42, mm): ``b{i}_x, b{i}_y, b{i}_z`` (18), ``a{i}_x, a{i}_y,
a{i}_z`` (18), ``l0_{i}`` (6), ``i = 1..6``.  Inputs ``s1..s6`` (mm), outputs
``x, y, z`` (mm) and ``phi_x, phi_y, phi_z`` (rad), constraints ``leg1..leg6``.

Option ``legs: 7`` adds a seventh (measuring) leg: parameters ``b7_x, b7_y,
b7_z, a7_x, a7_y, a7_z, l0_7`` appended after the 42 (49 in all, the first 42
unchanged), input ``s7`` and constraint ``leg7``: 7 constraints on 6 pose
coordinates, a redundant sensor for self-calibration.  Its nominal values come
from the design's ``nominal`` or its ``leg7`` section.

Kinematics.  The inverse (pose -> readings) is closed form and vectorised.
The forward kinematics has no closed form (a 6-6 hexapod has up to 40
assembly modes): the engine solves ``f = 0`` for the pose by Newton's method
on ``df/dv`` from the design's ``home`` pose, so it finds the *local*
solution, the assembly mode of home; pass ``V0`` to ``forward`` for poses
far from it.  With seven legs the forward kinematics uses legs 1-6 (the
actuated ones); the seventh reading is redundant.

Identifiability.  With the full pose measured in the base frame, the seven
parameters of each leg enter only that leg's constraint, and ``df_i/d(b_i,
a_i, l0_i) = (-u_i, R^T u_i, -1)`` (``u_i`` the unit leg vector) has rank 7
over poses that vary both position and orientation: all 42 (49) parameters
are identifiable.  Poses of one orientation only (pure translation) leave
``a_i - b_i`` determined but not ``a_i`` and ``b_i`` apart (rank 24).

Design options: ``legs`` (6 or 7), ``leg7`` (nominal values of the seventh
leg), ``home`` (start pose of the forward kinematics), ``workspace`` (ranges
for :meth:`Hexapod.random_poses`), all in the design's units.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Annotated, Literal

import numpy as np

from ..core import units as _units
from ..errors import UserError
from ..hookspecs import hookimpl
from ..io.designs import FiniteFloat, Range, options_of, packaged_design
from ..io.models import Model, NotBool
from .symbolic import SymbolicMechanism

POSE = ("x", "y", "z", "phi_x", "phi_y", "phi_z")
POSE_KINDS = ("length",) * 3 + ("angle",) * 3
AXES = ("x", "y", "z")
WORKSPACE_KEYS = POSE + ("phi",)


def parameter_names(legs: int = 6) -> tuple[str, ...]:
    """The parameter names of a hexapod with ``legs`` legs (6 or 7), in order."""
    six = (tuple(f"b{i}_{c}" for i in range(1, 7) for c in AXES)
           + tuple(f"a{i}_{c}" for i in range(1, 7) for c in AXES)
           + tuple(f"l0_{i}" for i in range(1, 7)))
    if legs == 6:
        return six
    return six + leg_parameter_names(7)


def leg_parameter_names(i: int) -> tuple[str, ...]:
    """``b{i}_x, b{i}_y, b{i}_z, a{i}_x, a{i}_y, a{i}_z, l0_{i}``."""
    return tuple(f"b{i}_{c}" for c in AXES) + tuple(f"a{i}_{c}" for c in AXES) + (f"l0_{i}",)


def rotation_matrix(phi) -> np.ndarray:
    """``R = Rz(phi_z) Ry(phi_y) Rx(phi_x)`` for angles ``phi (..., 3)``: ``(..., 3, 3)``."""
    phi = np.asarray(phi, dtype=float)
    cx, cy, cz = np.cos(phi[..., 0]), np.cos(phi[..., 1]), np.cos(phi[..., 2])
    sx, sy, sz = np.sin(phi[..., 0]), np.sin(phi[..., 1]), np.sin(phi[..., 2])
    R = np.empty(phi.shape[:-1] + (3, 3))
    R[..., 0, 0] = cz * cy
    R[..., 0, 1] = cz * sy * sx - sz * cx
    R[..., 0, 2] = cz * sy * cx + sz * sx
    R[..., 1, 0] = sz * cy
    R[..., 1, 1] = sz * sy * sx + cz * cx
    R[..., 1, 2] = sz * sy * cx - cz * sx
    R[..., 2, 0] = -sy
    R[..., 2, 1] = cy * sx
    R[..., 2, 2] = cy * cx
    return R


def _rotation_sympy(phx, phy, phz):
    import sympy as sp

    cx, sx, cy, sy, cz, sz = sp.cos(phx), sp.sin(phx), sp.cos(phy), sp.sin(phy), sp.cos(phz), sp.sin(phz)
    Rx = sp.Matrix([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = sp.Matrix([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = sp.Matrix([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz * Ry * Rx


class Home(Model):
    """The start pose of the forward kinematics (design units); absent coordinates are 0."""

    x: FiniteFloat = 0.0
    y: FiniteFloat = 0.0
    z: FiniteFloat = 0.0
    phi_x: FiniteFloat = 0.0
    phi_y: FiniteFloat = 0.0
    phi_z: FiniteFloat = 0.0


class Workspace(Model):
    """Ranges ``[low, high]`` of the pose for :meth:`Hexapod.random_poses` (design units).

    ``phi`` is the range of each angle not given on its own; an absent range
    stays at the home pose.
    """

    x: Range | None = None
    y: Range | None = None
    z: Range | None = None
    phi_x: Range | None = None
    phi_y: Range | None = None
    phi_z: Range | None = None
    phi: Range | None = None


class HexapodOptions(Model):
    """Design options of the hexapod."""

    #: 7 adds the measuring leg (a redundant sensor, for self-calibration).
    legs: Annotated[Literal[6, 7], NotBool] = 6
    #: Nominal values of the seventh leg where ``nominal`` lacks them.
    leg7: dict[str, FiniteFloat] | None = None
    home: Home | None = None
    workspace: Workspace | None = None


class Hexapod(SymbolicMechanism):
    """Gough-Stewart hexapod calibrated from externally measured platform poses."""

    name = "hexapod"
    description = "Gough-Stewart hexapod (6 legs, optional 7th), pose measured; mm, rad"
    options_model = HexapodOptions

    # Metadata of the default (six-leg) machine; __init__ sets the instance's own.
    parameters = dict.fromkeys(parameter_names(6), "length")
    inputs = {f"s{i}": "length" for i in range(1, 7)}
    outputs = dict(zip(POSE, POSE_KINDS))
    constraints = {f"leg{i}": "length" for i in range(1, 7)}

    def __init__(self, design):
        options = options_of(type(self), design)
        self.legs = int(options.legs)
        if self.legs == 7:
            design = _with_leg7(design)
        n = self.legs
        self.parameters = dict.fromkeys(parameter_names(n), "length")
        self.inputs = {f"s{i}": "length" for i in range(1, n + 1)}
        self.constraints = {f"leg{i}": "length" for i in range(1, n + 1)}
        self._length = _units.factor(design.units["length"], self.length_unit)
        self._angle = _units.factor(design.units["angle"], self.angle_unit)
        self.home = self._read_home(options.home)
        self.workspace = self._read_workspace(options.workspace)
        super().__init__(design)

    @classmethod
    def default_design(cls):
        return packaged_design("mechcal.mechanisms", "designs/hexapod.yaml", cls)

    def cache_token(self):
        # home and workspace do not change the expressions
        return f"legs={self.legs}"

    # --------------------------------------------------------------- options
    def _pose_factors(self):
        return np.array([self._length] * 3 + [self._angle] * 3)

    def _read_home(self, home) -> np.ndarray:
        if home is None:
            return np.zeros(6)
        return np.array([getattr(home, k) for k in POSE]) * self._pose_factors()

    def _read_workspace(self, ws):
        if ws is None:
            return None
        out = np.zeros((6, 2))
        for j, k in enumerate(POSE):
            rng = getattr(ws, k) or (ws.phi if k.startswith("phi_") else None)
            out[j] = rng if rng is not None else [self.home[j] / self._pose_factors()[j]] * 2
        return out * self._pose_factors()[:, None]

    def random_poses(self, n, rng=None) -> np.ndarray:
        """``n`` poses ``(n, 6)`` uniform in the design's workspace (mechanism units).

        ``rng`` is a numpy Generator or a seed.
        """
        if self.workspace is None:
            raise UserError("the design has no 'workspace' section", self.design.source)
        rng = np.random.default_rng(rng)
        lo, hi = self.workspace[:, 0], self.workspace[:, 1]
        return lo + (hi - lo) * rng.uniform(0.0, 1.0, (int(n), 6))

    # --------------------------------------------------------------- symbolic
    def constraint_expressions(self, d, s, v):
        import sympy as sp

        R = _rotation_sympy(v["phi_x"], v["phi_y"], v["phi_z"])
        p = sp.Matrix([v["x"], v["y"], v["z"]])
        out = []
        for i in range(1, self.legs + 1):
            a = sp.Matrix([d[f"a{i}_{c}"] for c in AXES])
            b = sp.Matrix([d[f"b{i}_{c}"] for c in AXES])
            w = p + R * a - b
            out.append(sp.sqrt(w.dot(w)) - (d[f"l0_{i}"] + s[f"s{i}"]))
        return out

    # --------------------------------------------------------------- numpy kinematics
    def _joints(self, d):
        """Base joints ``B (legs, 3)``, platform joints ``A (legs, 3)``, offsets ``l0 (legs,)``."""
        n = self.legs
        B = np.empty((n, 3))
        A = np.empty((n, 3))
        l0 = np.empty(n)
        B[:6] = d[:18].reshape(6, 3)
        A[:6] = d[18:36].reshape(6, 3)
        l0[:6] = d[36:42]
        if n == 7:
            B[6], A[6], l0[6] = d[42:45], d[45:48], d[48]
        return B, A, l0

    def leg_vectors(self, d, V) -> np.ndarray:
        """Leg vectors ``p + R a_i - b_i`` ``(n, legs, 3)`` in the base frame at poses ``V``."""
        d, _, V = self._check(d, None, V)
        return self._leg_vectors(d, V)

    def _leg_vectors(self, d, V):
        B, A, _ = self._joints(d)
        R = rotation_matrix(V[:, 3:6])
        return V[:, None, :3] + np.einsum("nij,kj->nki", R, A) - B[None]

    def inverse_kinematics(self, d, V):
        """Leg readings ``s_i = |p + R a_i - b_i| - l0_i`` (closed form)."""
        _, _, l0 = self._joints(d)
        return np.linalg.norm(self._leg_vectors(d, V), axis=2) - l0

    # --------------------------------------------------------------- self-calibration
    def gauge_directions(self, d):
        """The 12 rigid motions that the legs alone do not see (unmeasured poses absorb them).

        Moving every base joint by one rigid motion (the platform pose moves
        along), or every platform joint by one (the pose moves the other way),
        changes no leg length: infinitesimal motions in parameter space.
        """
        B, A, _ = self._joints(np.asarray(d, float))
        n, p = self.legs, len(self.parameter_names)
        base = np.r_[0:18, 42:45][: 3 * n].reshape(n, 3)
        plat = np.r_[18:36, 45:48][: 3 * n].reshape(n, 3)
        out = {}
        for frame, cols, pts in (("base", base, B), ("platform", plat, A)):
            for k, axis in enumerate(AXES):
                t = np.zeros(p)
                t[cols[:, k]] = 1.0
                out[f"{frame} translation {axis}"] = t
            for k, axis in enumerate(AXES):
                w = np.zeros(3)
                w[k] = 1.0
                r = np.zeros(p)
                r[cols.ravel()] = np.cross(w, pts).ravel()
                out[f"{frame} rotation {axis}"] = r
        return out

    def invariants(self, d):
        """Distances between base joints, between platform joints, and the leg offsets (mm)."""
        B, A, l0 = self._joints(np.asarray(d, float))
        out = {}
        for tag, pts in (("b", B), ("a", A)):
            for i in range(self.legs):
                for j in range(i + 1, self.legs):
                    out[f"|{tag}{i + 1}-{tag}{j + 1}|"] = (float(np.linalg.norm(pts[i] - pts[j])), "length")
        for i in range(self.legs):
            out[f"l0_{i + 1}"] = (float(l0[i]), "length")
        return out

    def initial_outputs(self, d, S):
        """The design's home pose for every row: forward kinematics is local to it."""
        return np.tile(self.home, (len(S), 1))

    def _f_and_dv(self, d, S, V):
        # Forward kinematics from the six actuated legs (the seventh is redundant).
        f, J = self._code.f_dv(d, S, V)
        return f[:, :6], J[:, :6, :]


def _with_leg7(design):
    """The design with the seventh leg's nominal values from its ``leg7`` section where missing."""
    names = leg_parameter_names(7)
    if all(n in design.nominal for n in names):
        return design
    extra = design.options.get("leg7")
    where = f"{design.source}: leg7"
    if extra is None:
        raise UserError(f"legs: 7 needs nominal values for {', '.join(names)}: give them in "
                        "'nominal' or in a 'leg7' section", design.source)
    unknown = [k for k in extra if k not in names]
    if unknown:
        raise UserError(f"unknown key {unknown[0]!r} (use {', '.join(names)})", where)
    missing = [n for n in names if n not in extra and n not in design.nominal]
    if missing:
        raise UserError(f"missing {', '.join(missing)}", where)
    nominal = dict(design.nominal)
    for n in names:
        if n not in nominal:
            nominal[n] = float(extra[n])
    return replace(design, nominal=nominal)


@hookimpl
def mechcal_register(registry):
    registry.add_mechanism(Hexapod)
