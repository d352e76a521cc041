"""The mechanism contract's optional capabilities: declared once, with defaults, listed alike everywhere."""

from __future__ import annotations

import re

import numpy as np
import pytest

import mechcal
from mechcal.core.capabilities import Capabilities
from mechcal.core.mechanism import Derivatives
from mechcal.plugin import Design, Mechanism


class Bare(Mechanism):
    """A hand-written mechanism declaring nothing optional: ``v = a s``."""

    name = "test_bare_capabilities"
    parameters = {"a": "length"}
    inputs = {"s": "length"}
    outputs = {"v": "length"}
    explicit = True

    def evaluate(self, d, S, V):
        a = np.asarray(d, float)[..., 0, None]
        f = (V[:, 0] - a * S[:, 0])[..., None]
        one = np.ones_like(f)
        return f, -(S[:, 0] * one[..., 0])[..., None, None], -(a * one)[..., None], one[..., None]


def _supported(mech) -> set:
    return {name for name, (ok, _) in mech.capabilities().items() if ok}


def test_every_capability_has_a_default_that_means_not_supported():
    bare = Bare(Design(nominal={"a": 2.0}))
    names = {name for name, _, _ in Capabilities.CAPABILITIES}
    assert set(bare.capabilities()) == names
    assert _supported(bare) == set()
    assert bare.frames is None and bare.input_ranges == {} and bare.random_poses(3, None) is None
    assert bare.gauge_directions(bare.nominal) is None and bare.error_axes() is None
    assert all(bare.supports(n) is False for n in names)


@pytest.mark.parametrize("name, has, has_not", [
    ("trijoint_900h", {"error_axes", "gauge_directions", "invariants", "inverse_kinematics",
                       "forward_kinematics"}, {"frames", "random_poses"}),
    ("hexapod", {"random_poses", "gauge_directions", "invariants"}, {"frames", "error_axes"}),
    ("serial_mdh", {"frames", "forward_kinematics"}, {"error_axes", "random_poses", "gauge_directions"}),
])
def test_built_in_mechanisms_declare_what_they_have(name, has, has_not):
    supported = _supported(mechcal.load_mechanism(name))
    assert has <= supported, has - supported
    assert not has_not & supported, has_not & supported


def test_plugins_check_lists_supported_and_unsupported(cli, tmp_path):
    proc = cli("plugins", "--check", "hexapod", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    line = next(x for x in proc.stdout.splitlines() if "capabilities" in x)
    supported, _, missing = line.partition("; not: ")
    supported = set(re.split(r",\s*", supported.split("supported:")[1].strip()))
    missing = set(re.split(r",\s*", missing.strip()))
    assert supported == _supported(mechcal.load_mechanism("hexapod")), line
    assert supported | missing == {n for n, _, _ in Capabilities.CAPABILITIES}, line


def test_derivatives_are_named_in_evaluates_order_and_jacobians_is_gone():
    """A plain tuple in another order would not be caught where two Jacobians have the same shape."""
    mech = mechcal.load_mechanism("trijoint_900h")
    S = np.array([[600.0, 700.0], [800.0, 650.0]])
    V = mech.forward(mech.nominal, S)
    named = mech.derivatives(mech.nominal, S, V)
    assert isinstance(named, Derivatives) and named._fields == ("f", "df_dd", "df_ds", "df_dv")
    for a, b in zip(named, mech.evaluate(mech.nominal, S, V)):
        np.testing.assert_array_equal(a, b)
    # df_ds and df_dv have the same shape (2 inputs, 2 outputs): they must still differ
    assert named.df_ds.shape == named.df_dv.shape and not np.allclose(named.df_ds, named.df_dv)
    with pytest.raises(AttributeError, match=r"jacobians\(\) is gone: use derivatives"):
        mech.jacobians(mech.nominal, S, V)


def test_poses_outside_the_domain_are_public():
    mech = mechcal.load_mechanism("trijoint_900h")
    S = np.array([[600.0, 700.0], [5000.0, 5000.0]])
    V = np.zeros((2, 2))
    f, outside = mech.evaluate_f(mech.nominal, S, V)
    assert mech.poses_outside(f, outside).tolist() == [False, True]      # a mask over the poses
