"""Settings models (pydantic) and their errors as one line naming file, key and line.

Every structured input goes through :func:`validate`: a pipeline, a design
file, a mechanism file's sections, and the Python API's keyword arguments
(:func:`check_keywords`).  So a value refused in one route is refused with
the same words in the others.
"""

from __future__ import annotations

import difflib
import reprlib
from typing import Any, Sequence

from pydantic import BaseModel, BeforeValidator, ConfigDict, ValidationError

from ..errors import UserError

__all__ = ["Model", "validate", "check_keywords", "show"]

_repr = reprlib.Repr()
_repr.maxstring = 40
_repr.maxother = 40
_repr.maxlist = _repr.maxdict = _repr.maxtuple = 4
_repr.maxlevel = 2


def show(value) -> str:
    """A short ``repr`` of a user's value (bounded: values may be huge)."""
    text = _repr.repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _not_bool(value):
    """true/false as the words they are: Python counts True as 1, a number setting does not."""
    return str(value).lower() if isinstance(value, bool) else value


#: ``Annotated[Literal[1, -1], NotBool]``: a number choice that ``true`` is not one of.
NotBool = BeforeValidator(_not_bool)


class Model(BaseModel):
    """Base of mechcal's settings models: strict types, unknown keys refused, immutable."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


_TYPE_WORDS = {
    "int_type": "an integer", "int_from_float": "an integer", "float_type": "a finite number",
    "string_type": "text", "bool_type": "true or false", "dict_type": "a mapping",
    "list_type": "a list", "tuple_type": "a list", "model_type": "a mapping",
    "model_attributes_type": "a mapping", "finite_number": "a finite number",
    "int_parsing": "an integer", "float_parsing": "a number",
}
_BOUNDS = {"greater_than_equal": (">=", "ge"), "greater_than": (">", "gt"),
           "less_than_equal": ("<=", "le"), "less_than": ("<", "lt")}
#: The error types shown first when several keys are wrong.
_ORDER = {"extra_forbidden": 0, "missing": 1}


def validate(model: type[BaseModel], data, where: str | None = None, *, document=None,
             prefix: Sequence = (), context: dict | None = None):
    """``model`` validated from ``data``; the first problem as a one-line :class:`UserError`.

    Parameters
    ----------
    model : pydantic model class
    data : object
        The parsed content (a mapping) or keyword arguments.
    where : str, optional
        The file (None for keyword arguments).
    document : mechcal.io.yamlfile.Document, optional
        Where the keys are, to name the line.
    prefix : sequence
        The path of ``data`` inside ``document`` (and of the key in messages).
    context : dict, optional
        pydantic validation context.
    """
    try:
        return model.model_validate(data, context=context)
    except ValidationError as exc:
        raise error_of(exc, model, data, where, document=document, prefix=prefix) from None


def check_keywords(model: type[BaseModel], prefix: str | None = None, **kwargs):
    """Validate Python keyword arguments with a settings model (errors name the keyword)."""
    try:
        return model.model_validate(kwargs)
    except ValidationError as exc:
        err = error_of(exc, model, kwargs, None)
        raise (err.under(prefix) if prefix else err) from None


def error_of(exc: ValidationError, model, data, where, *, document=None, prefix=()) -> UserError:
    """The most telling error of a pydantic ``ValidationError`` as a :class:`UserError`."""
    err = sorted(exc.errors(), key=lambda e: _ORDER.get(e["type"], 2))[0]
    path = _data_path(err["loc"], data)
    full = list(prefix) + path
    key = ".".join(str(p) for p in full) or None
    line = document.line(full) if document is not None and full else None
    return UserError(_message(err, model, path), where, key=key, line=line)


def _data_path(loc, data) -> list:
    """The parts of pydantic's ``loc`` that are keys or indices of the data (not union tags)."""
    out, cur = [], data
    for part in loc:
        if isinstance(cur, dict) and part in cur:
            out.append(part)
            cur = cur[part]
        elif isinstance(cur, (list, tuple)) and isinstance(part, int) and 0 <= part < len(cur):
            out.append(part)
            cur = cur[part]
        elif isinstance(part, str) and not _is_tag(part):
            out.append(part)               # a missing key: not in the data
            cur = None
    return out


def _is_tag(part: str) -> bool:
    """pydantic's labels of union members and validators (``list[str]``, ``DataFile``, ...)."""
    return ("[" in part or "-" in part or part[:1].isupper()
            or part in ("str", "int", "float", "bool", "dict", "list", "tuple"))


def _message(err, model, path) -> str:
    etype = err["type"]
    value = err.get("input")
    ctx = err.get("ctx") or {}
    if etype == "extra_forbidden":
        parent = model_at(model, path[:-1])
        known = list(parent.model_fields) if parent else []
        name = str(path[-1]) if path else "?"
        close = difflib.get_close_matches(name, known, n=1, cutoff=0.5)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return f"unknown key {name!r}{hint}; allowed here: {', '.join(known)}"
    if etype == "missing":
        return f"required key {str(path[-1])!r} missing" if path else "required key missing"
    if etype in _TYPE_WORDS:
        return f"expected {_TYPE_WORDS[etype]}, got {show(value)}"
    if etype in _BOUNDS:
        op, k = _BOUNDS[etype]
        return f"must be {op} {ctx.get(k)}, got {show(value)}"
    if etype == "literal_error":
        return f"must be {ctx.get('expected')}, got {show(value)}"
    if etype in ("too_short", "too_long"):
        return f"{err['msg'][0].lower()}{err['msg'][1:]}"
    if etype in ("value_error", "assertion_error"):
        msg = str(ctx.get("error", err["msg"]))
        return msg.removeprefix("Value error, ").removeprefix("Assertion failed, ")
    return f"{err['msg']}, got {show(value)}"


def model_at(model, path):
    """The model class that describes the mapping at ``path`` below ``model`` (or None)."""
    for part in path:
        if isinstance(part, int):      # an item of a list: the model stays the item's type
            continue
        field = getattr(model, "model_fields", {}).get(part)
        if field is None:
            return None
        model = _model_in(field.annotation)
        if model is None:
            return None
    return model


def _model_in(ann) -> Any:
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for arg in getattr(ann, "__args__", ()) or ():
        found = _model_in(arg)
        if found is not None:
            return found
    meta = getattr(ann, "__origin__", None)
    if isinstance(meta, type) and issubclass(meta, BaseModel):
        return meta
    return None
