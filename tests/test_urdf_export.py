"""mechcal export --format urdf of a urdf calibration: the robot's own file, its origins calibrated."""

from __future__ import annotations

import shutil
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from _urdf_util import ARM, EXAMPLE, joint, mixed_chain, robot, write

from mechcal.core.rotations import rpy_to_matrix


def load(path, **options):
    import mechcal

    return mechcal.load_mechanism("urdf", path, **options)


def perturbed(mech, seed):
    """Corrections of some mm and mrad, offsets included, base frame and points far from zero."""
    rng = np.random.default_rng(seed)
    kinds = np.array(mech.parameter_kinds)
    d = mech.nominal + np.where(kinds == "length", 3e-3, 5e-3) * rng.uniform(-1, 1, kinds.size)
    p = dict(zip(mech.parameter_names, d))
    p.update(base_x=0.8, base_y=-0.4, base_z=0.2, base_rz=1.9, base_ry=0.2, base_rx=-0.1)
    for names in mech.point_parameters:
        p.update(zip(names, rng.uniform(-0.1, 0.1, 3)))
    return np.array([p[n] for n in mech.parameter_names])


def export(mech, d, out):
    from mechcal.results.urdf_export import urdf_export

    loaded = SimpleNamespace(mechanism=mech, d=d, stored=SimpleNamespace(path="results.nc"))
    files = urdf_export(loaded, out, "mechcal test export")
    for path, data in files:
        path.write_bytes(data)
    return files


def exported_points(path, frames_path, mech, S):
    """The measured points (and tool rotation) of the exported URDF loaded by yourdfpy, with its frames."""
    import yourdfpy

    fr = yaml.safe_load(frames_path.read_text())
    T0 = np.eye(4)
    T0[:3, :3] = rpy_to_matrix(*fr["base_frame"]["rpy"])
    T0[:3, 3] = fr["base_frame"]["xyz"]
    points = fr["markers"] if "markers" in fr else [fr["tool_point"]]
    urdf = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    out, rot = [], []
    for s in S:
        cfg = dict(zip(mech.input_names, s))
        urdf.update_cfg({n: cfg.get(n, 0.0) for n in urdf.actuated_joint_names})
        T = T0 @ urdf.get_transform(fr["tip"], fr["base_frame"]["link"])
        out.append(np.concatenate([T[:3, :3] @ np.asarray(t) + T[:3, 3] for t in points]))
        rot.append(T[:3, :3] @ (rpy_to_matrix(*fr["tool_rpy"]) if "tool_rpy" in fr else np.eye(3)))
    return np.array(out), np.array(rot)


def canonical_without(text: bytes, joints, header=None):
    """``(comments around <robot>, canonical XML of <robot>)``: comments kept, the origins' xyz and rpy
    of ``joints`` removed, and without the comment holding ``header`` (the export's own)."""
    from lxml import etree

    root = etree.fromstring(text, etree.XMLParser(remove_comments=False, resolve_entities=False))
    siblings = [*reversed(list(root.itersiblings(preceding=True))), *root.itersiblings()]
    around = [n.text for n in siblings if header is None or header not in n.text]
    assert len(around) == len(siblings) - (header is not None)
    for j in root.findall("joint"):
        if j.get("name") in joints:
            origin = j.find("origin")
            origin.attrib.pop("xyz", None)
            origin.attrib.pop("rpy", None)
    return around, etree.tostring(root, method="c14n2", with_comments=True).decode()


@pytest.mark.parametrize("case", ["arm_markers", "mixed", "mixed_pose"])
def test_exported_urdf_reproduces_the_calibrated_points(case, tmp_path):
    path = write(tmp_path, mixed_chain()) if case.startswith("mixed") else ARM
    options = {"arm_markers": {"base": "base_link", "tip": "tool0", "markers": 3},
               "mixed": {"base": "world", "tip": "tool"},
               "mixed_pose": {"base": "base", "tip": "tool", "measure": "pose"}}[case]
    mech = load(path, **options)
    d = perturbed(mech, 1)
    (out, xml), (frames, _) = export(mech, d, tmp_path / "calibrated.urdf")
    assert frames == tmp_path / "calibrated.frames.yaml"
    S = mech.random_inputs(30, np.random.default_rng(2))
    V = mech.forward(d, S)
    points, rotations = exported_points(out, frames, mech, S)
    k = 3 * len(mech.point_parameters)
    assert np.abs(points - V[:, :k]).max() <= 1e-9
    if mech.measure == "pose":
        from mechcal.core.rotations import rotvec_to_matrix

        assert np.abs(rotations - rotvec_to_matrix(*V[:, 3:].T)).max() <= 1e-9
    # zero offsets are folded in: the exported URDF's joints take the encoders' readings as they are
    assert max(abs(v) for n, v in zip(mech.parameter_names, d) if n.endswith("_offset")) > 1e-3


