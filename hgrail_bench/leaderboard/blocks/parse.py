"""A results block of a Markdown file: its marker, the parser that finds the blocks and
their ``key=value`` arguments, and what the blocks' renderers share (a table's header
lines, the short names of the curves, the files a block reads from the repository root).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ...errors import UserError

BLOCK = re.compile(
    r"^(?P<indent> *)<!-- results:(?P<kind>[\w-]+)(?P<args>[^\n]*?) -->\n"
    r"(?P<body>.*?)^(?P=indent)<!-- /results -->$",
    re.M | re.S,
)
#: ``task`` -> ``task_competence``: the short names of the curves in ``columns=``
SHORT = {"task": "task_competence", "skill": "skill_competence", "train": "train_success"}


@dataclass(frozen=True)
class Block:
    """One marked block of a Markdown file: where it is and what it asks for."""

    path: Path
    line: int
    kind: str
    args: dict[str, str]
    indent: str
    start: int
    end: int
    body: str

    def where(self) -> str:
        return f"{self.path}:{self.line}"


def blocks(path: Path, text: str) -> Iterator[Block]:
    """The results blocks of one Markdown file, in order."""
    for match in BLOCK.finditer(text):
        line = text.count("\n", 0, match.start()) + 1
        args: dict[str, str] = {}
        for word in match["args"].split():
            key, sep, value = word.partition("=")
            if not sep or not value:
                raise UserError(f"{path}:{line}: results block argument {word!r}: use key=value")
            args[key] = value
        start, end = match.span("body")
        yield Block(path, line, match["kind"], args, match["indent"], start, end, match["body"])


#: one cell of a table, from an entry (or a row of a committed file)
Cell = Callable[[Mapping[str, Any]], str]


def curve_key(name: str) -> str:
    """A curve's key from its short name in a block's arguments (:data:`SHORT`), or as given."""
    return SHORT.get(name, name)


def table_header(header: Sequence[str]) -> list[str]:
    """A Markdown table's header and rule lines."""
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]


def repo_path(block: Block, root: Path, name: str) -> Path:
    """The file or directory ``name`` (from the repository root) of a block."""
    if not name:
        raise UserError(f"{block.where()}: give the path of its data (from the repository root)")
    path = root / name
    if not path.exists():
        raise UserError(f"{block.where()}: {name}: no such file or directory")
    return path


def json_file(block: Block, root: Path) -> Any:
    path = repo_path(block, root, block.args.get("file", ""))
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise UserError(f"{block.where()}: {path}: not readable JSON ({error})") from None
