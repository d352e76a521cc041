"""Plugins: the contract (mechcal/hookspecs.py), discovery, the checks, and a real plugin.

(a) The third-party example ``examples/plugins/mechcal-fivebar`` (a separate
    package with its own pyproject.toml and entry point) is pip-installed
    (without network: ``--no-build-isolation``) into a ``site-packages`` folder
    of its own, on the ``PYTHONPATH`` of these tests' commands only (other
    tests, on other pytest-xdist workers at the same time, never see it
    half-installed).  ``mechcal plugins`` finds it, ``--check`` passes,
    ``MECHCAL_DISABLE_PLUGIN_AUTOLOAD`` hides it, and a simulated five-bar is
    calibrated through ``mechcal.load_mechanism("fivebar")`` and through a
    pipeline: the truth is recovered within 4 standard errors.  Everything runs
    in subprocesses, as a user would.
(b) Bad plugins, without installing anything: a fake distribution
    ``bad-plugins 9.9`` (a ``.dist-info`` folder with ``entry_points.txt``)
    and its modules in a temporary folder on ``sys.path``, found by the real
    entry-point discovery.  Each bad plugin gives a clear warning or error
    naming the plugin, the distribution and the class, and the rest of mechcal
    keeps working.
"""

from __future__ import annotations

import csv
import importlib
import importlib.metadata
import importlib.util
import json
import re
import shutil
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

import mechcal
import mechcal.cli
import mechcal.plugins as plugins
from mechcal.errors import PluginWarning, UserError

REPO = Path(__file__).resolve().parents[1]
FIVEBAR = REPO / "examples" / "plugins" / "mechcal-fivebar"


# =========================================================================== (a) a real plugin
def _can_build_offline() -> bool:
    """Whether the installed setuptools builds wheels by itself (>= 70.1) or with ``wheel``."""
    try:
        version = importlib.metadata.version("setuptools")
    except importlib.metadata.PackageNotFoundError:
        return False
    major, minor = (int(x) for x in re.findall(r"\d+", version)[:2])
    return (major, minor) >= (70, 1) or importlib.util.find_spec("wheel") is not None


