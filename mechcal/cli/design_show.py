"""``mechcal design show NAME``: a mechanism's packaged design, and where it lives."""

from __future__ import annotations

from pathlib import Path

from .options import add_option_argument, build


def add(inner) -> None:
    show = inner.add_parser("show", help="print a mechanism's packaged (default) design and where it lives",
                            description="Print the design a mechanism uses when none is given: its file "
                                        "(with the file's comments) and path, or the design built in code, "
                                        "then the options with their values.  A copy is a starting point "
                                        "for --design FILE; a file without 'nominal' changes the packaged "
                                        "design's options or sections only.")
    show.add_argument("name", help="a registered mechanism (mechcal plugins lists them) or a mechanism file")
    add_option_argument(show)
    show.set_defaults(handler=_show)


def _show(args) -> int:
    from ..api import load_mechanism
    from ..io.exports import design_yaml
    from ..io.yamlfile import read_text
    from ..stages.calibration.rebuild import plain

    symbolic = args.name if Path(args.name).suffix.lower() in (".yaml", ".yml") else None
    mech = build(load_mechanism, None if symbolic else args.name, None, args.options, symbolic=symbolic)
    design = mech.design
    source = Path(str(design.source))
    if source.is_file() and symbolic is None:
        text, _ = read_text(source, "design file")
        head = f"# {mech.name}: the packaged design, {source.resolve()}"
    else:
        mapping = {"units": dict(design.units), "nominal": dict(design.nominal),
                   **plain(dict(design.options)),
                   **plain({k: v for k, v in design.extras.items() if k != "description"})}
        if design.input_ranges:
            mapping["input_ranges"] = {k: list(v) for k, v in design.input_ranges.items()}
        text = design_yaml(mapping).decode("utf-8")
        head = (f"# {mech.name}: the design of the mechanism file {Path(symbolic).resolve()} (its "
                f"parameters' values), as a design file" if symbolic else
                f"# {mech.name}: the design built in code by {type(mech).__name__}.default_design() "
                f"(no file)")
    print(head)
    print(text.rstrip("\n"))
    if design.options:
        given = ", ".join(f"{k}={plain(v)!r}" for k, v in design.options.items())
        print(f"# options (defaults filled in{', with --option' if args.options else ''}): {given}")
    return 0
