"""Trijoint 900H: planar 2-DOF hybrid machining centre (the paper's reference machine).

Two linear guides start at ``P2 = (x1P2, y1P2)`` and ``P5 = (x1P5, y1P5)`` with
directions ``beta2``, ``beta5``; carriages 2 and 5 move along them by
``s12``, ``s15``.  Arm 4 pivots on carriage 5 at ``O54``; arm 3 (``l3``) joins
carriage 2 at ``O23`` to arm 4 at distance ``l4`` from ``O54``.  The spindle
centre ``V`` sits at ``(x4V, y4V)`` in arm 4's frame.  With ``D = O23 - O54``
and ``r = |D|``::

    gamma = sign * arccos((l4^2 + r^2 - l3^2) / (2 l4 r))
    delta = atan2(e5 x D, e5 . D)
    theta = beta5 + delta - gamma
    xV = O54x + (l4 - x4V) cos(theta) + y4V sin(theta)
    yV = O54y + (l4 - x4V) sin(theta) - y4V cos(theta)

Constraints per pose: ``xV_measured - xV``, ``yV_measured - yV`` (mm).
Units: mm and rad.  Option ``assembly_mode``: ``+1`` or ``-1`` (the sign of gamma).

Option ``encoder: O54`` (default ``none``, exactly the model above) puts an
angle encoder on the passive revolute joint ``O54`` between carriage 5 and
arm 4, for self-calibration.  It reads arm 4's direction relative to guide 5
less its zero offset ``e54`` (an 11th parameter, angle; nominal value from
``nominal`` or the option ``encoder_offset``, default 0)::

    phi54 = theta - beta5 - e54 = delta - gamma - e54

an extra output (angle), so the mechanism stays explicit (measured minus
computed ``xV, yV, phi54``).  Self-calibration data are ``s12, s15, phi54``
with ``xV, yV`` unmeasured: one equation per pose.  A target leaves ``phi54``
NaN (:attr:`Trijoint900H.derived_outputs`): the machine is sent to ``xV, yV``
and reads whatever its encoder reads there.

Why O54.  The reading depends only on ``D`` in guide 5's frame,
``R(-beta5) (P2 - P5) + s12 e(beta2 - beta5) - s15 (1, 0)``, and on ``l3``,
``l4``, ``e54``: six combinations, whatever joint carries the encoder (the
elbow ``A`` sees ``r = |D|`` only, but ``r(s12, s15)`` still fixes those
combinations through its polynomial coefficients; ``O23`` sees the same six).
So every choice has rank 6 of 11, and the joints differ only in how well they
determine them.  On the 99-pin plate at the nominal design, with 5 urad
encoder noise, the standard errors of ``l3, l4, |P2-P5| along / across
guide 5, beta2 - beta5`` are 0.13, 0.047, 0.028, 0.028 mm, 9.7 urad at
``O54``; 0.16, 0.14, 0.005, 0.18 mm, 33 urad at ``A``; 0.14, 0.21, 0.020,
0.010 mm, 9.9 urad at ``O23``; the volume of the confidence ellipsoid of the
six (a unit-free comparison) is 7.5-8 times smaller at ``O54`` than at either
other joint.

Identifiability (``docs/mechanisms.md`` has the singular values).  Self-
calibration determines ``l3``, ``l4``, ``e54``, ``beta2 - beta5`` and guide
2's start relative to guide 5 in guide 5's frame (6 of 11); not the three
planar rigid motions of the whole machine (:meth:`Trijoint900H.gauge_directions`:
the poses move along) nor ``x4V, y4V``, which no internal sensor sees.
:meth:`Trijoint900H.invariants` names these six quantities and the distance
``|P2-P5|``.

For simulation the plugin also models errors the calibration model lacks
(:meth:`Trijoint900H.forward_unmodelled`): straightness of the two guides
(bow and waviness), a periodic error of the two drives and joint play at the
spindle; ``docs/data.md`` describes them.
"""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace
from typing import Annotated, Literal

import numpy as np

from ..core.targets import pin_plate
from ..errors import DomainError, UserError, describe_rows
from ..hookspecs import hookimpl
from ..io.designs import FiniteFloat, options_of, packaged_design
from ..io.models import Model, NotBool
from .symbolic import SymbolicMechanism

