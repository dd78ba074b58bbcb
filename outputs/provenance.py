"""Where a number came from: the CPU, the library versions and the git commit."""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata
from pathlib import Path

__all__ = ["provenance"]

_LIBRARIES = ("mujoco", "numpy", "scipy", "sympy", "gymnasium", "stable-baselines3", "torch")


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def _git_commit() -> tuple[str | None, list[str]]:
    """The commit of the checkout this code runs from (``-dirty`` if files have local changes
    or untracked, not ignored files exist) and the paths of those files."""
    root = Path(__file__).resolve().parent.parent
    try:
        sha = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
        )
        if sha.returncode != 0:
            return None, []
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=normal"],
            capture_output=True, text=True, timeout=10,
        )
        changed = [line[3:] for line in dirty.stdout.splitlines() if line.strip()]
        return sha.stdout.strip() + ("-dirty" if changed else ""), changed
    except (OSError, subprocess.SubprocessError):
        return None, []


def provenance() -> dict:
    """``{"cpu", "cores", "python", "platform", "versions": {...}, "git_commit", "git_changed"}``.

    ``git_commit`` is None outside a git checkout (e.g. an installed wheel); with local
    changes it ends in ``-dirty`` and ``git_changed`` lists the changed and untracked files. A
    library that is not installed is left out of ``versions``.
    """
    import os

    versions = {}
    for lib in _LIBRARIES:
        try:
            versions[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            pass
    commit, changed = _git_commit()
    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": versions,
        "git_commit": commit,
        "git_changed": changed,
    }
