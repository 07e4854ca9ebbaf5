"""Names that YAML 1.1 reads as booleans, found in the YAML text before anyone parses it.

rcl (``--params-file``) and YAML 1.1 loaders read an unquoted ``y``, ``n``, ``yes``,
``no``, ``on`` or ``off`` as a boolean: a variable named ``y`` in ``cv_names: [y, T]``
arrives as ``[True, 'T']`` and the node can only say that it got ``True``. This module
reads the text itself (PyYAML's composer keeps each scalar's quoting style) and refuses
such a word where a name is expected, in a list or as a mapping key, with the line and a
fix (quote it). ``true`` and ``false`` are left alone: nobody names a variable that.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import yaml

from chem_apc.errors import ConfigError

YAML11_BOOLEAN_WORDS = frozenset({"y", "n", "yes", "no", "on", "off"})
"""Plain scalars (any case) that a YAML 1.1 reader turns into a boolean."""


def _plain_boolean(node: yaml.Node) -> bool:
    return (
        isinstance(node, yaml.ScalarNode)
        and node.style is None
        and node.value.lower() in YAML11_BOOLEAN_WORDS
    )


def _walk(node: yaml.Node, path: str) -> Iterator[tuple[str, yaml.Node]]:
    """(path, scalar node) of every plain boolean word in a list or as a mapping key."""
    if isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            where = f"{path}[{i}]"
            if _plain_boolean(item):
                yield where, item
            yield from _walk(item, where)
    elif isinstance(node, yaml.MappingNode):
        for key, value in node.value:
            label = key.value if isinstance(key, yaml.ScalarNode) else "?"
            where = f"{path}.{label}" if path else label
            if _plain_boolean(key):
                yield where, key
            yield from _walk(value, where)


def boolean_names(text: str) -> list[str]:
    """One line per unquoted YAML 1.1 boolean word used as a name in ``text`` (empty if
    none, or if the text is not YAML at all: its reader reports that)."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return []
    if root is None:
        return []
    return [
        f"line {node.start_mark.line + 1}: {where} is {node.value!r}"
        for where, node in _walk(root, "")
    ]


def check_yaml_names(text: str, source: str = "YAML") -> str:
    """``text``, checked: raise :class:`ConfigError` when it uses ``y``, ``n``, ``yes``,
    ``no``, ``on`` or ``off`` unquoted as a name (in a list or as a key), saying to quote
    it."""
    found = boolean_names(text)
    if not found:
        return text
    words = sorted({line.rsplit(" is ", 1)[1] for line in found})
    raise ConfigError(
        f"{source}: {'; '.join(found)}: YAML 1.1 readers (rcl's, PyYAML's) turn unquoted "
        f"{', '.join(words)} into a boolean; quote each name ('y', \"on\") or write "
        "true/false where a boolean is meant"
    )


def check_yaml_file(path: str | Path) -> None:
    """:func:`check_yaml_names` on a file (a file that cannot be read is left to its
    reader, which says so)."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError):
        return
    check_yaml_names(text, str(path))


def params_files(argv: Sequence[str]) -> list[str]:
    """The paths given with ``--params-file`` in a node's command line."""
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]


def check_params_files(argv: Sequence[str]) -> None:
    """:func:`check_yaml_file` on every ``--params-file`` of ``argv``."""
    for path in params_files(argv):
        check_yaml_file(path)
