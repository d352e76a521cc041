"""A ``urdf`` calibration exported to the robot's own URDF (``mechcal export --format urdf``).

For each movable joint ``J`` of the chain, the calibrated origin is
``Trans(xyz + (J_x, J_y, J_z)) Rz(J_rz) Ry(J_ry) Rx(J_rx) R(rpy)`` with the
zero offset folded in exactly: a revolute (continuous) joint's turns the
origin about the joint's axis, ``R <- R Rot(axis, J_offset)`` (it commutes with
the joint's own turn), a prismatic joint's shifts it along the axis,
``xyz <- xyz + J_offset R axis``.  The new ``rpy`` reproduces ``R`` to rounding
(:func:`mechcal.core.rotations.matrix_to_rpy`).  Nothing else of the URDF
changes (:mod:`mechcal.io.urdf_write`).

The base frame (where ``base`` stands in the measuring instrument's frame) and
the measured points (on ``tip``) are no part of the robot: they go to
``FILE.frames.yaml`` beside it, and into the URDF's header comment.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..core.rotations import axis_angle_matrix, matrix_to_rpy, rpy_to_matrix
from ..errors import UserError
from ..io.urdf_write import edited_urdf, frames_yaml, numbers

__all__ = ["calibrated_origins", "urdf_export", "frames_record"]


def calibrated_origins(mechanism, d) -> dict:
    """``{joint: (xyz, rpy)}``: the calibrated ``<origin>`` of each movable joint (m, rad)."""
    p = dict(zip(mechanism.parameter_names, np.asarray(d, float)))
    out = {}
    for j in mechanism.chain.joints:
        J = j.name
        xyz = j.origin[:3, 3] + np.array([p[f"{J}_x"], p[f"{J}_y"], p[f"{J}_z"]])
        R = rpy_to_matrix(p[f"{J}_rx"], p[f"{J}_ry"], p[f"{J}_rz"]) @ j.origin[:3, :3]
        if j.kind == "R":
            R = R @ axis_angle_matrix(j.axis, p[f"{J}_offset"])
        else:
            xyz = xyz + p[f"{J}_offset"] * (R @ j.axis)
        out[J] = (tuple(float(v) for v in xyz), matrix_to_rpy(R))
    return out


def frames_record(mechanism, d) -> dict:
    """The base frame and the measured points of the calibrated model (m, rad), as YAML-ready data."""
    p = dict(zip(mechanism.parameter_names, np.asarray(d, float)))
    chain = mechanism.chain
    base = {"link": chain.base, "xyz": [p["base_x"], p["base_y"], p["base_z"]],
            "rpy": [p["base_rx"], p["base_ry"], p["base_rz"]]}
    points = [[p[n] for n in names] for names in mechanism.point_parameters]
    out = {"robot": mechanism.document.root.get("name"), "units": {"length": "m", "angle": "rad"},
           "base_frame": base, "tip": chain.tip}
    if len(points) == 1:
        out["tool_point"] = points[0]
        if mechanism.measure == "pose":
            out["tool_rpy"] = [p["tool_rx"], p["tool_ry"], p["tool_rz"]]
    else:
        out["markers"] = points
    return _floats(out)


def _floats(value):
    if isinstance(value, dict):
        return {k: _floats(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_floats(v) for v in value]
    return float(value) + 0.0 if isinstance(value, (float, np.floating)) else value


def urdf_export(loaded, output, source: str) -> list:
    """``[(path, bytes)]``: the calibrated URDF at ``output`` and its frames file (``.frames.yaml``)."""
    mech = loaded.mechanism
    record = mech.urdf
    out = Path(output)
    recorded = record.get("path")
    if recorded and out.exists() and Path(recorded).exists() and os.path.samefile(out, recorded):
        raise UserError("names the URDF the results were calibrated from: refusing to replace the robot's "
                        "own description (write the calibrated one beside it)", str(out), key="--output")
    frames_path = out.with_suffix(".frames.yaml")
    if frames_path == out:
        raise UserError("the output needs a suffix other than .yaml (e.g. robot_calibrated.urdf)", str(out),
                        key="--output")
    frames = frames_record(mech, loaded.d)
    base, tip = frames["base_frame"], frames["tip"]
    where = "markers" if "markers" in frames else "tool_point"
    points = frames[where] if where == "markers" else [frames[where]]
    header = [source,
              f"calibrated from {record.get('source', 'the recorded URDF')} (sha256 "
              f"{str(record.get('sha256', ''))[:16]}): the <origin> of the joints "
              f"{', '.join(j.name for j in mech.chain.joints)} (xyz m, rpy rad; zero offsets folded in)",
              f"base frame: {base['link']} stands in the measuring instrument's frame at xyz "
              f"{numbers(base['xyz'])} rpy {numbers(base['rpy'])}",
              f"measured point(s) on {tip} (m): " + "; ".join(numbers(t) for t in points)
              + (f", tool frame rpy {numbers(frames['tool_rpy'])}" if "tool_rpy" in frames else ""),
              f"the same in {frames_path.name}"]
    xml = edited_urdf(record["text"], calibrated_origins(mech, loaded.d), header, str(loaded.stored.path))
    comments = [source, f"frames of {out.name}: T_instrument_base = Trans(xyz) Rz(yaw) Ry(pitch) Rx(roll) "
                        f"with rpy = [roll, pitch, yaw]; points in the frame of the tip link (m)"]
    return [(out, xml), (frames_path, frames_yaml(frames, comments))]
