"""How a benchmark hands back its result (benchmark-only): the Markdown table to stdout and, where
asked for, to ``--markdown``, and the JSON document to ``--json`` (NaN-free, through
:func:`outputs.write_json`). Both paths are checked before the benchmark runs
(:func:`outputs.check_cli_outputs`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["publish"]


def publish(text: str, doc: Any, *, markdown: Path | str | None = None, json: Path | str | None = None) -> None:
    """Print ``text``; write it (plus a newline) to ``markdown`` and ``doc`` to ``json`` where given."""
    from outputs import write_json

    print(text)
    if markdown:
        Path(markdown).write_text(text + "\n")
    if json:
        write_json(json, doc)