def _pip(*args):
    return subprocess.run([sys.executable, "-m", "pip", *args, "--disable-pip-version-check"],
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="class")
def fivebar_env(tmp_path_factory, cli_env):
    """``pip install`` the example plugin (from a copy: no build files in the repository) into a folder
    of its own: the commands' environment with that folder on ``PYTHONPATH``."""
    base = tmp_path_factory.mktemp("fivebar")
    src, site = base / "mechcal-fivebar", base / "site-packages"
    shutil.copytree(FIVEBAR, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    args = ["install", "--no-deps", "--target", str(site), str(src)]
    # Offline with a setuptools that builds wheels; else pip fetches setuptools for the build.
    args[1:1] = ["--no-build-isolation"] if _can_build_offline() else []
    proc = _pip(*args)
    assert proc.returncode == 0, (
        f"pip {' '.join(args)} failed (an offline build needs setuptools >= 70.1 or wheel):\n"
        f"{proc.stdout}\n{proc.stderr}")
    assert (site / "mechcal_fivebar").is_dir()
    yield {**cli_env, "PYTHONPATH": str(site)}


CALIBRATE = """
import json, sys
import numpy as np
import mechcal
from mechcal.simulation import pin_plate

mech = mechcal.load_mechanism("fivebar")
sim = mechcal.simulate(mech, pin_plate(mech), noise=0.002, machine_seed=3, seed=4)
res = mechcal.calibrate(mech, sim.data, sigma={"x": 0.002, "y": 0.002})
print(json.dumps({
    "module": sys.modules[type(mech).__module__].__file__, "names": mech.parameter_names,
    "explicit": mech.explicit, "success": bool(res.success), "rank": int(res.rank),
    "sigma_hat": float(res.sigma_hat), "d": res.d.tolist(), "d_true": sim.d_true.tolist(),
    "d_nominal": mech.nominal.tolist(), "std_error": res.std_error.tolist(), "n": sim.data.n}))
"""


PIPELINE = """\
mechanism:
  name: fivebar
data:
  calibration: calibration.csv
  validation: validation.csv
weights:
  sigma: {x: 0.002, y: 0.002}
output:
  directory: results
"""


class TestFiveBar:
    """The example plugin, installed for the tests of this class only."""

    def test_fivebar_listed_and_checked(self, cli, fivebar_env, tmp_path):
        proc = cli("plugins", cwd=tmp_path, env=fivebar_env, fresh=True)     # in a new interpreter
        assert proc.returncode == 0, proc.stderr
        assert re.search(r"^fivebar\s+mechanism\s+mechcal-fivebar\s+0\.1\.0\s+planar five-bar", proc.stdout,
                         re.M), proc.stdout
        assert re.search(r"^trijoint_900h\s+mechanism\s+mechcal\s", proc.stdout, re.M), proc.stdout
        assert "fivebar" not in proc.stderr, proc.stderr

        proc = cli("plugins", "--check", "fivebar", cwd=tmp_path, env=fivebar_env)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "(distribution mechcal-fivebar 0.1.0), class mechcal_fivebar.fivebar.FiveBar" in proc.stdout
        for label in ("shapes", "f at the poses", "forward kinematics", "df/dd", "df/dv", "df/ds",
                      "consistency"):
            assert re.search(rf"^  {re.escape(label)}\s+OK\s", proc.stdout, re.M), (label, proc.stdout)
        errors = [float(x) for x in re.findall(r"max relative error (\S+) vs central", proc.stdout)]
        assert len(errors) == 3 and max(errors) < 1e-7, proc.stdout
        assert proc.stdout.rstrip().endswith("fivebar: OK")
        assert list(tmp_path.iterdir()) == []

    def test_autoload_disabled_hides_fivebar(self, cli, fivebar_env, tmp_path):
        env = {**fivebar_env, "MECHCAL_DISABLE_PLUGIN_AUTOLOAD": "1"}
        proc = cli("plugins", cwd=tmp_path, env=env, fresh=True)
        assert proc.returncode == 0, proc.stderr
        assert not re.search(r"^fivebar\s", proc.stdout, re.M), proc.stdout
        assert re.search(r"^trijoint_900h\s", proc.stdout, re.M)
        assert "MECHCAL_DISABLE_PLUGIN_AUTOLOAD is set" in proc.stdout
        proc = cli("simulate", "-m", "fivebar", "-o", "x.csv", cwd=tmp_path, env=env, fresh=True)
        assert proc.returncode == 2
        assert re.search(r"unknown mechanism 'fivebar' \(known: .*trijoint_900h", proc.stderr), proc.stderr
        assert list(tmp_path.iterdir()) == []

    @pytest.mark.slow
    def test_calibrate_simulated_fivebar(self, fivebar_env, tmp_path):
        proc = subprocess.run([sys.executable, "-c", CALIBRATE], cwd=tmp_path, env=fivebar_env,
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        out = json.loads(proc.stdout)
        # Through the installed distribution, not this repository's folder.
        assert out["module"].startswith(fivebar_env["PYTHONPATH"]), out["module"]
        assert str(FIVEBAR) not in out["module"]
        assert out["names"] == ["xA1", "yA1", "xA2", "yA2", "r1", "r2", "l1", "l2", "th1", "th2"]
        assert out["explicit"] is False and out["n"] == 42
        assert out["success"] and out["rank"] == 10
        assert 0.6 < out["sigma_hat"] < 1.5          # sigma on x, y whitens the implicit constraints
        d, truth, se = (np.array(out[k]) for k in ("d", "d_true", "std_error"))
        assert (se > 0).all()
        z = (d - truth) / se
        assert np.abs(z).max() < 4.0, dict(zip(out["names"], z.round(2)))
        # The manufacturing errors (0.05..0.3 mm, 0.5..2 mrad) are far above what is left.
        assert 5 * np.linalg.norm(z) < np.linalg.norm((np.array(out["d_nominal"]) - truth) / se)

    @pytest.mark.slow
    def test_fivebar_pipeline(self, cli, fivebar_env, tmp_path):
        grid = ["--targets", "grid", "--nx", "9", "--ny", "7", "--x", "-110", "110", "--y", "240", "370"]
        for name, extra in (("calibration", ["--seed", "1"]), ("validation", [*grid, "--seed", "2"])):
            proc = cli("simulate", "-m", "fivebar", "--noise", "2um", "--machine-seed", "5", *extra,
                       "-o", f"{name}.csv", cwd=tmp_path, env=fivebar_env)
            assert proc.returncode == 0, proc.stderr
        (tmp_path / "pipeline.yaml").write_text(PIPELINE)
        proc = cli("run", "pipeline.yaml", cwd=tmp_path, env=fivebar_env)
        assert proc.returncode == 0, proc.stderr
        truth = yaml.safe_load((tmp_path / "calibration.truth.yaml").read_text())["d_true"]
        with open(tmp_path / "results" / "parameters.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert [r["name"] for r in rows] == list(truth)
        for r in rows:
            assert abs(float(r["identified"]) - truth[r["name"]]) < 4 * float(r["std_error"]), r


# =========================================================================== (b) bad plugins
SLIDER = '''
import numpy as np
import mechcal
from mechcal.plugin import Mechanism, Model, load_design


class Slider(Mechanism):
    """A carriage on a tilted guide, in plain numpy (no code generation)."""

    name = "slider"
    description = "a carriage on a tilted guide (test plugin)"
    parameters = {"x0": "length", "y0": "length", "phi": "angle"}
    inputs = {"s": "length"}
    outputs = {"x": "length", "y": "length"}
    explicit = True

    @classmethod
    def default_design(cls):
        return load_design({"nominal": {"x0": 1.0, "y0": 2.0, "phi": 0.3}}, cls)

    def forward_kinematics(self, d, S):
        x0, y0, phi = d
        return np.column_stack([x0 + S[:, 0] * np.cos(phi), y0 + S[:, 0] * np.sin(phi)])

    def evaluate(self, d, S, V):
        # d is (3,) or a population (P, 3): each parameter broadcasts against the poses.
        x0, y0, phi = (np.asarray(d, float)[..., k, None] for k in range(3))
        s = S[:, 0]
        c, sn = np.cos(phi) + 0 * s, np.sin(phi) + 0 * s
        f = np.stack([V[:, 0] - (x0 + s * c), V[:, 1] - (y0 + s * sn)], axis=-1)
        Jd = np.zeros(f.shape + (3,))
        Jd[..., 0, 0] = Jd[..., 1, 1] = -1.0
        Jd[..., 0, 2], Jd[..., 1, 2] = s * sn, -s * c
        Js = np.stack([-c, -sn], axis=-1)[..., None]
        Jv = np.broadcast_to(np.eye(2), f.shape + (2,)).copy()
        return f, Jd, Js, Jv
'''


def _hook(*classes, hook="mechcal_mechanisms"):
    return f"\n\n@mechcal.hookimpl\ndef {hook}():\n    return [{', '.join(classes)}]\n"


MODULES = {
    "good": SLIDER + _hook("Slider"),
    "broken": "raise RuntimeError('boom at import')\n",
    "wrongshape": SLIDER + textwrap.dedent('''
        class WrongShapes(Slider):
            name = "wrongshape"

            def evaluate(self, d, S, V):
                f, Jd, Js, Jv = super().evaluate(d, S, V)
                return f, Jd[..., :2], Js, Jv
        ''') + _hook("WrongShapes"),
    "wrongjac": SLIDER + textwrap.dedent('''
        class WrongJacobian(Slider):
            name = "wrongjac"

            def evaluate(self, d, S, V):
                f, Jd, Js, Jv = super().evaluate(d, S, V)
                Jd[..., 0, 2] *= -1.0
                return f, Jd, Js, Jv
        ''') + _hook("WrongJacobian"),
    "badnames": SLIDER + textwrap.dedent('''
        class BadName(Slider):
            name = "badname"
            parameters = {"x0": "length", "y-0": "length", "phi": "angle"}

        class Clash(Slider):
            name = "clash"
            parameters = {"x0": "length", "y0": "length", "s": "angle"}

        class BadKind(Slider):
            name = "badkind"
            constraints = {"x": "length", "y": "area"}

        class NotAMechanism:
            name = "nam"
        ''') + _hook("BadName", "Clash", "BadKind", "NotAMechanism"),
    "unbuildable": SLIDER + textwrap.dedent('''
        class Unbuildable(Slider):
            name = "unbuildable"

            def __init__(self, design):
                raise RuntimeError("cannot build this one")
        ''') + _hook("Unbuildable"),
    "picky": SLIDER + textwrap.dedent('''
        class PickyOptions(Model):
            mode: int = 0

        class Picky(Slider):
            name = "picky"
            options_model = PickyOptions

            def __init__(self, design):
                if design.nominal.get("x0") == 99.0:
                    raise TypeError("x0 = 99 is a plugin bug")
                super().__init__(design)
        ''') + _hook("Picky"),
    "duplicate": SLIDER + textwrap.dedent('''
        class Again(Slider):
            description = "a second slider"

        class Impostor(Slider):
            name = "trijoint_900h"
        ''') + _hook("Again", "Impostor"),
    "raising": "import mechcal\n\n@mechcal.hookimpl\ndef mechcal_mechanisms():\n    raise KeyError('oops')\n",
    "notalist": SLIDER + "\n\n@mechcal.hookimpl\ndef mechcal_mechanisms():\n    return Slider\n",
    "unmarked": SLIDER + "\n\ndef mechcal_mechanisms():\n    return [Slider]\n",
    "typo": SLIDER + _hook("Slider", hook="mechcal_mechanism"),
}


@pytest.fixture
def fake_dist(tmp_path, monkeypatch):
    """``fake_dist(*names)``: install the plugins ``MODULES[name]`` as distribution bad-plugins 9.9.

    Returns the fresh registry and the PluginWarning messages its discovery gave.
    """
    written = []

    def make(*names):
        site = tmp_path / "site"
        info = site / "bad_plugins-9.9.dist-info"
        info.mkdir(parents=True)
        (info / "METADATA").write_text("Metadata-Version: 2.1\nName: bad-plugins\nVersion: 9.9\n")
        lines = ["[mechcal]"]
        for name in names:
            (site / f"bp_{name}.py").write_text(MODULES[name])
            lines.append(f"{name} = bp_{name}")
            written.append(f"bp_{name}")
        (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
        monkeypatch.syspath_prepend(str(site))
        plugins.registry.cache_clear()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            reg = plugins.registry()
        return reg, [str(w.message) for w in caught if issubclass(w.category, PluginWarning)]

    yield make
    plugins.registry.cache_clear()
    for name in written:
        sys.modules.pop(name, None)


def _one(messages, *parts):
    hits = [m for m in messages if all(p in m for p in parts)]
    assert len(hits) == 1, (parts, messages)
    return hits[0]


def test_fake_distribution_is_found(fake_dist):
    reg, messages = fake_dist("good")
    assert messages == []
    info = reg.mechanisms["slider"]
    assert (info.distribution, info.version, info.plugin) == ("bad-plugins", "9.9", "good")
    mech = mechcal.load_mechanism("slider")
    assert mech.shape == {"p": 3, "r": 1, "q": 2, "m": 2}


def test_plugin_raising_on_import(fake_dist, trijoint):
    reg, messages = fake_dist("broken", "good")
    msg = _one(messages, "plugin 'broken'", "bad-plugins 9.9", "failed to load")
    assert "RuntimeError('boom at import')" in msg and "bp_broken" in msg
    # The others still load, mechcal's own and the other plugin of the same distribution.
    assert {"trijoint_900h", "slider"} <= set(reg.mechanisms)
    assert {"max_abs", "rms"} <= set(reg.by_kind["objective"])
    mech = mechcal.load_mechanism("trijoint_900h")
    assert mech.nominal.tobytes() == trijoint.nominal.tobytes()


def test_wrong_shapes_rejected_naming_distribution_and_class(fake_dist):
    reg, messages = fake_dist("wrongshape")
    assert messages == []             # registration builds nothing: the check is at first use
    with pytest.warns(PluginWarning) as caught, pytest.raises(plugins.PluginError) as err:
        mechcal.load_mechanism("wrongshape")
    msg = str(err.value)
    for part in ("plugin 'wrongshape'", "distribution bad-plugins 9.9", "class bp_wrongshape.WrongShapes",
                 "df/dd has shape (1, 2, 2), expected (1, 2, 3)"):
        assert part in msg, msg
    assert str(caught[0].message) == msg
    assert isinstance(err.value, UserError)          # the command line: one line, status 2
    # Rejected for the rest of the process, with the same reason; the others work.
    with pytest.raises(plugins.PluginError, match=r"'wrongshape' is not available: .*WrongShapes"):
        plugins.mechanism_class("wrongshape")
    assert "wrongshape" not in reg.mechanisms
    mechcal.load_mechanism("trijoint_900h")


def test_check_shapes_names_the_plugin(fake_dist):
    reg, _ = fake_dist("wrongshape")
    mech = reg.mechanisms["wrongshape"].cls.from_design(None)
    with pytest.raises(plugins.PluginError, match=r"^plugin 'wrongshape' \(distribution bad-plugins 9\.9\), "
                                                  r"class bp_wrongshape\.WrongShapes: df/dd has shape "
                                                  r"\(4, 2, 2\), expected \(4, 2, 3\)"):
        plugins.check_shapes(mech, np.ones((4, 1)))
    # A class that no plugin registered is named by its class.
    unregistered = type("Loose", (type(mech),), {"name": "loose", "__module__": "test_plugins"})
    with pytest.raises(plugins.PluginError, match=r"^mechanism class test_plugins\.Loose: df/dd has shape"):
        plugins.check_shapes(unregistered.from_design(None))


def test_invalid_names_not_registered(fake_dist):
    reg, messages = fake_dist("badnames")
    for cls, text in (("BadName", "parameter name 'y-0' is not a valid identifier"),
                      ("Clash", "input name 's' is also a parameter name"),
                      ("BadKind", "constraint kind 'area' is not one of length, angle"),
                      ("NotAMechanism", "not a subclass of mechcal.core.mechanism.Mechanism")):
        _one(messages, "plugin 'badnames' (distribution bad-plugins 9.9)", f"class bp_badnames.{cls}",
             "not registered", text)
    assert not {"badname", "clash", "badkind", "nam"} & set(reg.mechanisms)
    with pytest.raises(plugins.PluginError, match=r"mechanism 'clash' is not available: .*also a parameter"):
        mechcal.load_mechanism("clash")


def test_unbuildable_default_design(fake_dist):
    fake_dist("unbuildable")
    with pytest.warns(PluginWarning), pytest.raises(plugins.PluginError) as err:
        mechcal.load_mechanism("unbuildable")
    assert "class bp_unbuildable.Unbuildable" in str(err.value)
    assert "RuntimeError('cannot build this one')" in str(err.value)


def test_duplicate_names_warn_and_keep_the_first(fake_dist):
    reg, messages = fake_dist("good", "duplicate")
    _one(messages, "class bp_duplicate.Again", "mechanism name 'slider' is already registered by "
                   "plugin 'good' (distribution bad-plugins 9.9), class bp_good.Slider; keeping the first")
    _one(messages, "class bp_duplicate.Impostor", "'trijoint_900h' is already registered by plugin "
                   "'trijoint_900h' (distribution mechcal")
    assert reg.mechanisms["slider"].plugin == "good"
    from mechcal.mechanisms.trijoint_900h import Trijoint900H

    assert plugins.mechanism_class("trijoint_900h") is Trijoint900H


def test_bad_hooks_warn(fake_dist):
    reg, messages = fake_dist("raising", "notalist", "unmarked", "typo", "good")
    _one(messages, "plugin 'raising'", "mechcal_mechanisms() raised KeyError('oops')")
    _one(messages, "plugin 'notalist'", "must return a list of classes, got ABCMeta")
    _one(messages, "plugin 'unmarked'", "implements no mechcal hook; mechcal_mechanisms lacks the "
                                        "@mechcal.hookimpl marker")
    _one(messages, "plugin 'typo'", "implements unknown hook(s) mechcal_mechanism")
    assert len(messages) == 5                     # 'typo' also implements no known hook
    assert reg.mechanisms["slider"].plugin == "good"


def test_unknown_mechanism_lists_the_known(fake_dist):
    fake_dist("good")
    with pytest.raises(UserError, match=r"unknown mechanism 'slidr' \(known: ([a-z0-9_]+, )*slider, "
                                        r"([a-z0-9_]+, )*trijoint_900h(, [a-z0-9_]+)*\)$"):
        mechcal.load_mechanism("slidr")


def test_disable_autoload(fake_dist, monkeypatch):
    monkeypatch.setenv("MECHCAL_DISABLE_PLUGIN_AUTOLOAD", "1")
    reg, messages = fake_dist("broken", "good")
    assert messages == [] and not reg.autoload
    assert "slider" not in reg.mechanisms and "trijoint_900h" in reg.mechanisms
    monkeypatch.setenv("MECHCAL_DISABLE_PLUGIN_AUTOLOAD", "0")      # 0 means: not disabled
    plugins.registry.cache_clear()
    with pytest.warns(PluginWarning, match="plugin 'broken'"):
        assert "slider" in plugins.registry().mechanisms


def test_cli_lists_and_checks(fake_dist, capsys):
    fake_dist("good", "wrongjac", "wrongshape", "broken", "badnames")
    plugins.registry.cache_clear()           # main() reports the warnings of a fresh discovery
    assert mechcal.cli.main(["plugins"]) == 0
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert re.match(r"name\s+kind\s+distribution\s+version\s+description$", lines[0])
    assert re.match(r"-+  -+  -+  -+  -+$", lines[1])
    assert re.search(r"^slider\s+mechanism\s+bad-plugins\s+9\.9\s+a carriage", out, re.M)
    assert re.search(r"^max_abs\s+objective\s+mechcal\s", out, re.M)
    assert re.search(r"^weighted_sum_ga\s+optimizer\s+mechcal\s", out, re.M)
    assert "check of" not in out
    assert re.search(r"^mechcal: warning: plugin 'broken' \(distribution bad-plugins 9\.9\) failed to load",
                     err, re.M), err

    plugins.registry.cache_clear()
    assert mechcal.cli.main(["plugins", "--check", "slider"]) == 0
    out, _ = capsys.readouterr()
    assert re.search(r"^  df/dd\s+OK\s+max relative error", out, re.M) and out.rstrip().endswith("slider: OK")
    assert "sample poses" in out and "by forward kinematics" in out

    assert mechcal.cli.main(["plugins", "--check", "wrongjac"]) == 2
    out, err = capsys.readouterr()
    assert re.search(r"^  df/dd\s+FAILED\s+max relative error \S+ vs central differences \(worst: phi\)",
                     out, re.M), out
    assert re.search(r"^  df/dv\s+OK\s", out, re.M) and re.search(r"^  df/ds\s+OK\s", out, re.M)
    assert "mechcal: error: plugin check failed: mechanism 'wrongjac' (df/dd)" in err

    assert mechcal.cli.main(["plugins", "--check", "wrongshape"]) == 2
    out, err = capsys.readouterr()
    assert re.search(r"build and shapes\s+FAILED\s+.*bp_wrongshape\.WrongShapes.*df/dd has shape", out), out

    assert mechcal.cli.main(["plugins", "--check", "clash"]) == 2          # turned away at registration
    out, err = capsys.readouterr()
    assert re.search(r"^  registration\s+FAILED\s+plugin 'badnames' .*class bp_badnames\.Clash: "
                     r"input name 's'", out, re.M), out
    assert "plugin check failed: mechanism 'clash' (registration)" in err

    assert mechcal.cli.main(["plugins", "--check", "nosuch"]) == 2
    _, err = capsys.readouterr()
    assert re.search(r"unknown plugin 'nosuch': nothing of that name is registered "
                     r"\(registered: .*slider.*trijoint_900h", err), err

    # A plain listing after a check: the --check of the previous call is not remembered.
    assert mechcal.cli.main(["plugins"]) == 0
    assert "check of" not in capsys.readouterr().out


def test_check_builtin_objective_and_optimizer():
    plugins.registry.cache_clear()
    try:
        for name in ("percentile", "straightness", "weighted_sum_ga"):
            (report,) = plugins.check_plugin(name)
            assert report.ok, report.rows
    finally:
        plugins.registry.cache_clear()


def test_symbolic_reserved_names():
    from mechcal.mechanisms.symbolic import SymbolicMechanism

    class Reserved(SymbolicMechanism):
        name = "reserved"
        parameters = {"J": "length", "b": "length"}
        inputs = {"s": "length"}
        outputs = {"x": "length"}
        constraints = {"x": "length"}

    with pytest.raises(TypeError, match=r"parameter name 'J' is reserved by the symbolic helper"):
        plugins.check_mechanism_names(Reserved)


def test_build_mechanism(fake_dist):
    """What load_mechanism does, with the plugin's failures named (see the patch to api.py)."""
    reg, _ = fake_dist("picky")
    first = plugins.build_mechanism("picky")
    assert first.nominal.tolist() == [1.0, 2.0, 0.3]
    assert plugins.build_mechanism("picky") is not first        # the checked instance is handed out once
    mech = plugins.build_mechanism("picky", {"nominal": {"x0": 5.0, "y0": 2.0, "phi": 0.3}})
    assert mech.nominal[0] == 5.0
    assert plugins.build_mechanism("picky", options={"mode": 2}).design.options == {"mode": 2}
    with pytest.raises(UserError, match=r"unknown option 'speed' for picky \(options: mode\)"):
        plugins.build_mechanism("picky", options={"speed": 1})
    with pytest.raises(UserError, match=r"nominal value missing for x0") as err:        # the user's design
        plugins.build_mechanism("picky", {"nominal": {"x9": 1.0, "y0": 2.0, "phi": 0.3}})
    assert not isinstance(err.value, plugins.PluginError)
    with pytest.raises(plugins.PluginError, match=r"plugin 'picky' \(distribution bad-plugins 9\.9\), "
                                                  r"class bp_picky\.Picky: building 'picky' failed: x0 = 99"):
        plugins.build_mechanism("picky", {"nominal": {"x0": 99.0, "y0": 2.0, "phi": 0.3}})
    assert "picky" in reg.mechanisms                  # a design-specific failure rejects nothing


LOAD_TRIJOINT = """
import sys
import mechcal
import mechcal.mechanisms.symbolic as symbolic
mechcal.load_mechanism("trijoint_900h")
print(sorted(m for m in sys.modules if m.startswith("bp_") or m == "sympy"), len(symbolic.cache._loaded))
"""


def test_loading_one_mechanism_builds_no_other(fake_dist, trijoint, cli_env, tmp_path):
    """Discovery imports the plugins but builds none: no sympy on a warm cache, one generated module."""
    fake_dist("good", "wrongshape")
    env = {**cli_env, "PYTHONPATH": str(tmp_path / "site")}
    proc = subprocess.run([sys.executable, "-c", LOAD_TRIJOINT], env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["['bp_good',", "'bp_wrongshape']", "1"], proc.stdout
    assert "PluginWarning" not in proc.stderr
