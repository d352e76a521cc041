"""The columns of a data file's header: one check and one kind rule for every reader, and their units.

What a measurements, targets or commands file may name (:func:`check_header`:
unknown and repeated columns), how each column is read (:func:`column_kinds`),
which outputs it leaves unmeasured (:func:`_absent`), and the units its
``# units:`` comments declare (:func:`units_from_comments`, :func:`resolve_units`).
"""

from __future__ import annotations

import difflib
import re

from ..core import units as _units
from ..errors import UserError
from . import csvfile

__all__ = ["OPTIONAL_COLUMNS", "check_header", "column_kinds", "units_from_comments", "resolve_units"]

_UNITS_COMMENT = re.compile(r"^#\s*units\s*:\s*(.*)$", re.IGNORECASE)
OPTIONAL_COLUMNS = ("pose", "line")


def _unmeasured_spec(unmeasured, mechanism):
    """None, ``"outputs"`` or the tuple of declared unmeasured outputs (in the output order)."""
    if unmeasured is None or (isinstance(unmeasured, str) and unmeasured == "outputs"):
        return unmeasured
    if isinstance(unmeasured, str) or not isinstance(unmeasured, (list, tuple, set, frozenset)):
        raise UserError(f"expected None, 'outputs' or a list of output names, got {unmeasured!r}",
                        key="unmeasured")
    outputs = mechanism.output_names
    for name in unmeasured:
        if name in mechanism.input_names:
            raise UserError(f"{name!r} is an input: inputs are always measured", key="unmeasured")
        if not isinstance(name, str) or name not in outputs:
            hint = _did_you_mean(str(name), outputs)
            raise UserError(f"unknown output {name!r}{hint}; the outputs are {', '.join(outputs)}",
                            key="unmeasured")
    declared = set(unmeasured)
    return tuple(o for o in outputs if o in declared)


def _did_you_mean(name: str, known) -> str:
    lower = {k.lower(): k for k in known}   # 'yv' -> 'yV' too
    close = difflib.get_close_matches(name.lower(), sorted(lower), n=1)
    return f" (did you mean {lower[close[0]]!r}?)" if close else ""


def _absent(spec, present, mechanism, where, at=None, noun="column") -> tuple:
    """The unmeasured outputs, given the columns ``present``; raise for a missing or a surplus one.

    ``at``: where the columns are named (the header's line).
    """
    if spec == "outputs":
        absent = tuple(o for o in mechanism.output_names if o not in present)
    elif spec is None:
        absent = ()
    else:
        for name in spec:
            if name in present:
                raise UserError(f"{noun} {name!r} is declared unmeasured but the file has it", at or where)
        absent = spec
    missing = [n for n in mechanism.input_names + mechanism.output_names
               if n not in present and n not in absent]
    if missing:
        raise UserError(f"missing {noun}(s) {', '.join(repr(n) for n in missing)}", where)
    return absent


def resolve_units(file_units, units, where, mechanism, kinds_needed=None):
    given = dict(units or {})
    for kind in given:
        if kind not in _units.KINDS:
            raise UserError(f"unknown unit kind {kind!r} (use length, angle)", where)
    out = {}
    if kinds_needed is None:
        kinds_needed = set(mechanism.input_kinds + mechanism.output_kinds)
    for kind in ("length", "angle"):
        f_u, g_u = file_units.get(kind), given.get(kind)
        if f_u and g_u and f_u != g_u:
            raise UserError(f"the file declares {kind} unit {f_u!r} but the pipeline says {g_u!r}", where)
        u = f_u or g_u
        if u is None and kind in kinds_needed:
            raise UserError(f"{kind} unit not declared: add '# units: length=mm, angle=rad' to the "
                            f"file or give units in the pipeline", where)
        out[kind] = _units.check_unit(u, kind, where) if u else (
            mechanism.length_unit if kind == "length" else mechanism.angle_unit)
    return out["length"], out["angle"]


def units_from_comments(comments, where) -> dict:
    """``{kind: unit}`` of the ``# units:`` comments; two that disagree are an error."""
    found, first = {}, {}
    for lineno, text in comments:
        m = _UNITS_COMMENT.match(text.strip())
        if not m:
            continue
        at = f"{where}: line {lineno}"
        for item in re.split(r"[,\s]+", m.group(1).strip()):
            if not item:
                continue
            kind, _, unit = item.partition("=")
            if kind not in _units.KINDS or not unit:
                raise UserError(f"units comment: expected kind=unit, got {csvfile.show(item)}", at)
            unit = _units.check_unit(unit, kind, at)
            if found.setdefault(kind, unit) != unit:
                raise UserError(f"units comment: {kind}={unit} disagrees with {kind}={found[kind]} "
                                f"on line {first[kind]}", at)
            first.setdefault(kind, lineno)
    return found


def check_header(header, known, at: str, expected: str, suggest: bool = False) -> set:
    """The names of a CSV header, each one ``known`` and none twice (else one line at ``at``).

    ``expected`` ends the message of an unknown column; ``suggest`` adds the
    nearest known name ("did you mean").
    """
    for h in header:
        if h not in known:
            hint = _did_you_mean(h, known) if suggest else ""
            raise UserError(f"unknown column {csvfile.show(h)}{hint}; {expected}", at)
    seen = set()
    for h in header:
        if h in seen:
            raise UserError(f"column {h!r} appears twice in the header", at)
        seen.add(h)
    return seen


def column_kinds(header) -> dict:
    """How the reader takes each column: pose labels, line labels as text, numbers."""
    return {h: csvfile.LABEL if h == "pose" else csvfile.TEXT if h == "line" else csvfile.FLOAT
            for h in header}
