r"""Reading a results file (or shard) of ``gen2sm eval``: JSON lines, the last of which a crash may have cut.

``gen2sm eval`` appends one JSON object per line and flushes it at once (:mod:`gen2sm.eval.runner`),
so a run killed mid-write leaves at most one **unfinished last line**: the file does not end with a
newline and its last line is not JSON. :func:`read_result_lines` leaves that line out and says so;
any other line that is not a JSON object is refused. Both the runner (resuming) and
``gen2sm report`` (:mod:`gen2sm.eval.report`) read results through it, so they agree on what a
file holds.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

__all__ = ["ResultLines", "read_result_lines"]


@dataclasses.dataclass(frozen=True)
class ResultLines:
    """The JSON lines of a results file.

    Attributes:
        rows: ``(line number, object)`` of every non-blank line, in file order (numbers from 1).
        unfinished: the number of an unfinished last line that was left out, or ``None``.
    """

    rows: list[tuple[int, dict[str, Any]]]
    unfinished: int | None = None


def read_result_lines(path: str | os.PathLike) -> ResultLines:
    """The JSON objects of a results file, one per line (module docstring).

    Args:
        path: a ``.jsonl`` results file or shard.

    Returns:
        The :class:`ResultLines`.

    Raises:
        ValueError: the file is missing, or a line other than an unfinished last one is not a JSON object.

    Example:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     p = Path(d) / "r.jsonl"
        ...     _ = p.write_text('{"kind": "header"}\\n{"kind": "pair", "obj')  # killed mid-write
        ...     found = read_result_lines(p)
        >>> [n for n, _ in found.rows], found.unfinished
        ([1], 2)
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"results file {p} does not exist")
    text = p.read_text()
    lines = text.splitlines()
    rows: list[tuple[int, dict[str, Any]]] = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            if n == len(lines) and not text.endswith("\n"):
                return ResultLines(rows, unfinished=n)  # the line being written when the process died
            raise ValueError(f"{p}:{n}: not a JSON line ({exc.msg}); is this a gen2sm results file?") from exc
        if not isinstance(row, dict):
            raise ValueError(f"{p}:{n}: not a JSON object (got {type(row).__name__}); is this a gen2sm results file?")
        rows.append((n, row))
    return ResultLines(rows)
