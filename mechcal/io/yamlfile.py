"""The one YAML front end: pipelines, design files and mechanism files are read here.

* PyYAML's safe loader only (no tags that build Python objects);
* a key given twice in one mapping is an error naming both lines;
* numbers are read as YAML 1.2 reads them: ``1e-3`` is the number it looks
  like (YAML 1.1 would read it as text), everywhere;
* what a file can make us compute is bounded: its size, its nesting depth and
  the size of the document once aliases are expanded (an alias "bomb" is
  refused before anything walks it);
* the parsed nodes are kept, so that a later check (a settings model, the
  expression language) can name the line of a key.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import yaml

from ..errors import UserError
from .userfiles import read_bytes

#: Largest YAML file read (bytes).
MAX_BYTES = 4 * 2**20
#: Deepest nesting of mappings and lists.
MAX_DEPTH = 64
#: Most nodes a document may have with every alias expanded.
MAX_NODES = 200_000

# YAML 1.2 core schema floats (with or without a dot; exponent sign optional).
_FLOAT = re.compile(r"""^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?
                      |[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$""", re.X)


class _Loader(yaml.SafeLoader):
    """The safe loader with YAML 1.2 floats and no duplicate keys."""


# Replace the float resolver (YAML 1.1 needs a dot in the mantissa).
_Loader.yaml_implicit_resolvers = {k: [r for r in v if r[0] != "tag:yaml.org,2002:float"]
                                   for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


@dataclass(frozen=True)
class Document:
    """A parsed YAML document and where its keys are.

    Attributes
    ----------
    data : object
        The content (mappings, lists, strings, numbers, booleans, None).
    root : yaml.Node or None
        The node tree, for :meth:`line`.
    source : str
        The file name (or a label), for messages.
    sha256 : str
        Hash of the bytes read ("" for a document built from text in memory).
    lines : tuple of str
        The text's lines (for messages that quote a line).
    """

    data: Any
    root: Any
    source: str
    sha256: str = ""
    lines: tuple = ()

    def node(self, path: Sequence) -> Any:
        """The node at ``path`` (keys and list indices), or None."""
        node = self.root
        for part in path:
            if isinstance(node, yaml.MappingNode):
                node = next((v for k, v in node.value
                             if isinstance(k, yaml.ScalarNode) and k.value == str(part)), None)
            elif (isinstance(node, yaml.SequenceNode) and isinstance(part, int)
                  and 0 <= part < len(node.value)):
                node = node.value[part]
            else:
                return None
            if node is None:
                return None
        return node

    def key_node(self, path: Sequence) -> Any:
        """The node of the last key of ``path`` (where a key starts), or the value's node."""
        if path:
            parent = self.node(path[:-1])
            if isinstance(parent, yaml.MappingNode):
                for k, _ in parent.value:
                    if isinstance(k, yaml.ScalarNode) and k.value == str(path[-1]):
                        return k
        return self.node(path)

    def line(self, path: Sequence) -> int | None:
        """1-based line of the key at ``path`` (or of the item), None if unknown."""
        node = self.key_node(path)
        return None if node is None else node.start_mark.line + 1


def read_text(path, what: str = "file") -> tuple[str, str]:
    """``(text, sha256)`` of a UTF-8 text file, with the size limit; a clear error otherwise."""
    path = Path(path)
    where = str(path)
    raw = read_bytes(path, where, what=what, limit=MAX_BYTES)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise UserError(f"not UTF-8 text (byte {exc.start})", where) from None
    return text, hashlib.sha256(raw).hexdigest()


def load_file(path, what: str = "file") -> Document:
    """Read and parse a YAML file (see the module docstring for what is refused)."""
    text, digest = read_text(path, what)
    return load_text(text, str(path), digest)


def load_text(text: str, source: str, sha256: str = "") -> Document:
    """Parse YAML text; ``source`` names it in messages."""
    loader = None
    try:
        loader = _Loader(text)       # the reader refuses control characters (NUL) right here
        root = loader.get_single_node()
        if root is not None:
            _check_nodes(root, source)
        data = loader.construct_document(root) if root is not None else None
    except UserError:
        raise
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        pos = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        if isinstance(exc, yaml.reader.ReaderError):          # a character the reader refuses
            pos = f" at line {text.count(chr(10), 0, exc.position) + 1}"
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise UserError(f"not valid YAML{pos}: {problem}", source) from None
    except RecursionError:
        raise UserError(f"nested more than {MAX_DEPTH} levels deep (line {_too_deep_line(text)})",
                        source) from None
    finally:
        if loader is not None:
            loader.dispose()
    return Document(data, root, source, sha256, tuple(text.splitlines()))


def _too_deep_line(text: str) -> int:
    """The line where nesting first exceeds ``MAX_DEPTH``, from the event stream (not recursive)."""
    depth = 0
    try:
        for event in yaml.parse(text, Loader=_Loader):
            if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                depth += 1
                if depth > MAX_DEPTH:
                    return event.start_mark.line + 1
            elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
                depth -= 1
    except yaml.YAMLError:
        pass
    return 1


def _check_nodes(root, source):
    """Depth, expanded size and duplicate keys, over the node graph (aliases are shared nodes)."""
    sizes: dict[int, int] = {}
    # Iterative post-order walk: the size of a node counts its children with repeats.
    stack = [(root, 1, "", False)]
    while stack:
        node, depth, path, done = stack.pop()
        if depth > MAX_DEPTH:
            raise UserError(f"nested more than {MAX_DEPTH} levels deep (line {node.start_mark.line + 1})",
                            source, key=path or None)
        if isinstance(node, yaml.ScalarNode):
            sizes[id(node)] = 1
            continue
        children = [v for kv in node.value for v in kv] if isinstance(node, yaml.MappingNode) \
            else list(node.value)
        if not done:
            if id(node) in sizes:
                continue
            sizes[id(node)] = -1                          # on the stack: a cycle if met again
            stack.append((node, depth, path, True))
            if isinstance(node, yaml.MappingNode):
                _no_duplicates(node, source, path)
            for j, child in enumerate(children):
                if sizes.get(id(child)) == -1:
                    raise UserError("a recursive alias (a node contains itself)", source,
                                    key=path or None)
                if id(child) not in sizes:
                    label = _label(node, j)
                    stack.append((child, depth + 1, f"{path}.{label}" if path else label, False))
            continue
        total = 1 + sum(sizes[id(c)] for c in children)
        if total > MAX_NODES:
            raise UserError(f"expands to more than {MAX_NODES} values (aliases that repeat "
                            f"aliases?); refused", source, key=path or None)
        sizes[id(node)] = total


def _label(node, j) -> str:
    if isinstance(node, yaml.MappingNode):
        k, _ = node.value[j // 2]
        return str(k.value) if isinstance(k, yaml.ScalarNode) else "?"
    return str(j)


def _no_duplicates(node, source, path):
    seen = {}
    for k, _ in node.value:
        if not isinstance(k, yaml.ScalarNode):
            continue
        if k.value in seen:
            key = f"{path}.{k.value}" if path else k.value
            raise UserError(f"duplicate key {k.value!r} (line {k.start_mark.line + 1}; first at line "
                            f"{seen[k.value] + 1})", source, key=key)
        seen[k.value] = k.start_mark.line
