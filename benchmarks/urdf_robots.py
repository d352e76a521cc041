"""Robots for the urdf benchmarks (not a benchmark): the example arm, a humanoid-like arm, helpers.

* ``arm6``: ``examples/urdf_arm/arm6.urdf``, a six-axis industrial arm whose axes 2, 3 and 4 are
  parallel (they all turn about the y axis of their frames).
* ``humanoid9``: :data:`HUMANOID9`, written here for the benchmarks (not a real product): a pelvis, a
  2-joint torso (yaw, pitch) and a 7-joint left arm (shoulder pitch, roll, yaw, elbow, wrist yaw,
  pitch, roll) to a hand with a tool frame, fixed joints between, lengths of a human-sized robot.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ARM6 = ROOT / "examples" / "urdf_arm" / "arm6.urdf"


def _joint(name, kind, parent, child, xyz, rpy, axis=None, limit=None):
    lines = [f'  <joint name="{name}" type="{kind}">', f'    <parent link="{parent}"/>',
             f'    <child link="{child}"/>', f'    <origin xyz="{xyz}" rpy="{rpy}"/>']
    if axis:
        lines.append(f'    <axis xyz="{axis}"/>')
    if limit:
        lines.append(f'    <limit lower="{limit[0]}" upper="{limit[1]}" effort="50" velocity="2"/>')
    return "\n".join(lines + ["  </joint>"])


_HUMANOID_JOINTS = [
    ("pelvis_to_base", "fixed", "pelvis", "torso_base", "0 0 0.08", "0 0 0", None, None),
    ("torso_yaw", "revolute", "torso_base", "torso_1", "0 0 0.07", "0 0 0", "0 0 1", (-1.3, 1.3)),
    ("torso_pitch", "revolute", "torso_1", "torso_2", "0 0 0.02", "0 0 0", "0 1 0", (-0.2, 0.8)),
    ("torso_to_chest", "fixed", "torso_2", "chest", "0 0 0.30", "0 0 0", None, None),
    ("l_shoulder_pitch", "revolute", "chest", "l_shoulder_1", "0 0.16 0.11", "0 0 0", "0 1 0",
     (-2.0, 1.2)),
    ("l_shoulder_roll", "revolute", "l_shoulder_1", "l_shoulder_2", "0.01 0.05 -0.02", "0 0 0", "1 0 0",
     (-0.2, 2.4)),
    ("l_shoulder_yaw", "revolute", "l_shoulder_2", "l_upper_arm", "0 0.02 -0.12", "0 0 0", "0 0 1",
     (-2.0, 2.0)),
    ("l_elbow", "revolute", "l_upper_arm", "l_forearm", "0.02 0 -0.16", "0 0 0", "0 1 0", (-2.2, 0.0)),
    ("l_wrist_yaw", "revolute", "l_forearm", "l_wrist_1", "-0.02 0 -0.11", "0 0 0", "0 0 1", (-2.0, 2.0)),
    ("l_wrist_pitch", "revolute", "l_wrist_1", "l_wrist_2", "0 0 -0.15", "0 0 0", "0 1 0", (-1.3, 1.3)),
    ("l_wrist_roll", "revolute", "l_wrist_2", "l_hand", "0 0 -0.03", "0 0 0", "1 0 0", (-0.6, 0.6)),
    ("l_hand_to_tool", "fixed", "l_hand", "l_tool", "0 0 -0.09", "3.141592653589793 0 0", None, None),
]
_HUMANOID_LINKS = ["pelvis", "torso_base", "torso_1", "torso_2", "chest", "l_shoulder_1", "l_shoulder_2",
                   "l_upper_arm", "l_forearm", "l_wrist_1", "l_wrist_2", "l_hand", "l_tool"]
#: A humanoid-like robot's torso and left arm (URDF text, written for these benchmarks).
HUMANOID9 = ('<?xml version="1.0"?>\n<!-- A humanoid-like torso and left arm for mechcal\'s benchmarks '
             '(not a real product); m, rad. -->\n<robot name="mechcal_humanoid9">\n'
             + "\n".join(f'  <link name="{n}"/>' for n in _HUMANOID_LINKS) + "\n"
             + "\n".join(_joint(*j) for j in _HUMANOID_JOINTS) + "\n</robot>\n")

#: name: (how to write the file, chain options)
ROBOTS = {
    "arm6": (lambda folder: ARM6, {"base": "base_link", "tip": "tool0"}),
    "humanoid9": (lambda folder: _write(folder, "humanoid9.urdf", HUMANOID9),
                  {"base": "pelvis", "tip": "l_tool"}),
}


def _write(folder, name, text) -> Path:
    path = Path(folder) / name
    path.write_text(text, encoding="utf-8")
    return path


def robot_path(name, folder) -> tuple:
    """``(path of the URDF, chain options)`` of the robot ``name`` (written into ``folder`` if needed)."""
    make, options = ROBOTS[name]
    return make(folder), dict(options)


def load(path, **options):
    import mechcal

    return mechcal.load_mechanism("urdf", str(path), **options)


def frame_names(mech) -> set:
    return set(mech.frames.parameter_names)


def cli(*args, cwd) -> subprocess.CompletedProcess:
    """``mechcal ARGS`` in a subprocess, this checkout first on the path."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "mechcal.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=1800)


def exported_points(urdf_path, frames_path, input_names, S):
    """Points (and tool rotations) of an exported URDF loaded by yourdfpy, its frames file applied."""
    import yaml
    import yourdfpy

    from mechcal.core.rotations import rpy_to_matrix

    fr = yaml.safe_load(Path(frames_path).read_text())
    T0 = np.eye(4)
    T0[:3, :3] = rpy_to_matrix(*fr["base_frame"]["rpy"])
    T0[:3, 3] = fr["base_frame"]["xyz"]
    points = fr["markers"] if "markers" in fr else [fr["tool_point"]]
    urdf = yourdfpy.URDF.load(str(urdf_path), build_scene_graph=True, load_meshes=False)
    out, rot = [], []
    for s in S:
        cfg = dict(zip(input_names, s))
        urdf.update_cfg({n: cfg.get(n, 0.0) for n in urdf.actuated_joint_names})
        T = T0 @ urdf.get_transform(fr["tip"], fr["base_frame"]["link"])
        out.append(np.concatenate([T[:3, :3] @ np.asarray(t) + T[:3, 3] for t in points]))
        rot.append(T[:3, :3] @ (rpy_to_matrix(*fr["tool_rpy"]) if "tool_rpy" in fr else np.eye(3)))
    return np.array(out), np.array(rot)
