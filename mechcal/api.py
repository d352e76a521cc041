"""The Python API: the same steps as the command line."""

from __future__ import annotations

from .core.calibrate import calibrate
from .core.mechanism import Mechanism
from .simulation import simulate

__all__ = ["load_mechanism", "read_measurements", "calibrate", "run_pipeline", "simulate"]


def load_mechanism(name: str, design=None, **options) -> Mechanism:
    """A registered mechanism with a design.

    Parameters
    ----------
    name : str
        Registry name (``mechcal plugins`` lists them), e.g. ``"trijoint_900h"``.
    design : str, Path, dict or Design, optional
        Design file or mapping; default the mechanism's own design.
    **options
        Mechanism options overriding the design's (e.g. ``assembly_mode=-1``).

    Raises
    ------
    UserError
        Unknown name (the message lists the known ones) or a bad design.
    """
    from dataclasses import replace

    from .plugins import check_shapes, mechanism_class

    cls = mechanism_class(name)
    mech = cls.from_design(design)
    if options:
        unknown = [k for k in options if k not in cls.option_names]
        if unknown:
            from .errors import UserError

            raise UserError(f"unknown option {unknown[0]!r} for {name} "
                            f"(options: {', '.join(cls.option_names) or 'none'})")
        mech = cls(replace(mech.design, options={**mech.design.options, **options}))
    check_shapes(mech)
    return mech


def read_measurements(path, mechanism: Mechanism, units=None):
    """Read measurements from CSV or netCDF (see docs/data.md).

    Parameters
    ----------
    path : str or Path
    mechanism : Mechanism
    units : dict, optional
        ``{"length": "mm", "angle": "rad"}`` of the file, where the file does
        not declare them (a file that does must agree).
    """
    from .io.measurements import read_measurements as _read

    return _read(path, mechanism, units)


def run_pipeline(path_or_dict, output=None, quiet=True):
    """Run a pipeline (a YAML file or its content as a dict); write and return the result."""
    from .pipeline.run import run_pipeline as _run

    return _run(path_or_dict, output=output, quiet=quiet)
