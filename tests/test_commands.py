"""The ``viperx-pour`` console script: each command runs its module's CLI (the same parser as the
``python -m`` form), an unknown one is refused with the list, and pyproject installs it."""

from __future__ import annotations

import importlib
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from tour.commands import COMMANDS, main

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_each_command_is_its_modules_cli(name, capsys):
    module, before, _ = COMMANDS[name]
    with pytest.raises(SystemExit) as exc:
        main([name, "--help"])
    assert exc.value.code == 0
    usage = capsys.readouterr().out
    with pytest.raises(SystemExit):
        importlib.import_module(module).main([*before, "--help"])
    assert capsys.readouterr().out == usage  # the very same parser


def test_no_command_or_an_unknown_one_lists_them(capsys):
    assert main([]) == 2 and "expert" in capsys.readouterr().out
    assert main(["pour-everything"]) == 2
    err = capsys.readouterr().err
    assert "unknown command 'pour-everything'" in err and "identify" in err


def test_pyproject_installs_the_command():
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    module, func = scripts["viperx-pour"].split(":")
    assert getattr(importlib.import_module(module), func) is main
    installed = Path(sys.executable).parent / "viperx-pour"
    if not installed.exists():
        pytest.skip("the package is not installed in this environment (make install installs it)")
    res = subprocess.run([str(installed), "expert", "--help"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "--perception" in res.stdout
