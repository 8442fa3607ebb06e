"""YAML reading with limits: file size, alias expansion, duplicate keys.

``yaml.safe_load`` accepts what a hostile or unlucky file can do to the code after it: a few
aliases can stand for a document of billions of nodes (the "billion laughs"; anything walking it,
such as schema validation, then runs out of time or memory), a 50 MB scalar is parsed in full, and
a key given twice silently keeps the last value. :func:`load_yaml_text` refuses all three with the
line to look at.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from pipeline.errors import PipelineError

# A drive.yaml or config.yaml is a few kB; these limits are three orders of magnitude above.
MAX_BYTES = 1_000_000
# Nodes of the document with every alias expanded (the structure a validator walks).
MAX_EXPANDED_NODES = 100_000


class _Loader(yaml.SafeLoader):
    """SafeLoader refusing duplicate mapping keys (naming the key and both lines)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            # Only the keys written in this mapping: a key overriding one merged in with
            # `<<: *anchor` is YAML's way of changing a copy, not a duplicate.
            own = [k for k, _ in node.value if k.tag != "tag:yaml.org,2002:merge"]
            seen: dict[Any, int] = {}
            for key_node in own:
                key = self.construct_object(key_node, deep=deep)
                try:
                    first = seen.get(key)
                except TypeError:       # an unhashable key: the base class reports it
                    break
                line = key_node.start_mark.line + 1
                if first is not None:
                    raise _Duplicate(f"duplicate key '{key}' at line {line} (first given at "
                                     f"line {first}); keep one of them")
                seen[key] = line
        return super().construct_mapping(node, deep=deep)


class _Duplicate(Exception):
    pass


def _expanded_size(node: yaml.Node, limit: int) -> int:
    """Number of nodes of ``node`` with aliases expanded, counting up to just past ``limit``."""
    memo: dict[int, int] = {}

    def size(n: yaml.Node, depth: int) -> int:
        if depth > 1000:
            raise _TooDeep()
        key = id(n)
        if key in memo:
            return memo[key]
        if isinstance(n, yaml.ScalarNode):
            total = 1
        else:
            total = 1
            children = (n.value if isinstance(n, yaml.SequenceNode)
                        else [c for pair in n.value for c in pair])
            for child in children:
                total += size(child, depth + 1)
                if total > limit:
                    break
        memo[key] = total
        return total

    return size(node, 0)


class _TooDeep(Exception):
    pass


def load_yaml_text(text: str, *, path: str | Path, max_expanded_nodes: int = MAX_EXPANDED_NODES) -> Any:
    """Parse one YAML document, refusing alias bombs, over-deep nesting and duplicate keys.

    Raises
    ------
    PipelineError
        Naming ``path`` and, where the parser knows it, the line.
    """
    try:
        loader = _Loader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                return None
            try:
                n = _expanded_size(node, max_expanded_nodes)
            except (_TooDeep, RecursionError):
                raise PipelineError("the YAML nests deeper than 1000 levels; a metadata file "
                                    "needs a few", file=path) from None
            if n > max_expanded_nodes:
                raise PipelineError(
                    f"the YAML expands to more than {max_expanded_nodes} values once its aliases "
                    f"(*name) are resolved (an alias bomb?); write the values out or remove the "
                    f"aliases", file=path)
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except _Duplicate as exc:
        raise PipelineError(f"not valid YAML here: {exc}", file=path) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise PipelineError(f"not valid YAML{where}: {problem}", file=path) from None
    except RecursionError:
        raise PipelineError("the YAML nests too deep to read; a metadata file needs a few levels",
                            file=path) from None


def read_yaml_file(path: str | Path, *, max_bytes: int = MAX_BYTES) -> Any:
    """Read and parse a YAML file with the limits of :func:`load_yaml_text` and a size limit.

    Raises
    ------
    PipelineError
        If the file is larger than ``max_bytes``, not UTF-8 or not acceptable YAML.
    OSError
        If it cannot be read at all.
    """
    path = Path(path)
    with open(path, "rb") as fh:       # OSError (missing, unreadable) is the caller's to word
        data = fh.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise PipelineError(f"the file is larger than {max_bytes:,} bytes; a metadata file is a "
                            f"few kB (is this the right file?)", file=path)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise PipelineError("not valid YAML: the file is not UTF-8 text", file=path) from None
    return load_yaml_text(text, path=path)
