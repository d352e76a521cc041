"""Planar 4-RPR parallel robot: a platform on four prismatic legs, one of them redundant.

Leg ``i`` joins the base joint ``b_i`` (base frame) to the platform joint
``a_i`` (platform frame) through a revolute, a prismatic and a revolute joint;
its reading ``s_i`` is the extension beyond the leg offset ``l0_i``, so the
joint-to-joint length is ``l0_i + s_i``.  The platform pose ``v = (x, y,
theta)`` is the position of the platform frame's origin and its rotation
(counter-clockwise), both in the base frame.  Constraints per pose, one per
leg (mm)::

    f_i = |p + R(theta) a_i - b_i| - (l0_i + s_i) = 0,   R = [[cos, -sin], [sin, cos]]

Four constraints on three pose coordinates: the fourth leg is a redundant
sensor (as on redundantly actuated machines such as the Sliding Star or the
RedCam), so the legs alone self-calibrate the robot with the pose unmeasured.

Parameters (20, mm): ``b{i}_x, b{i}_y`` (8), ``a{i}_x, a{i}_y`` (8),
``l0_{i}`` (4), ``i = 1..4``.  Inputs ``s1..s4`` (mm), outputs ``x, y`` (mm)
and ``theta`` (rad), constraints ``leg1..leg4``.

Kinematics.  The inverse (pose -> readings) is closed form and vectorised;
the forward kinematics is Newton's method on legs 1-3 from the design's
``home`` pose (a local solution: the assembly mode of home); the fourth
reading is redundant.

Self-calibration.  With the pose unmeasured the legs see neither where the
base frame is nor where the platform frame sits on the platform: moving every
base joint by one planar rigid motion (the pose moves along), or every
platform joint by one (the pose moves the other way), changes no leg length.
These 3 + 3 motions (:meth:`Planar4RPR.gauge_directions`) are the null space
of self-calibration; the rest (rank 14 of 20) is identifiable, and
:meth:`Planar4RPR.invariants` names quantities the motions leave unchanged:
the six distances between base joints, the six between platform joints and
the four leg offsets.  Not so where the platform joints are a similar copy of
the base joints leg by leg (``a_i = k R b_i + t``, e.g. two squares): then
further combinations are not determined either (3 more for two squares), which
is why the default design's platform is a trapezoid.

Design options: ``home`` (start pose of the forward kinematics), ``workspace``
(ranges for :meth:`Planar4RPR.random_poses`), in the design's units.
"""

from __future__ import annotations

import numpy as np

from ..core import units as _units
from ..errors import UserError
from ..hookspecs import hookimpl
from ..io.designs import FiniteFloat, Range, options_of, packaged_design
from ..io.models import Model
from .symbolic import SymbolicMechanism

LEGS = 4
POSE = ("x", "y", "theta")
POSE_KINDS = ("length", "length", "angle")
AXES = ("x", "y")
PARAMETERS = (tuple(f"b{i}_{c}" for i in range(1, LEGS + 1) for c in AXES)
              + tuple(f"a{i}_{c}" for i in range(1, LEGS + 1) for c in AXES)
              + tuple(f"l0_{i}" for i in range(1, LEGS + 1)))


class Home(Model):
    """The start pose of the forward kinematics (design units); absent coordinates are 0."""

    x: FiniteFloat = 0.0
    y: FiniteFloat = 0.0
    theta: FiniteFloat = 0.0


class Workspace(Model):
    """Ranges ``[low, high]`` of the pose for :meth:`Planar4RPR.random_poses` (design units).

    An absent range stays at the home pose.
    """

    x: Range | None = None
    y: Range | None = None
    theta: Range | None = None


class Planar4RPROptions(Model):
    """Design options of the planar 4-RPR robot."""

    home: Home | None = None
    workspace: Workspace | None = None


