"""Shared fixtures: an isolated code-generation cache and the Trijoint 900H."""

from __future__ import annotations

import os

import numpy as np
import pytest
from _cli_util import cli, cli_env, cli_runner  # noqa: F401  (fixtures of the command-line tests)
from _results_util import compensated_results, example_results, serial_results, xy_table_results  # noqa: F401

#: Modules whose parametrized tests are many cases of one claim (bad inputs, each refused with its
#: one-line error): the quick subset (``-m "not slow"``) runs the first case of each such test.
FIRST_CASE_QUICK = {"test_bad_input.py", "test_urdf_hostile.py", "test_subspace_cli.py", "test_study.py",
                    "test_subspace.py", "test_compiled.py",
                    "test_trust.py", "test_io_read.py", "test_yaml_mechanism.py", "test_options.py",
                    "test_export.py", "test_command.py", "test_unmodelled.py", "test_urdf_export.py",
                    "test_travel.py"}


@pytest.hookimpl(tryfirst=True)         # before -m deselects
def pytest_collection_modifyitems(items):
    """Mark ``slow`` the cases of :data:`FIRST_CASE_QUICK` but the first of each parametrized test."""
    seen = set()
    for item in items:
        if item.path.name in FIRST_CASE_QUICK and hasattr(item, "callspec"):
            key = (item.path, getattr(item.cls, "__name__", None), item.originalname)
            if key in seen:
                item.add_marker(pytest.mark.slow)
            seen.add(key)


@pytest.fixture(scope="session", autouse=True)
def single_blas_thread():
    """The whole test process with mechcal's BLAS threads, as the command line has them: tests that
    call the engine directly would otherwise time out on a busy machine (OpenBLAS's spinning threads)."""
    from mechcal._threads import limit_process

    limit_process()


@pytest.fixture(scope="session", autouse=True)
def mechcal_cache_dir(tmp_path_factory):
    """Generated kinematics go to a fresh directory, never to ~/.cache.

    Session-scoped (the Trijoint's code is generated once per run); every
    mechanism is built inside a fixture or test, after this has run.  Under
    pytest-xdist the workers share it (entries are written atomically), so that
    each mechanism's code is generated once, not once per worker.
    """
    if os.environ.get("PYTEST_XDIST_WORKER"):
        path = tmp_path_factory.getbasetemp().parent / "mechcal_cache"
        path.mkdir(exist_ok=True)
    else:
        path = tmp_path_factory.mktemp("mechcal_cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MECHCAL_CACHE_DIR", str(path))
        mp.delenv("XDG_CACHE_HOME", raising=False)
        yield path


@pytest.fixture(scope="session")
def trijoint(mechcal_cache_dir):
    import mechcal

    return mechcal.load_mechanism("trijoint_900h")


@pytest.fixture(scope="session")
def plate(trijoint):
    from mechcal.simulation import pin_plate

    targets = pin_plate(trijoint)
    assert targets.shape == (99, 2)
    return targets


def perturbed_design(mech, seed=0, length=0.5, angle=3e-4):
    """Nominal design plus manufacturing-error-sized deviations of random sign."""
    rng = np.random.default_rng(seed)
    size = np.where(np.array(mech.parameter_kinds) == "length", length, angle)
    return mech.nominal + size * rng.choice((-1.0, 1.0), size.shape)