def test_everything_else_of_the_urdf_is_kept(tmp_path):
    """Equal canonical XML (comments, transmissions, gazebo, attribute order) outside the changed origins."""
    mech = load(ARM, base="base_link", tip="tool0")
    d = perturbed(mech, 3)
    (out, xml), _ = export(mech, d, tmp_path / "arm_cal.urdf")
    joints = set(mech.input_names)
    ours = canonical_without(xml, joints, "mechcal test export")
    assert ours == canonical_without(ARM.read_bytes(), joints)
    text = xml.decode()
    assert text.startswith('<?xml version="1.0"?>\n<!-- A six-axis industrial arm')
    for kept in ("<transmission name=\"joint_2_transmission\">", "<gazebo reference=\"flange\">",
                 "<!-- axes 2, 3, 4 are parallel", '<origin xyz="0 0 0.07" rpy="0 0 0"/>'):
        assert kept in text
    assert "base frame: base_link stands in the measuring instrument's frame at xyz 0.8 -0.4 0.2" in text


def test_a_joint_without_origin_gets_one(tmp_path):
    path = write(tmp_path, robot(["a", "b", "c"], [
        joint("j1", "revolute", "a", "b", xyz=None, axis="0 0 1", limit=(-1, 1)),
        joint("j2", "prismatic", "b", "c", xyz="0.1 0 0", axis="0 1 0", limit=(0, 1))]))
    mech = load(path, base="a", tip="c")
    d = perturbed(mech, 5)
    (out, xml), (frames, _) = export(mech, d, tmp_path / "out.urdf")
    assert xml.decode().count("<origin ") == 2
    S = mech.random_inputs(10, np.random.default_rng(1))
    assert np.abs(exported_points(out, frames, mech, S)[0] - mech.forward(d, S)).max() <= 1e-9


def test_export_of_a_calibration_through_the_command_line(tmp_path, cli):
    """mechcal run on the example, export: the files written, -o naming the URDF refused."""
    import mechcal

    for name in ("arm6.urdf", "pipeline.yaml", "calibration.csv", "validation.csv"):
        shutil.copyfile(EXAMPLE / name, tmp_path / name)
    res = cli("run", "pipeline.yaml", "--no-report", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    (tmp_path / "moved").mkdir()
    shutil.move(tmp_path / "arm6.urdf", tmp_path / "moved" / "arm6.urdf")      # results carry the text
    res = cli("export", "results", "-f", "urdf", "-o", "calibrated.urdf", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "Wrote calibrated.urdf and calibrated.frames.yaml" in res.stdout
    loaded = mechcal.load_results(tmp_path / "results")
    mech = loaded.mechanism
    S = loaded.calibration_inputs
    points, _ = exported_points(tmp_path / "calibrated.urdf", tmp_path / "calibrated.frames.yaml", mech, S)
    assert np.abs(points - mech.forward(loaded.d, S)).max() <= 1e-9
    frames = yaml.safe_load((tmp_path / "calibrated.frames.yaml").read_text())
    assert frames["tip"] == "tool0" and len(frames["markers"]) == 3
    shutil.move(tmp_path / "moved" / "arm6.urdf", tmp_path / "arm6.urdf")
    before = (tmp_path / "arm6.urdf").read_bytes()
    res = cli("export", "results", "-f", "urdf", "-o", "arm6.urdf", cwd=tmp_path)
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.startswith("mechcal: error: arm6.urdf: --output: names the URDF the results were")
    assert len(res.stderr.strip().splitlines()) == 1
    assert (tmp_path / "arm6.urdf").read_bytes() == before and not (tmp_path / "arm6.frames.yaml").exists()
