"""Identified against true values, for simulated data whose truth file lies beside the data file.

``mechcal simulate -o NAME.csv`` writes ``NAME.truth.yaml`` with the machine
it simulated (``d_true``, in the mechanism's units; see
:mod:`mechcal.cli.simulate`).  The report reads it here, never the engine:
a calibration does not know whether its data were simulated.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..io import yamlfile


@dataclass(frozen=True)
class Truth:
    """The simulated machine of the calibration data.

    Attributes
    ----------
    path : Path
        The truth file.
    d_true : ndarray (p,)
        True values in the result's parameter order (NaN where the file has none).
    notes : tuple of str
        How the data were simulated (seeds, noise, errors the model lacks).
    """

    path: Path
    d_true: np.ndarray
    notes: tuple = ()

    def rows(self, result):
        """``(name, unit, true, identified - true, std error, z)`` per parameter; ``z`` is the
        difference in standard errors (NaN for fixed parameters and missing errors)."""
        out = []
        for j, name in enumerate(result.parameter_names):
            diff = float(result.d[j] - self.d_true[j])
            se = float(result.std_error[j])
            z = diff / se if np.isfinite(se) and se > 0 else np.nan
            out.append((name, result.parameter_units[j], float(self.d_true[j]), diff, se, z))
        return out


def truth_path(result) -> Path | None:
    """``<data file>.truth.yaml`` beside the calibration data, where there is one data file."""
    source = str(result.provenance.get("data_source", ""))
    if not source or source.startswith("<") or " + " in source:
        return None
    path = Path(source).with_suffix(".truth.yaml")
    return path if path.is_file() else None


def read_truth(result) -> Truth | None:
    """The truth of ``result``'s calibration data, or None (no truth file, another mechanism,
    or a file that is not a truth file: then the report just has no comparison)."""
    path = truth_path(result)
    if path is None:
        return None
    try:
        data = yamlfile.load_file(path, "truth file").data
    except UserError:
        return None
    if not isinstance(data, dict) or data.get("mechanism") != result.mechanism \
            or not isinstance(data.get("d_true"), dict):
        return None
    true = data["d_true"]
    d_true = np.array([float(true[n]) if isinstance(true.get(n), (int, float)) else np.nan
                       for n in result.parameter_names])
    notes = []
    if "machine_seed" in data:
        notes.append(f"machine seed {data['machine_seed']}, noise seed {data.get('noise_seed')}")
    unmodelled = data.get("unmodelled")
    if isinstance(unmodelled, dict):
        active = [k for k in ("guide_bow", "guide_wave", "drive_error", "joint_play")
                  if isinstance(unmodelled.get(k), (int, float)) and unmodelled.get(k)]
        notes.append("the simulated machine has errors the model lacks"
                     + (f" ({', '.join(active)})" if active else "")
                     + ": the identified values absorb them, so they differ from the truth by more "
                       "than the noise explains")
    return Truth(path, d_true, tuple(notes))
