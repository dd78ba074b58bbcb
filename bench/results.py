"""Rerun the README's figure commands into ``docs/`` (``make results``), or list them.

The README's commands write into ``out/``: tables' JSON into ``out/results/`` and figures into
``out/img/``, so that trying one never touches a tracked file. ``docs/results/`` and ``docs/img/``
hold the files the README's numbers come from; this command reruns the README's own commands
(read from README.md: every ``python -m`` line of a bash block or an inline code span whose
output options write under ``out/results/`` or ``out/img/``, with the commands before it in its
block whose output it reads) with those two folders mapped to ``docs/results/`` and ``docs/img/``, after printing every
file it will rewrite::

    python -m bench.results --list                  # the commands and what each rewrites
    python -m bench.results --only perception       # the commands whose text contains a word
    make results                                    # all of them (hours on a 2-core machine)

Run it from the repository root (it runs the commands there, one after another).
"""

from __future__ import annotations

import argparse
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: README output folder -> the tracked folder it stands for.
FOLDERS = {"out/results/": "docs/results/", "out/img/": "docs/img/"}


@dataclass(frozen=True)
class Command:
    """One README command: its text (continuation lines joined), what it writes under the
    mapped folders (README paths), and the line it starts on."""

    text: str
    writes: tuple[str, ...]
    line: int

    def mapped(self) -> str:
        """The command with the README folders replaced by the tracked ones."""
        return tracked(self.text)


def tracked(text: str) -> str:
    """``text`` with each README output folder replaced by the tracked folder it stands for."""
    for a, b in FOLDERS.items():
        text = text.replace(a, b)
    return text


#: The options whose value is a file the command writes.
OUTPUT_FLAGS = ("--json", "--plot", "--picture", "--out", "--video", "--still", "--rerun", "--write-model")


def _paths(text: str) -> list[str]:
    return re.findall(r"(?<![\w/.])out/[\w./{},-]+", text)


def _written(text: str) -> list[str]:
    """The README paths under ``out/`` that ``text`` writes (the values of :data:`OUTPUT_FLAGS`)."""
    words = shlex.split(text)
    return [v for f, v in zip(words, words[1:]) if f in OUTPUT_FLAGS and v.startswith("out/")]


def _blocks(readme: str) -> list[list[tuple[int, str]]]:
    """The README's bash code blocks as (line number, command) lists (``\\`` continuations joined,
    comments dropped), and each inline ``python -m`` code span as a block of its own."""
    blocks, cur, pending, start, inside = [], [], "", 0, False
    for n, raw in enumerate(readme.splitlines(), 1):
        if raw.startswith("```"):
            if inside:
                blocks.append(cur)
                cur = []
            inside = raw.strip() == "```bash" if not inside else False
            continue
        if inside:
            line = raw.split(" #")[0].rstrip() if not raw.lstrip().startswith("#") else ""
            if not line and not pending:
                continue
            if not pending:
                start = n
            if line.endswith("\\"):
                pending += line[:-1].strip() + " "
                continue
            cur.append((start, (pending + line.strip()).strip()))
            pending = ""
        else:
            for span in re.findall(r"`(python -m [^`]+)`", raw):
                blocks.append([(n, span)])
    return blocks


def readme_commands(readme: str) -> list[Command]:
    """The README's commands that write a tracked figure or table (see the module doc), in order."""
    chosen: list[Command] = []
    for block in _blocks(readme):
        picked: list[int] = []
        for i, (_, text) in enumerate(block):
            if any(p.startswith(tuple(FOLDERS)) for p in _written(text)):
                picked.append(i)
        # The commands before a picked one in its block that write a file it reads (a log, a fit).
        needed = set(picked)
        for i in sorted(picked, reverse=True):
            reads = set(_paths(block[i][1])) - set(_written(block[i][1]))
            for j in range(i):
                if set(_written(block[j][1])) & reads and block[j][1].startswith("python -m"):
                    needed.add(j)
        for i in sorted(needed):
            line, text = block[i]
            if text.startswith("python -m"):
                writes = tuple(p for p in _written(text) if p.startswith(tuple(FOLDERS)))
                chosen.append(Command(text=text, writes=writes, line=line))
    return chosen


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.results", description=__doc__.split("\n\n")[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--list", action="store_true", help="print the commands and the files each rewrites")
    g.add_argument("--only", metavar="WORD", help="run the commands whose text contains WORD")
    g.add_argument("--all", action="store_true", help="run every command (hours)")
    a = p.parse_args(argv)
    commands = readme_commands((ROOT / "README.md").read_text())
    if a.only:
        commands = [c for c in commands if a.only in c.text]
        if not commands:
            p.error(f"--only {a.only!r}: no README figure command contains it (see --list)")
    for c in commands:
        rewrites = ", ".join(tracked(w) for w in c.writes) or "(an input of the next)"
        print(f"README line {c.line}: {c.mapped()}\n    rewrites: {rewrites}")
    if a.list:
        return 0
    for c in commands:
        print(f"\n$ {c.mapped()}", flush=True)
        for w in _written(c.text):  # an input for the next command, in out/ (its folder made here)
            (ROOT / w).parent.mkdir(parents=True, exist_ok=True)
        rc = subprocess.run([sys.executable, *shlex.split(c.mapped())[1:]], cwd=ROOT).returncode
        if rc != 0:
            print(f"stopped: README line {c.line} exited {rc}", file=sys.stderr)
            return rc
    return 0


if __name__ == "__main__":
    sys.exit(main())
