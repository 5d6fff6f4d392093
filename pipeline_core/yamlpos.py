"""YAML with positions: ``yaml.SafeLoader`` semantics, plus line:column of every key and item."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import yaml

Path = tuple[Any, ...]


@dataclass(frozen=True)
class Mark:
    file: str
    line: int  # 1-based, of the key (or of the item, in a list)
    col: int  # 1-based
    value_line: int | None = None  # where the value starts, for errors about the value
    value_col: int | None = None


def load_with_positions(text: str, file: str) -> tuple[Any, dict[Path, Mark]]:
    """Parse ``text`` like ``yaml.safe_load``; return (data, {path: Mark}).

    Raises ``yaml.YAMLError`` (with its own problem_mark) on malformed YAML.
    """
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        positions: dict[Path, Mark] = {}

        def mark(n: yaml.Node) -> Mark:
            return Mark(file, n.start_mark.line + 1, n.start_mark.column + 1)

        def walk(n: yaml.Node, path: Path) -> Any:
            positions.setdefault(path, mark(n))
            if isinstance(n, yaml.MappingNode):
                loader.flatten_mapping(n)
                out: dict[Any, Any] = {}
                for k_node, v_node in n.value:
                    key = loader.construct_object(k_node, deep=True)
                    if not isinstance(key, (str, int, float, bool)) and key is not None:
                        raise yaml.constructor.ConstructorError(
                            None, None, "a mapping key must be a scalar", k_node.start_mark
                        )
                    if key in out:
                        raise yaml.constructor.ConstructorError(
                            None, None, f"duplicate key {key!r}", k_node.start_mark
                        )
                    km, vm = mark(k_node), mark(v_node)
                    positions[path + (key,)] = Mark(file, km.line, km.col, vm.line, vm.col)
                    out[key] = walk(v_node, path + (key,))
                return out
            if isinstance(n, yaml.SequenceNode):
                return [walk(v, path + (i,)) for i, v in enumerate(n.value)]
            return loader.construct_object(n, deep=True)

        data = walk(node, ()) if node is not None else None
        return data, positions
    finally:
        loader.dispose()
