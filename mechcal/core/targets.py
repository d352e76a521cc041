"""Target outputs for planar mechanisms: pin plates, grids, lines, random points.

Pure geometry over the first two outputs (mechanism units); the simulator and
the mechanisms use it alike.
"""

from __future__ import annotations

import numpy as np

from ..errors import UserError


def _planar(mechanism, what):
    names = tuple(mechanism.output_names)
    if len(names) != 2:
        raise UserError(f"{what} targets are (x, y) points: they need exactly two commanded outputs, the "
                        f"two positions the points give; {mechanism.name} has {len(names)} "
                        f"({', '.join(names)}): give targets in a file (--targets FILE), or a "
                        f"random_poses(n, rng) method on the mechanism for --targets random")


def pin_plate(mechanism) -> np.ndarray:
    """Targets of the design's pin plate (``pin_plate: {nx, ny, x, y}``), row by row."""
    plate = mechanism.design.extras.get("pin_plate")
    if not isinstance(plate, dict):
        raise UserError("the design has no 'pin_plate' section", mechanism.design.source)
    return grid(mechanism, (plate["nx"], plate["ny"]), plate["x"], plate["y"])


def grid(mechanism, n, x_range, y_range) -> np.ndarray:
    """A rectangular ``nx x ny`` grid over the first two outputs, numbered row by row."""
    _planar(mechanism, "grid")
    nx, ny = (int(v) for v in n)
    xs = np.linspace(*map(float, x_range), nx)
    ys = np.linspace(*map(float, y_range), ny)
    X, Y = np.meshgrid(xs, ys)
    return np.column_stack([X.ravel(), Y.ravel()])


def lines(mechanism, n_horizontal, n_vertical, points_per_line, x_range, y_range):
    """Targets along straight horizontal and vertical lines, for straightness tests.

    The ``n_horizontal`` lines run along the first output over ``x_range`` at
    second-output values ``y_lo + (i + 1/2) (y_hi - y_lo) / n_horizontal``
    (evenly inside the rectangle, the middle line for one); the vertical lines
    likewise along the second output.  Each line has ``points_per_line``
    evenly spaced points from one end of its range to the other.

    Returns
    -------
    targets : ndarray (n, 2)
        Horizontal lines first (``h0``, ``h1``, ...), then vertical ones.
    labels : ndarray of str (n,)
        ``'h0'``, ..., ``'v0'``, ... per row.
    """
    _planar(mechanism, "line")
    nh, nv, k = int(n_horizontal), int(n_vertical), int(points_per_line)
    if nh < 0 or nv < 0 or nh + nv < 1:
        raise UserError(f"need at least one line and no negative counts, got {nh} horizontal "
                        f"and {nv} vertical")
    if k < 2:
        raise UserError(f"a line needs at least 2 points, got {k}")
    (x0, x1), (y0, y1) = (tuple(map(float, x_range)), tuple(map(float, y_range)))
    along_x, along_y = np.linspace(x0, x1, k), np.linspace(y0, y1, k)
    at_y = y0 + (np.arange(nh) + 0.5) * (y1 - y0) / max(nh, 1)
    at_x = x0 + (np.arange(nv) + 0.5) * (x1 - x0) / max(nv, 1)
    h = np.column_stack([np.tile(along_x, nh), np.repeat(at_y, k)])
    v = np.column_stack([np.repeat(at_x, k), np.tile(along_y, nv)])
    labels = np.array([f"h{i}" for i in range(nh) for _ in range(k)]
                      + [f"v{i}" for i in range(nv) for _ in range(k)], dtype=str)
    return np.vstack([h, v]), labels


def random_targets(mechanism, n, x_range, y_range, rng) -> np.ndarray:
    """``n`` targets uniform in a rectangle over the first two outputs."""
    _planar(mechanism, "random")
    return np.column_stack([rng.uniform(*x_range, int(n)), rng.uniform(*y_range, int(n))])