class Planar4RPR(SymbolicMechanism):
    """Planar 4-RPR parallel robot (one redundant leg), self-calibrated from its legs."""

    name = "planar_4rpr"
    description = "planar 4-RPR parallel robot (4 legs, 3 DOF: one redundant sensor); mm, rad"
    options_model = Planar4RPROptions

    parameters = dict.fromkeys(PARAMETERS, "length")
    inputs = {f"s{i}": "length" for i in range(1, LEGS + 1)}
    outputs = dict(zip(POSE, POSE_KINDS))
    constraints = {f"leg{i}": "length" for i in range(1, LEGS + 1)}

    def __init__(self, design):
        options = options_of(type(self), design)
        self._factors = np.array([_units.factor(design.units["length"], self.length_unit)] * 2
                                 + [_units.factor(design.units["angle"], self.angle_unit)])
        self.home = (np.zeros(3) if options.home is None
                     else np.array([getattr(options.home, k) for k in POSE]) * self._factors)
        self.workspace = self._read_workspace(options.workspace)
        super().__init__(design)

    @classmethod
    def default_design(cls):
        return packaged_design("mechcal.mechanisms", "designs/planar_4rpr.yaml", cls)

    def cache_token(self):
        # home and workspace do not change the expressions
        return "legs=4"

    def _read_workspace(self, ws):
        if ws is None:
            return None
        out = np.empty((3, 2))
        for j, k in enumerate(POSE):
            rng = getattr(ws, k)
            out[j] = np.array(rng) * self._factors[j] if rng is not None else self.home[j]
        return out

    def random_poses(self, n, rng=None) -> np.ndarray:
        """``n`` poses ``(n, 3)`` uniform in the design's workspace (mechanism units).

        Parameters
        ----------
        n : int
        rng : numpy Generator or seed, optional

        Raises
        ------
        UserError
            The design has no ``workspace`` section.
        """
        if self.workspace is None:
            raise UserError("the design has no 'workspace' section", self.design.source)
        rng = np.random.default_rng(rng)
        lo, hi = self.workspace[:, 0], self.workspace[:, 1]
        return lo + (hi - lo) * rng.uniform(0.0, 1.0, (int(n), 3))

    # --------------------------------------------------------------- symbolic
    def constraint_expressions(self, d, s, v):
        import sympy as sp

        c, sn = sp.cos(v["theta"]), sp.sin(v["theta"])
        out = []
        for i in range(1, LEGS + 1):
            ax, ay = d[f"a{i}_x"], d[f"a{i}_y"]
            wx = v["x"] + c * ax - sn * ay - d[f"b{i}_x"]
            wy = v["y"] + sn * ax + c * ay - d[f"b{i}_y"]
            out.append(sp.sqrt(wx**2 + wy**2) - (d[f"l0_{i}"] + s[f"s{i}"]))
        return out

    # --------------------------------------------------------------- numpy kinematics
    @staticmethod
    def _joints(d):
        """Base joints ``B (4, 2)``, platform joints ``A (4, 2)``, offsets ``l0 (4,)``."""
        d = np.asarray(d, float)
        return d[:8].reshape(LEGS, 2), d[8:16].reshape(LEGS, 2), d[16:20]

    def leg_vectors(self, d, V) -> np.ndarray:
        """Leg vectors ``p + R a_i - b_i`` ``(n, 4, 2)`` in the base frame at poses ``V``."""
        d, _, V = self._check(d, None, V)
        B, A, _ = self._joints(d)
        c, s = np.cos(V[:, 2]), np.sin(V[:, 2])
        RA = np.stack([c[:, None] * A[:, 0] - s[:, None] * A[:, 1],
                       s[:, None] * A[:, 0] + c[:, None] * A[:, 1]], axis=-1)
        return V[:, None, :2] + RA - B[None]

    def inverse_kinematics(self, d, V):
        """Leg readings ``s_i = |p + R a_i - b_i| - l0_i`` (closed form)."""
        return np.linalg.norm(self.leg_vectors(d, V), axis=2) - self._joints(d)[2]

    def initial_outputs(self, d, S):
        """The design's home pose for every row: forward kinematics is local to it."""
        return np.tile(self.home, (len(S), 1))

    def _f_and_dv(self, d, S, V):
        # Forward kinematics from legs 1-3 (a square system); the fourth reading is redundant.
        f, J = self._code.f_dv(d, S, V)
        return f[:, :3], J[:, :3, :]

    # --------------------------------------------------------------- self-calibration
    def gauge_directions(self, d):
        """The 6 planar rigid motions the legs do not see: of the base frame and of the platform's.

        Infinitesimal motions in parameter space: a translation moves every
        joint of its frame by one unit along ``x`` or ``y``; a rotation turns
        every joint ``(x, y)`` of its frame to ``(-y, x)`` per radian about
        the frame's origin.
        """
        B, A, _ = self._joints(d)
        out = {}
        for frame, first, pts in (("base", 0, B), ("platform", 8, A)):
            for k, axis in enumerate(AXES):
                t = np.zeros(len(PARAMETERS))
                t[first + k:first + 2 * LEGS:2] = 1.0
                out[f"{frame} translation {axis}"] = t
            r = np.zeros(len(PARAMETERS))
            r[first:first + 2 * LEGS] = np.column_stack([-pts[:, 1], pts[:, 0]]).ravel()
            out[f"{frame} rotation"] = r
        return out

    def invariants(self, d):
        """Distances between base joints, between platform joints, and the leg offsets (mm)."""
        B, A, l0 = self._joints(d)
        out = {}
        for tag, pts in (("b", B), ("a", A)):
            for i in range(LEGS):
                for j in range(i + 1, LEGS):
                    out[f"|{tag}{i + 1}-{tag}{j + 1}|"] = (float(np.linalg.norm(pts[i] - pts[j])), "length")
        for i in range(LEGS):
            out[f"l0_{i + 1}"] = (float(l0[i]), "length")
        return out


@hookimpl
def mechcal_register(registry):
    registry.add_mechanism(Planar4RPR)
