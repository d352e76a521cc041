"""The axes of a study: parsed from ``axes:``, and the overrides of each case.

An axis sets one key (or several keys together: a zipped axis) to each of
its values in turn; the cases are every combination of the axes' values
(the first axis varies slowest).  A key is dotted: ``simulate.noise``, a key
of the ``simulate:`` block; ``design.nominal.l3``, a key of the ``design:``
override; any other, a key of the pipeline (``solver.max_iterations``,
``parameters.free``, ``mechanism.options.assembly_mode``).  A value ``null``
removes the key (e.g. a stage's block: ``subspace: [null, {...}]``), and with it
whatever another axis sets inside it.
"""

from __future__ import annotations

import copy
import difflib
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import Field

from ..errors import UserError
from ..io.models import Model, show, validate
from .schema import MAX_CASES

#: Blocks of the study an axis may set besides the pipeline's.
STUDY_ROOTS = ("simulate", "design")
#: Pipeline keys an axis may not set: the study makes the data and writes nothing per case.
FORBIDDEN = ("data", "output")


class Values(Model):
    """Values of one key: ``values: [...]``, ``linspace: [start, stop, count]`` or ``range``.

    ``linspace`` is numpy's (floats, both ends included); ``range: [start,
    stop(, step)]`` Python's (integers, the stop left out).
    """

    values: list | None = None
    linspace: list[float] | None = Field(None, min_length=3, max_length=3)
    range: list[int] | None = Field(None, min_length=2, max_length=3)


class AxisSpec(Values):
    """The long form of an axis: values (as :class:`Values`) or ``zip``; a ``name``; ``labels``."""

    zip: dict[str, Any] | None = None
    labels: Any = None
    name: str | None = None


@dataclass(frozen=True)
class Axis:
    """One dimension of the study.

    Attributes
    ----------
    name : str
        The dimension's name in the dataset.
    keys : tuple of str
        The dotted keys this axis sets.
    columns : tuple of tuple
        ``columns[j][k]``: the value of ``keys[j]`` at position ``k``.
    labels : tuple or None
        The coordinate labels (zipped axes); None: the values of the one key.
    line : int or None
        Where the axis is in the study file.
    """

    name: str
    keys: tuple
    columns: tuple
    labels: tuple | None = None
    line: int | None = None

    @property
    def size(self) -> int:
        return len(self.columns[0])

    def overrides(self, k: int) -> list:
        """``[(key, value), ...]`` at position ``k``."""
        return [(key, col[k]) for key, col in zip(self.keys, self.columns)]


def _values(spec, where, key, line, document=None, path=()) -> list:
    """The values of a list, or of a :class:`Values` mapping (``linspace``, ``range``)."""
    if isinstance(spec, list):
        return list(spec)
    if isinstance(spec, dict):
        spec = validate(Values, spec, where, document=document, prefix=list(path))
    if not isinstance(spec, Values):
        raise UserError(f"expected a list of values or {{linspace: [...]}} or {{range: [...]}}, got "
                        f"{show(spec)}", where, key=key, line=line)
    given = [f for f in ("values", "linspace", "range") if getattr(spec, f) is not None]
    if len(given) != 1:
        raise UserError("give one of 'values', 'linspace' [start, stop, count] or 'range' "
                        "[start, stop(, step)]", where, key=key, line=line)
    if spec.values is not None:
        return list(spec.values)
    if spec.linspace is not None:
        start, stop, num = spec.linspace
        if num != int(num) or not 1 <= num <= MAX_CASES:
            raise UserError(f"linspace: the count must be an integer from 1 to {MAX_CASES}, got "
                            f"{show(num)}", where, key=key, line=line)
        return [float(v) for v in np.linspace(start, stop, int(num))]
    if len(spec.range) == 3 and spec.range[2] == 0:
        raise UserError("range: the step must not be 0", where, key=key, line=line)
    r = range(*spec.range)
    if len(r) > MAX_CASES:
        raise UserError(f"range: {len(r)} values; at most {MAX_CASES}", where, key=key, line=line)
    return list(r)


def check_key(key: str, roots, where, at, line) -> None:
    """A dotted key an axis may set: known first part, no empty parts, not ``data`` or ``output``."""
    parts = str(key).split(".")
    if not all(parts):
        raise UserError(f"bad axis key {key!r} (dotted names, e.g. simulate.noise)", where, key=at, line=line)
    if parts[0] in FORBIDDEN:
        raise UserError(f"axis key {key!r}: the study simulates the data and writes one file; vary "
                        f"'simulate.*' instead", where, key=at, line=line)
    if parts[0] not in roots:
        close = difflib.get_close_matches(parts[0], roots, n=1, cutoff=0.5)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise UserError(f"unknown axis key {key!r}{hint}: a key starts with one of {', '.join(roots)}",
                        where, key=at, line=line)
    if parts[0] in STUDY_ROOTS and len(parts) < 2:
        raise UserError(f"axis key {key!r}: name a key inside the block (e.g. {parts[0]}."
                        f"{'noise' if parts[0] == 'simulate' else 'nominal.l3'})", where, key=at, line=line)


