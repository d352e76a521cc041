"""Bad input of the urdf mechanism through the real command line: one line, exit 2, nothing written.

Each case writes a URDF (and, where the data matter, a pipeline and a data
file) into a fresh folder, breaks one thing and runs ``mechcal plugins --check
urdf --design ...`` or ``mechcal validate``.  Checked for every case: exit
status 2, exactly one line on stderr starting ``mechcal: error: `` with the
expected words (the file, the key or line, what is wrong), nothing on stdout,
no traceback, the folder unchanged.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from _urdf_util import ARM, ARM_OPTIONS, joint, robot

CHAIN = ["base_link", "l1", "l2", "tool0"]


def chain(*joints, links=CHAIN, head='<?xml version="1.0"?>\n'):
    return robot(links, joints, head=head)


GOOD = [joint("j1", "revolute", "base_link", "l1", xyz="0 0 0.2", axis="0 0 1", limit=(-2, 2)),
        joint("j2", "revolute", "l1", "l2", xyz="0.3 0 0", axis="0 1 0", limit=(-2, 2)),
        joint("j3", "fixed", "l2", "tool0", xyz="0.1 0 0")]


def swap(k, replacement):
    js = list(GOOD)
    js[k] = replacement
    return chain(*js)


#: name -> (URDF text or bytes, options, expected words in the one line)
URDF_CASES = {
    "not well-formed": ('<robot name="r"><link name="a"></robot>', {},
                        ["robot.urdf: line 1", "not well-formed XML"]),
    "empty file": ("", {}, ["robot.urdf", "not well-formed XML"]),
    "a DTD": ('<?xml version="1.0"?>\n<!DOCTYPE robot [<!ENTITY a "0 0 1">]>\n<robot name="r"/>\n', {},
              ["robot.urdf", "DOCTYPE"]),
    "an entity": ('<robot name="r"><link name="&lol;"/></robot>', {}, ["robot.urdf: line 1", "Entity 'lol'"]),
    "billion laughs": ('<?xml version="1.0"?>\n<!DOCTYPE lolz [<!ENTITY lol "lol">'
                       '<!ENTITY lol2 "&lol;&lol;&lol;">]>\n<robot name="&lol2;"/>\n', {}, ["DOCTYPE"]),
    "a xacro file": ('<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">\n'
                     '<xacro:property name="a" value="1"/>\n</robot>', {}, ["robot.urdf: line 2", "xacro"]),
    "a xacro expression": (chain(joint("j1", "revolute", "base_link", "l1", xyz="0 0 ${h}", axis="0 0 1")),
                           {}, ["xacro", "${...}"]),
    "not a robot": ('<?xml version="1.0"?>\n<sdf version="1.6"/>\n', {}, ["root element is <sdf>"]),
    "not UTF-8": (b'<robot name="\xe9"/>', {}, ["robot.urdf", "not UTF-8"]),
    "over 10 MB": ("<robot name='big'>" + "<!-- padding -->" * 700_000 + "</robot>", {},
                   ["robot.urdf", "larger than the 10 MiB mechcal reads"]),
    "a joint without parent": (chain(GOOD[0].replace('    <parent link="base_link"/>\n', ""), *GOOD[1:]),
                               {}, ["yourdfpy cannot read this URDF"]),
    "base is no link": (chain(*GOOD), {"base": "base"}, ["--option base", "'base' is no link", "base_link"]),
    "tip is no link": (chain(*GOOD), {"tip": "tool"}, ["--option tip", "'tool' is no link", "tool0"]),
    "tip not below base": (chain(*GOOD), {"base": "l2", "tip": "l1"}, ["--option tip", "is not below base"]),
    "a mimic joint": (swap(1, joint("j2", "revolute", "l1", "l2", axis="0 1 0", limit=(-1, 1),
                                    extra='<mimic joint="j1"/>')), {},
                      ["joint 'j2' mimics 'j1'", "not supported"]),
    "a closed loop": (chain(*GOOD, joint("back", "fixed", "base_link", "l2")), {},
                      ["link 'l2' is the child of joints", "closed loop, not supported"]),
    "a floating joint": (swap(1, joint("j2", "floating", "l1", "l2")), {}, ["joint 'j2' is 'floating'"]),
    "a planar joint": (swap(0, joint("j1", "planar", "base_link", "l1", axis="0 0 1")), {},
                       ["joint 'j1' is 'planar'"]),
    "a zero axis": (swap(0, joint("j1", "revolute", "base_link", "l1", axis="0 0 0", limit=(-1, 1))), {},
                    ["joint 'j1': its <axis> is not a direction"]),
    "a joint named base": (swap(0, joint("base", "revolute", "base_link", "l1", axis="0 0 1")), {},
                           ["joint 'base': its parameter 'base_x' collides with the base frame"]),
    "a joint named tool": (swap(1, joint("tool", "revolute", "l1", "l2", axis="0 0 1")), {},
                           ["joint 'tool': its parameter 'tool_x' collides with a measured point"]),
    "a joint named x": (swap(0, joint("x", "revolute", "base_link", "l1", axis="0 0 1")), {},
                        ["joint 'x': its name collides with an output"]),
    "a joint named pose": (swap(0, joint("pose", "revolute", "base_link", "l1", axis="0 0 1")), {},
                           ["joint 'pose': its name collides with a column of the data files"]),
    "a joint named roll": (swap(0, joint("roll", "revolute", "base_link", "l1", axis="0 0 1")), {},
                           ["joint 'roll'", "collides"]),
    "a joint named shape": (swap(0, joint("shape", "revolute", "base_link", "l1", axis="0 0 1")), {},
                            ["joint 'shape'", "mechcal's generated code"]),
    "joints a and a_x": (chain(joint("a", "revolute", "base_link", "l1", axis="0 0 1"),
                               joint("a_x", "revolute", "l1", "l2", axis="0 0 1"), GOOD[2]), {},
                         ["joint 'a_x': its name collides with a parameter of joint 'a'"]),
    "joints named apart": (chain(joint("a", "revolute", "base_link", "l1", axis="0 0 1"),
                                 joint("a_y_x", "revolute", "l1", "l2", axis="0 0 1"), GOOD[2]), {}, None),
    "a joint name with a dash": (swap(0, joint("joint-1", "revolute", "base_link", "l1", axis="0 0 1")), {},
                                 ["joint 'joint-1': its name is not an identifier"]),
    "a joint declared twice": (chain(*GOOD, GOOD[0]), {}, ["joint 'j1' is declared twice"]),
    "no movable joint": (chain(joint("f", "fixed", "base_link", "tool0"), links=["base_link", "tool0"]), {},
                         ["no revolute, continuous or prismatic joint"]),
    "markers: 0": (chain(*GOOD), {"markers": "0"}, ["--option markers", ">= 1"]),
    "markers: many": (chain(*GOOD), {"markers": "100000"}, ["--option markers", "<= 64"]),
    "pose with markers": (chain(*GOOD), {"markers": "2", "measure": "pose"},
                          ["measure: pose needs markers: 1"]),
    "marker points the same": (chain(*GOOD), {"markers": "2", "marker_points": "[[0,0,0.1],[0,0,0.1]]"},
                               ["points 1 and 2 are the same"]),
    "an unknown option": (chain(*GOOD), {"colour": "red"}, ["--option colour", "unknown key 'colour'"]),
}


def fingerprint(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def one_error(res, folder, before, words):
    assert res.returncode == 2, (res.returncode, res.stdout[-500:], res.stderr)
    assert res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mechcal: error: "), res.stderr
    assert "Traceback" not in res.stderr
    for w in words:
        assert w in lines[0], lines[0]
    assert fingerprint(folder) == before


@pytest.mark.parametrize("name", sorted(URDF_CASES))
def test_bad_urdf_or_option(name, tmp_path, cli):
    text, options, words = URDF_CASES[name]
    path = tmp_path / "robot.urdf"
    (path.write_bytes if isinstance(text, bytes) else lambda t: path.write_text(t, encoding="utf-8"))(text)
    opts = {"base": "base_link", "tip": "tool0", **options}
    args = ["plugins", "--check", "urdf", "--design", "robot.urdf"]
    for k, v in opts.items():
        args += ["--option", f"{k}={v}"]
    before = fingerprint(tmp_path)
    res = cli(*args, cwd=tmp_path, timeout=120)
    if words is None:                  # a good input: joints a and a_y_x share no name
        assert res.returncode == 0, res.stderr
        return
    one_error(res, tmp_path, before, words)


# ----------------------------------------------------------------------------- pipelines and data
PIPELINE = """\
mechanism:
  name: urdf
  design: arm6.urdf
  options: {OPTIONS}
