"""The declared names of a mechanism: ``parameter_names``, ``input_kinds``, ... read off its mappings."""

from __future__ import annotations


class _Declared:
    """``parameter_names``, ``parameter_kinds``, ...: the names or kinds of a declared mapping,
    read on the class as on the instance (whose ``__init__`` may declare its own)."""

    def __init__(self, attr: str, part: str):
        self.attr, self.part = attr, part
        self.key = f"{attr}.{part}"
        self.__doc__ = f"The {part} of ``{attr}``, in order."

    def __get__(self, obj, owner):
        if obj is not None:
            cached = obj.__dict__.get("_declared")
            if cached is not None:       # fixed once Mechanism.__init__ has checked them
                return cached[self.key]
        target = owner if obj is None else obj
        value = getattr(target, self.attr)
        if value is None and self.attr == "constraints":
            value = target.outputs        # measured minus computed outputs
        return tuple(value) if self.part == "names" else tuple(value.values())
