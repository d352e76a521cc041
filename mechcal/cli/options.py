"""``--option NAME=VALUE`` (repeatable): a mechanism's design options from the command line.

One parser for every command that builds a mechanism (``simulate``,
``plugins --check``, ``design show``): the value is read as a YAML scalar or
flow collection (``legs=7``, ``encoder=O54``, ``assembly_mode=-1``,
``home={z: 500}``; safe loader, never evaluated) and the mechanism's options
model checks it, as it checks a design file's options.
"""

from __future__ import annotations

from ..errors import UserError

FLAG = "--option"


def add_option_argument(parser) -> None:
    """Add ``--option NAME=VALUE`` (repeatable) to ``parser``."""
    parser.add_argument(FLAG, action="append", default=[], metavar="NAME=VALUE", dest="options",
                        help="a design option of the mechanism, over the design's (repeatable; e.g. "
                             "--option legs=7; 'mechcal design show NAME' lists the design's options)")


def parse_options(items) -> dict:
    """``["legs=7", ...]`` -> ``{"legs": 7, ...}`` (UserError naming ``--option`` for a bad item)."""
    from ..io.yamlfile import load_text

    out = {}
    for item in items or ():
        name, sep, text = str(item).partition("=")
        name = name.strip()
        if not sep or not name.isidentifier():
            raise UserError(f"expected NAME=VALUE (e.g. legs=7), got {item!r}", FLAG)
        if name in out:
            raise UserError(f"option {name!r} given twice", FLAG)
        value = load_text(text, f"{FLAG} {name}").data if text.strip() else None
        if value is None:
            raise UserError(f"option {name!r} has no value (e.g. {name}=7)", FLAG)
        out[name] = value
    return out


def build(load, name, design=None, options=(), symbolic=None):
    """``load(name, design, symbolic=..., **options)`` with the options' errors naming ``--option``."""
    opts = parse_options(options)
    kwargs = {"symbolic": symbolic} if symbolic is not None else {}
    try:
        return load(name, design, **kwargs, **opts)
    except UserError as exc:
        raise option_error(exc) from None


def option_error(exc: UserError) -> UserError:
    """A keyword option's error (key ``options.NAME``, or an unknown option) as one naming ``--option``."""
    key = str(exc.key or "")
    if key.startswith("options.") or (exc.where is None and "unknown option" in exc.bare_message):
        return UserError(exc.bare_message, f"{FLAG} {key.removeprefix('options.')}".strip())
    return exc