PARAMETERS = ("x1P2", "y1P2", "x1P5", "y1P5", "beta2", "beta5", "l3", "l4", "x4V", "y4V")
KINDS = ("length",) * 4 + ("angle",) * 2 + ("length",) * 4
PLANE = ("xV", "yV")


class TrijointOptions(Model):
    """Design options of the Trijoint 900H."""

    #: The sign of gamma: the branch of the arm triangle the machine works on.
    assembly_mode: Annotated[Literal[1, -1], NotBool] = 1
    #: ``O54``: an angle encoder on the joint between carriage 5 and arm 4 (self-calibration).
    encoder: Literal["none", "O54"] = "none"
    #: Nominal zero offset ``e54`` of that encoder (design angle unit) where ``nominal`` lacks it.
    encoder_offset: FiniteFloat = 0.0


class Trijoint900H(SymbolicMechanism):
    """Trijoint 900H, calibrated from spindle positions on a pin plate."""

    name = "trijoint_900h"
    description = "Trijoint 900H planar hybrid machining centre (2 guides, 2 arms); mm, rad"
    options_model = TrijointOptions

    parameters = dict(zip(PARAMETERS, KINDS))
    inputs = {"s12": "length", "s15": "length"}
    outputs = {"xV": "length", "yV": "length"}

    #: Outputs the machine is not commanded to (a target gives them as NaN): the encoder reading.
    derived_outputs: tuple = ()

    def __init__(self, design):
        options = options_of(type(self), design)
        self.assembly_mode = int(options.assembly_mode)
        self.encoder = options.encoder
        if self.encoder == "O54":
            if "e54" not in design.nominal:
                design = replace(design, nominal={**design.nominal, "e54": float(options.encoder_offset)})
            self.parameters = {**dict(zip(PARAMETERS, KINDS)), "e54": "angle"}
            self.outputs = {"xV": "length", "yV": "length", "phi54": "angle"}
            self.derived_outputs = ("phi54",)
        super().__init__(design)

    @classmethod
    def default_design(cls):
        return packaged_design("mechcal.mechanisms", "designs/trijoint_900h.yaml", cls)

    def cache_token(self):
        # Without the encoder the token (so the generated code) is the one of the plain machine.
        token = f"assembly_mode={self.assembly_mode}"
        return token if self.encoder == "none" else f"{token},encoder={self.encoder}"

    # --------------------------------------------------------------- symbolic
    def _geometry(self, d, s):
        import sympy as sp

        o23 = (d["x1P2"] + s["s12"] * sp.cos(d["beta2"]), d["y1P2"] + s["s12"] * sp.sin(d["beta2"]))
        o54 = (d["x1P5"] + s["s15"] * sp.cos(d["beta5"]), d["y1P5"] + s["s15"] * sp.sin(d["beta5"]))
        Dx, Dy = o23[0] - o54[0], o23[1] - o54[1]
        r = sp.sqrt(Dx**2 + Dy**2)
        cos_gamma = (d["l4"] ** 2 + r**2 - d["l3"] ** 2) / (2 * d["l4"] * r)
        return o54, Dx, Dy, r, cos_gamma

    def forward_expressions(self, d, s):
        import sympy as sp

        o54, Dx, Dy, r, cos_gamma = self._geometry(d, s)
        c5, s5 = sp.cos(d["beta5"]), sp.sin(d["beta5"])
        gamma = self.assembly_mode * sp.acos(cos_gamma)
        delta = sp.atan2(c5 * Dy - s5 * Dx, c5 * Dx + s5 * Dy)
        theta = d["beta5"] + delta - gamma
        a = d["l4"] - d["x4V"]
        xV = o54[0] + a * sp.cos(theta) + d["y4V"] * sp.sin(theta)
        yV = o54[1] + a * sp.sin(theta) - d["y4V"] * sp.cos(theta)
        if self.encoder == "none":
            return [xV, yV]
        return [xV, yV, delta - gamma - d["e54"]]        # theta - beta5 - e54

    def domain_expressions(self, d, s, v):
        _, _, _, r, cos_gamma = self._geometry(d, s)
        return [(cos_gamma, -1.0, 1.0), (r, 1e-9, np.inf)]

    # --------------------------------------------------------------- closed-form inverse
    def inverse_kinematics(self, d, V):
        """Carriage positions for spindle positions ``V`` (closed form).

        ``O54`` is where guide 5 meets the circle of radius ``|O54 V|`` around
        ``V``; then ``A`` follows, and ``O23`` is where guide 2 meets the circle
        of radius ``l3`` around ``A``.  Of each pair of intersections the
        machine works on the one nearer the start of the guide (each carriage
        trails the point it drives), which is the branch of the design's
        workspace.  A target whose solution does not return to it through the
        forward kinematics in this assembly mode is reported as unreachable.
        With the encoder, ``V`` may give its reading ``phi54`` (then it must be
        the one the machine reads there) or NaN (any reading).
        """
        x1P2, y1P2, x1P5, y1P5, beta2, beta5, l3, l4, x4V, y4V = d[:10]
        e2 = np.array([np.cos(beta2), np.sin(beta2)])
        e5 = np.array([np.cos(beta5), np.sin(beta5)])
        P2, P5 = np.array([x1P2, y1P2]), np.array([x1P5, y1P5])
        a = l4 - x4V
        V = np.asarray(V, float)
        xy = V[:, :2]
        with np.errstate(invalid="ignore"):
            s15 = _near_root(xy - P5, e5, np.hypot(a, y4V))
            o54 = P5 + s15[:, None] * e5
            rel = xy - o54
            theta = np.arctan2(rel[:, 1], rel[:, 0]) - np.arctan2(-y4V, a)
            A = o54 + l4 * np.stack([np.cos(theta), np.sin(theta)], axis=1)
            s12 = _near_root(A - P2, e2, l3)
            S = np.stack([s12, s15], axis=1)
            ok = np.isfinite(S).all(axis=1)
            back = self._code.forward(d, np.where(ok[:, None], S, 0.0))
            dom, low, high = self._code.domain(d, np.where(ok[:, None], S, 0.0), V)
            ok &= np.abs(back[:, :2] - xy).max(axis=1) <= 1e-6 * (1.0 + np.abs(xy).max(axis=1))
            if V.shape[1] > 2:                     # a NaN encoder target: any reading
                ok &= ~(np.abs(back[:, 2] - V[:, 2]) > 1e-9)
            ok &= ((dom >= low) & (dom <= high)).all(axis=1)
        if not ok.all():
            rows = np.flatnonzero(~ok)
            raise DomainError(
                f"{len(rows)} target(s) unreachable by {self.name} in assembly mode "
                f"{self.assembly_mode:+d}: rows {describe_rows(rows)}", rows)
        return S

    def initial_outputs(self, d, S):
        return self._code.forward(d, S)

    def plate_targets(self) -> np.ndarray:
        """The design's pin plate as targets ``(n, q)``: the encoder reading (if any) NaN."""
        # The target generators work on the two commanded outputs xV, yV.
        xy = pin_plate(SimpleNamespace(name=self.name, output_names=PLANE, design=self.design))
        return np.column_stack([xy] + [np.full(len(xy), np.nan)] * len(self.derived_outputs))

    # --------------------------------------------------------------- self-calibration
    def gauge_directions(self, d):
        """The 3 rigid motions of the whole machine in the plane (with the encoder; else none).

        Moving both guides rigidly (the estimated spindle positions move
        along) changes no carriage position and no arm angle: translations
        along x and y, and a rotation about the frame's origin.  The plain
        machine has no internal sensor to self-calibrate from, so none is
        named there (its results stay exactly those of the measured model).
        """
        if self.encoder == "none":
            return {}
        d = np.asarray(d, float)
        p = len(self.parameter_names)
        x2, y2, x5, y5 = d[:4]
        tx, ty, rot = np.zeros(p), np.zeros(p), np.zeros(p)
        tx[[0, 2]] = 1.0
        ty[[1, 3]] = 1.0
        rot[:6] = [-y2, x2, -y5, x5, 1.0, 1.0]
        return {"translation x": tx, "translation y": ty, "rotation": rot}

    def invariants(self, d):
        """What the encoder determines: arms, encoder offset, guide 2 relative to guide 5."""
        if self.encoder == "none":
            return {}
        x1P2, y1P2, x1P5, y1P5, beta2, beta5, l3, l4, _, _, e54 = np.asarray(d, float)
        w = np.array([x1P2 - x1P5, y1P2 - y1P5])
        c, s = np.cos(beta5), np.sin(beta5)
        return {"l3": (float(l3), "length"), "l4": (float(l4), "length"),
                "e54": (float(e54), "angle"),
                "beta2 - beta5": (float(beta2 - beta5), "angle"),
                "|P2-P5|": (float(np.hypot(*w)), "length"),
                "P2-P5 along guide 5": (float(c * w[0] + s * w[1]), "length"),
                "P2-P5 across guide 5": (float(c * w[1] - s * w[0]), "length")}

    # --------------------------------------------------------------- unmodelled errors
    # Used by mechcal.simulation to build a true machine that the model above
    # does not describe exactly.  ``machine`` is the dict draw_unmodelled returns
    # (plain numbers, written to the truth file); per guide/drive values are
    # keyed by the input name of its carriage: s12 = guide 2 (O23), s15 = guide 5 (O54).
    unmodelled_supported = ("guide_bow", "guide_wave", "drive_error", "joint_play")

    def error_axes(self):
        """The extended model's axes: both guides' straightness (lateral carriage coordinates) and both
        drives (:mod:`mechcal.mechanisms.trijoint_lateral`)."""
        from .trijoint_lateral import error_axes

        return error_axes(self)

    def guide_travel(self):
        """Travel range ``{s12: [lo, hi], s15: [lo, hi]}`` of the carriages over the
        design's pin plate, at the nominal dimensions (fixed for a design)."""
        if not isinstance(self.design.extras.get("pin_plate"), dict):
            raise UserError("guide bow needs the carriages' travel, taken over the design's pin "
                            "plate, but the design has no 'pin_plate' section", self.design.source)
        S = self.inverse(self.nominal, self.plate_targets())
        return {n: [float(S[:, j].min()), float(S[:, j].max())] for j, n in enumerate(self.input_names)}

    def draw_unmodelled(self, errors, rng) -> dict:
        """Signs and phases of the unmodelled errors of one machine.

        Always draws, in this order, the bow sign of each guide (+-1), the
        waviness phase of each guide and the drive-error phase of each drive
        (uniform in [0, 2 pi)), so that switching one error on or off leaves
        the others of the same seed unchanged.
        """
        sign = rng.choice((-1.0, 1.0), 2)
        wave_phase = rng.uniform(0.0, 2 * np.pi, 2)
        drive_phase = rng.uniform(0.0, 2 * np.pi, 2)
        names = self.input_names
        return {
            "guide_bow": float(errors.guide_bow),
            "guide_wave": float(errors.guide_wave),
            "guide_wave_pitch": float(errors.guide_wave_pitch),
            "drive_error": float(errors.drive_error),
            "drive_pitch": float(errors.drive_pitch),
            "bow_travel": self.guide_travel() if errors.guide_bow else None,
            "bow_sign": {n: float(v) for n, v in zip(names, sign)},
            "wave_phase": {n: float(v) for n, v in zip(names, wave_phase)},
            "drive_phase": {n: float(v) for n, v in zip(names, drive_phase)},
        }

    def draw_joint_play(self, errors, n, rng) -> np.ndarray:
        """Spindle displacements ``(n, 2)``, uniform in a disc of radius ``errors.joint_play``."""
        radius = errors.joint_play * np.sqrt(rng.uniform(0.0, 1.0, int(n)))
        angle = rng.uniform(0.0, 2 * np.pi, int(n))
        return np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])

    def guide_deviation(self, S, machine) -> np.ndarray:
        """Deviation ``(n, 2)`` of carriages 2 and 5 from their straight guides at travel ``S``.

        Perpendicular to the guide, positive to the left of its direction
        (``(-sin beta, cos beta)``)::

            bow_sign * guide_bow * sin(pi (s - lo) / (hi - lo))          (bow over travel [lo, hi])
          + guide_wave * sin(2 pi s / guide_wave_pitch + wave_phase)     (waviness)
        """
        S = np.asarray(S, float)
        names = self.input_names
        dev = np.zeros_like(S)
        if machine.get("guide_bow"):
            lo, hi = (np.array([machine["bow_travel"][n][k] for n in names]) for k in (0, 1))
            sign = np.array([machine["bow_sign"][n] for n in names])
            dev += sign * machine["guide_bow"] * np.sin(np.pi * (S - lo) / (hi - lo))
        if machine.get("guide_wave"):
            phase = np.array([machine["wave_phase"][n] for n in names])
            dev += machine["guide_wave"] * np.sin(2 * np.pi * S / machine["guide_wave_pitch"] + phase)
        return dev

    def drive_deviation(self, S, machine) -> np.ndarray:
        """True minus encoder position ``(n, 2)`` of each carriage at true travel ``S``:
        ``drive_error * sin(2 pi s / drive_pitch + drive_phase)``."""
        S = np.asarray(S, float)
        if not machine.get("drive_error"):
            return np.zeros_like(S)
        phase = np.array([machine["drive_phase"][n] for n in self.input_names])
        return machine["drive_error"] * np.sin(2 * np.pi * S / machine["drive_pitch"] + phase)

    def encoder_readings(self, S, machine) -> np.ndarray:
        """Encoder readings of carriages at true travel ``S``: ``S - drive_deviation(S)``."""
        return np.asarray(S, float) - self.drive_deviation(S, machine)

    def forward_unmodelled(self, d, S, machine, play=None) -> np.ndarray:
        """Spindle positions ``(n, 2)`` of the true machine at true carriage travel ``S``
        (with the encoder ``(n, 3)``: and its reading).

        The carriage points ``O23``, ``O54`` leave their straight guides by
        :meth:`guide_deviation`; the arms then close the loop exactly as in
        the model, and ``play`` ``(n, 2)`` (if given) displaces the spindle.
        NaN where the loop does not close.
        """
        d, S, _ = self._check(d, S)
        x1P2, y1P2, x1P5, y1P5, beta2, beta5, l3, l4, x4V, y4V = d[:10]
        dev = self.guide_deviation(S, machine)
        o23 = _on_guide((x1P2, y1P2), beta2, S[:, 0], dev[:, 0])
        o54 = _on_guide((x1P5, y1P5), beta5, S[:, 1], dev[:, 1])
        D = o23 - o54
        r = np.hypot(D[:, 0], D[:, 1])
        with np.errstate(invalid="ignore", divide="ignore"):
            gamma = self.assembly_mode * np.arccos((l4**2 + r**2 - l3**2) / (2 * l4 * r))
        theta = np.arctan2(D[:, 1], D[:, 0]) - gamma       # = beta5 + delta - gamma
        a = l4 - x4V
        V = np.column_stack([o54[:, 0] + a * np.cos(theta) + y4V * np.sin(theta),
                             o54[:, 1] + a * np.sin(theta) - y4V * np.cos(theta)])
        if play is not None:
            play = np.asarray(play, float)
            if play.shape != V.shape:
                raise ValueError(f"play: expected shape {V.shape}, got {play.shape}")
            V = V + play
        if self.encoder == "none":
            return V
        # The encoder reads arm 4 against carriage 5, which the guide deviation only shifts.
        c5, s5 = np.cos(beta5), np.sin(beta5)
        delta = np.arctan2(c5 * D[:, 1] - s5 * D[:, 0], c5 * D[:, 0] + s5 * D[:, 1])
        return np.column_stack([V, delta - gamma - d[10]])


def _on_guide(start, beta, s, deviation):
    """Points ``start + s e + deviation n`` with ``e = (cos, sin) beta``, ``n = (-sin, cos) beta``."""
    c, sn = np.cos(beta), np.sin(beta)
    return np.column_stack([start[0] + s * c - deviation * sn, start[1] + s * sn + deviation * c])


def _near_root(w, e, radius):
    """The smaller ``t`` with ``|w - t e| = radius`` (NaN where the line misses the circle)."""
    we = w @ e
    return we - np.sqrt(we**2 - np.einsum("ij,ij->i", w, w) + radius**2)


@hookimpl
def mechcal_register(registry):
    registry.add_mechanism(Trijoint900H)