def parse_axes(raw: dict, roots, where, document=None) -> list[Axis]:
    """The axes of ``axes:`` (checked: keys, lengths, names, the number of cases)."""
    axes = []
    for key, value in raw.items():
        at = f"axes.{key}"
        line = document.line(["axes", key]) if document is not None else None
        if isinstance(value, list):
            check_key(key, roots, where, at, line)
            axes.append(Axis(str(key).split(".")[-1], (key,), (tuple(value),), None, line))
            continue
        if not isinstance(value, dict):
            raise UserError(f"expected a list of values or a mapping (values, linspace, range, zip), got "
                            f"{show(value)}", where, key=at, line=line)
        spec = validate(AxisSpec, value, where, document=document, prefix=["axes", key])
        if spec.zip is not None:
            if any(getattr(spec, f) is not None for f in ("values", "linspace", "range")):
                raise UserError("a zipped axis gives its values under 'zip' only", where, key=at, line=line)
            if not spec.zip:
                raise UserError("zip: name at least one key", where, key=at, line=line)
            columns = {}
            for k, v in spec.zip.items():
                check_key(k, roots, where, f"{at}.zip.{k}", line)
                columns[k] = _values(v, where, f"{at}.zip.{k}", line, document, ("axes", key, "zip", k))
            sizes = {len(v) for v in columns.values()}
            if len(sizes) != 1:
                raise UserError(f"zip: every key needs as many values (got {sorted(sizes)})", where,
                                key=at, line=line)
            n = sizes.pop()
            labels = (tuple(_values(spec.labels, where, f"{at}.labels", line, document,
                                    ("axes", key, "labels")))
                      if spec.labels is not None else tuple(range(n)))
            if len(labels) != n:
                raise UserError(f"labels: {len(labels)} for {n} values", where, key=at, line=line)
            axes.append(Axis(spec.name or str(key), tuple(columns), tuple(map(tuple, columns.values())),
                             labels, line))
            continue
        check_key(key, roots, where, at, line)
        if spec.labels is not None:
            raise UserError("labels are for zipped axes (the values are the labels here)", where,
                            key=at, line=line)
        axes.append(Axis(spec.name or str(key).split(".")[-1], (key,),
                         (tuple(_values(spec, where, at, line)),), None, line))
    seen = {}
    for axis in axes:
        if axis.size == 0:
            raise UserError("an axis needs at least one value", where, key=f"axes.{axis.keys[0]}",
                            line=axis.line)
        if axis.name in seen:
            raise UserError(f"two axes are named {axis.name!r} ({seen[axis.name]} and {axis.keys[0]}): "
                            f"name one, e.g. {{values: [...], name: other}}", where, key="axes",
                            line=axis.line)
        seen[axis.name] = axis.keys[0]
    keys = [k for axis in axes for k in axis.keys]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise UserError(f"the key {twice[0]!r} is set by two axes", where, key="axes")
    n = math.prod(axis.size for axis in axes)
    if n > MAX_CASES:
        line = document.line(["axes"]) if document is not None else None
        raise UserError(f"{n} cases ({' x '.join(str(a.size) for a in axes)}); at most {MAX_CASES}: "
                        f"split the study", where, key="axes", line=line)
    return axes


def set_key(tree: dict, key: str, value) -> None:
    """Set the dotted ``key`` of the nested mapping ``tree`` to ``value`` (``None``: remove it)."""
    parts = key.split(".")
    node = tree
    for j, part in enumerate(parts[:-1]):
        nxt = node.get(part)
        if nxt is None:
            if value is None:
                return
            nxt = node[part] = {}
        elif not isinstance(nxt, dict):
            raise UserError(f"cannot set {key!r}: {'.'.join(parts[:j + 1])!r} is not a mapping")
        node = nxt
    if value is None:
        node.pop(parts[-1], None)
    else:
        node[parts[-1]] = copy.deepcopy(value)


def apply(trees: dict, overrides) -> dict:
    """Copies of ``trees`` (``{"pipeline", "simulate", "design"}``) with ``overrides`` set.

    A key removed (``null``) stays removed with everything inside it: a later
    override of a key inside it is left out.
    """
    out = copy.deepcopy(trees)
    removed = [key for key, value in overrides if value is None]
    for key, value in overrides:
        if any(key.startswith(r + ".") for r in removed):
            continue
        root, _, rest = key.partition(".")
        if root in STUDY_ROOTS:
            set_key(out[root], rest, value)
        else:
            set_key(out["pipeline"], key, value)
    return out