data:
  calibration: cal.csv
parameters:
  free: identifiable
output:
  directory: results
"""


def data_file(header, rows=3):
    import numpy as np

    rng = np.random.default_rng(0)
    body = [",".join(f"{v:.6f}" for v in rng.uniform(-1, 1, len(header))) for _ in range(rows)]
    return "# units: length=m, angle=rad\n" + ",".join(header) + "\n" + "\n".join(body) + "\n"


JOINTS = [f"joint_{i}" for i in range(1, 7)]
ONE = "base: base_link, tip: tool0, markers: 1"
PIPELINE_CASES = {
    "a joint column missing": (ONE, data_file(JOINTS[:5] + ["x", "y", "z"]),
                               ["cal.csv", "missing column(s) 'joint_6'"]),
    "a marker column missing": ("base: base_link, tip: tool0, markers: 2",
                                data_file(JOINTS + ["x1", "y1", "z1", "x2", "y2"]),
                                ["cal.csv", "missing column(s) 'z2'"]),
    "the one marker's columns empty": (ONE, None, ["cal.csv: line 4", "every marker is empty (x, y, z)"]),
    "markers: 0 in a pipeline": ("base: base_link, tip: tool0, markers: 0",
                                 data_file(JOINTS + ["x", "y", "z"]),
                                 ["pipeline.yaml", "mechanism.options.markers", ">= 1"]),
    "tip no link in a pipeline": ("base: base_link, tip: nowhere", data_file(JOINTS + ["x", "y", "z"]),
                                  ["arm6.urdf", "options.tip", "'nowhere' is no link"]),
    "no base in a pipeline": ("tip: tool0", data_file(JOINTS + ["x", "y", "z"]),
                              ["pipeline.yaml", "mechanism.options.base"]),
}


def lose_every_marker(text: str) -> str:
    lines = text.splitlines()
    cells = lines[3].split(",")
    cells[6:9] = ["", "", ""]
    lines[3] = ",".join(cells)
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("name", sorted(PIPELINE_CASES))
def test_bad_pipeline_or_data(name, tmp_path, cli):
    options, data, words = PIPELINE_CASES[name]
    if data is None:
        data = lose_every_marker(data_file(JOINTS + ["x", "y", "z"]))
    (tmp_path / "arm6.urdf").write_bytes(ARM.read_bytes())
    (tmp_path / "cal.csv").write_text(data, encoding="utf-8")
    (tmp_path / "pipeline.yaml").write_text(PIPELINE.replace("OPTIONS", options), encoding="utf-8")
    before = fingerprint(tmp_path)
    one_error(cli("validate", "pipeline.yaml", cwd=tmp_path, timeout=120), tmp_path, before, words)


@pytest.mark.parametrize("joint_name", ["gelenk_ä", "जोड"])
def test_a_non_ascii_joint_name_gives_the_ascii_named_arms_numbers(tmp_path, joint_name):
    """A joint named ``gelenk_ä`` or ``जोड`` (Python identifiers in normal form, so accepted; the second
    has combining vowel signs), measured in pose: its generated code runs and gives, bit for bit, what
    the same arm with an ASCII name gives."""
    import mechcal

    text = ARM.read_text()
    mechs = []
    for stem, name in (("ascii", "gelenk_a"), ("unicode", joint_name)):
        (tmp_path / f"{stem}.urdf").write_text(text.replace('"joint_2"', f'"{name}"'))
        mechs.append(mechcal.load_mechanism("urdf", tmp_path / f"{stem}.urdf", **ARM_OPTIONS, measure="pose"))
    S = np.random.default_rng(0).uniform(-1, 1, (4, 6))
    V = mechs[0].forward(mechs[0].nominal, S)
    got, ref = (m.derivatives(m.nominal, S, V) for m in (mechs[1], mechs[0]))
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("joint_name, read_as", [("ｊoint_1", "joint_1"), ("gelenk_a\u0308", "gelenk_ä"),
                                                ("Ｓ", "S")])
def test_a_joint_name_python_reads_as_another_is_refused(tmp_path, joint_name, read_as):
    """Python reads identifiers in Unicode's normal form (NFKC): ``ｊoint_1`` beside ``joint_1`` would be
    one variable of the generated code (wrong numbers), ``Ｓ`` the data.  Refused, saying what to write."""
    import mechcal
    from mechcal.errors import UserError

    path = tmp_path / "arm.urdf"
    path.write_text(ARM.read_text().replace('"joint_2"', f'"{joint_name}"'), encoding="utf-8")
    with pytest.raises(UserError, match=f"normal form: Python reads it as '{read_as}' .*rename the joint"):
        mechcal.load_mechanism("urdf", path, **ARM_OPTIONS)
