"""URDFs written for the urdf tests (not a test module): the example arm and small synthetic chains."""

from __future__ import annotations

from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "urdf_arm"
ARM = EXAMPLE / "arm6.urdf"
ARM_OPTIONS = {"base": "base_link", "tip": "tool0"}


def joint(name, kind, parent, child, xyz="0 0 0", rpy="0 0 0", axis=None, limit=None, extra=""):
    """One ``<joint>`` element as text."""
    parts = [f'  <joint name="{name}" type="{kind}">', f'    <parent link="{parent}"/>',
             f'    <child link="{child}"/>']
    if xyz is not None:
        parts.append(f'    <origin xyz="{xyz}" rpy="{rpy}"/>')
    if axis is not None:
        parts.append(f'    <axis xyz="{axis}"/>')
    if limit is not None:
        parts.append(f'    <limit lower="{limit[0]}" upper="{limit[1]}" effort="10" velocity="1"/>')
    if extra:
        parts.append(f"    {extra}")
    parts.append("  </joint>")
    return "\n".join(parts)


def robot(links, joints, name="test_robot", head='<?xml version="1.0"?>\n'):
    """A URDF document of ``links`` (names) and ``joints`` (texts of :func:`joint`)."""
    body = "\n".join([f'  <link name="{n}"/>' for n in links] + list(joints))
    return f'{head}<robot name="{name}">\n{body}\n</robot>\n'


def mixed_chain() -> str:
    """A chain with every kind of joint: revolute, prismatic, continuous, fixed joints between and after,
    axes that are no coordinate axis (normalised), origins with rpy near the gimbal lock, limits; and
    a branch off the chain (with a mimic joint the chain does not touch)."""
    r = 1 / np.sqrt(3)
    joints = [
        joint("mount", "fixed", "world", "base", xyz="0.1 -0.2 0.05", rpy="0.1 0.2 0.3"),
        joint("j1", "revolute", "base", "l1", xyz="0 0 0.3", rpy="0 0 0", axis="0 0 1", limit=(-2.5, 2.5)),
        joint("j2", "prismatic", "l1", "l2", xyz="0.05 0.02 0.1", rpy="0.3 -0.2 0.1", axis=f"{r} {r} {r}",
              limit=(-0.2, 0.4)),
        joint("bracket", "fixed", "l2", "l2b", xyz="0.1 0 0", rpy="0 1.5707963267948966 0"),
        joint("j3", "revolute", "l2b", "l3", xyz="0.2 0.01 -0.03", rpy="1.2 1.5707 -0.4", axis="0 1 0",
              limit=(-1.5, 1.5)),
        joint("j4", "continuous", "l3", "l4", xyz="0 0.15 0", rpy="-0.5 0.1 2.9", axis="0.6 0 -0.8"),
        joint("flange", "fixed", "l4", "tool", xyz="0.01 0.02 0.08", rpy="0 0 1.5707963267948966"),
        joint("side", "revolute", "l1", "side_link", xyz="0 0.1 0", axis="1 0 0", limit=(-1, 1)),
        joint("side_mimic", "revolute", "side_link", "side_tip", xyz="0 0.1 0", axis="1 0 0", limit=(-1, 1),
              extra='<mimic joint="side" multiplier="2"/>'),
    ]
    links = ["world", "base", "l1", "l2", "l2b", "l3", "l4", "tool", "side_link", "side_tip"]
    return robot(links, joints)


def write(tmp_path, text, name="robot.urdf") -> Path:
    path = Path(tmp_path) / name
    path.write_text(text, encoding="utf-8")
    return path


def with_values(mech, values: dict):
    """The mechanism's nominal with some parameters set by name."""
    d = mech.nominal.copy()
    for k, v in values.items():
        d[mech.parameter_names.index(k)] = v
    return d


def yourdfpy_points(path, mech, d, S, base, tip):
    """Points (and tool rotations) by yourdfpy's forward kinematics of the URDF at ``path``, with the
    base frame and measured points of ``d`` applied by hand (independent of mechcal's chain)."""
    import yourdfpy

    from mechcal.core.rotations import rpy_to_matrix

    p = dict(zip(mech.parameter_names, d))
    Tb = np.eye(4)
    Tb[:3, :3] = rpy_to_matrix(p["base_rx"], p["base_ry"], p["base_rz"])
    Tb[:3, 3] = p["base_x"], p["base_y"], p["base_z"]
    urdf = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    points = [[p[n] for n in names] for names in mech.point_parameters]
    out, rot = [], []
    for s in S:
        cfg = dict(zip(mech.input_names, s))
        urdf.update_cfg({n: cfg.get(n, 0.0) for n in urdf.actuated_joint_names})
        T = Tb @ urdf.get_transform(tip, base)
        out.append(np.concatenate([T[:3, :3] @ np.asarray(t) + T[:3, 3] for t in points]))
        rot.append(T[:3, :3])
    return np.array(out), np.array(rot)
