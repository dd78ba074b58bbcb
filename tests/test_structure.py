"""The project's layering and its one-home facts (issue 12).

Imports run one way: assets -> dynamics -> envs -> training, with recording below everything it
draws (it is handed what to draw). The check walks every module's AST, so an import inside a
function counts as much as one at the top.

The one allowed exception is :data:`SCRIPT_EXCEPTIONS`: the module-level
``if __name__ == "__main__":`` block of ``envs/expert.py``. ``python -m envs.expert`` is a
published entry point, but the runner and CLI it starts live in ``training`` (above ``envs``),
and an entry point named ``envs.expert`` can only be a file under ``envs``. The block runs only
when the file is run as a program, so no library code depends on it. Every other
``__main__`` block is held to the layering like the rest of its file.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import mujoco
import pytest

from assets import ARM_JOINTS, load_model

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("assets", "dynamics", "envs", "training", "recording", "outputs", "tour")

#: package -> the project packages it must never import.
FORBIDDEN = {
    "recording": {"dynamics", "envs", "training", "tour"},
    "dynamics": {"envs", "training", "tour"},
    "envs": {"training", "tour"},
    "outputs": {"assets", "dynamics", "envs", "training", "recording", "tour"},
    "assets": {"dynamics", "envs", "training", "recording", "tour"},
    "training": {"tour"},
}


#: file -> (package its ``__main__`` block may import although the layering forbids it, why).
SCRIPT_EXCEPTIONS = {
    "envs/expert.py": ("training", "python -m envs.expert runs training.expert_runner.main (the entry point's old name)"),
}


def _package_of(module: str) -> str:
    return module.split(".", 1)[0]


def imported_packages(path: Path, package: str) -> list[tuple[int, str]]:
    """(line, top-level package) of every import in the file at ``path`` (relative ones resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    script = {id(n) for block in tree.body if _is_main_block(block) for n in ast.walk(block)}
    out = []
    for node in ast.walk(tree):
        if id(node) in script:
            continue
        if isinstance(node, ast.Import):
            out += [(node.lineno, _package_of(a.name)) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: inside the file's own package
                out.append((node.lineno, package))
            elif node.module:
                out.append((node.lineno, _package_of(node.module)))
    return out


def script_imported_packages(path: Path, package: str) -> list[tuple[int, str]]:
    """(line, top-level package) of every import inside the file's module-level ``__main__`` block."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for block in tree.body:
        if not _is_main_block(block):
            continue
        for node in ast.walk(block):
            if isinstance(node, ast.Import):
                out += [(node.lineno, _package_of(a.name)) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                out.append((node.lineno, package if node.level else _package_of(node.module or "")))
    return out


def _is_main_block(node: ast.stmt) -> bool:
    """``if __name__ == "__main__":`` at module level."""
    return (isinstance(node, ast.If) and isinstance(node.test, ast.Compare)
            and isinstance(node.test.left, ast.Name) and node.test.left.id == "__name__"
            and len(node.test.comparators) == 1 and isinstance(node.test.comparators[0], ast.Constant)
            and node.test.comparators[0].value == "__main__")


def _modules(package: str) -> list[Path]:
    root = REPO / package
    if root.is_dir():
        return sorted(root.rglob("*.py"))
    single = REPO / f"{package}.py"
    return [single] if single.is_file() else []


def layering_violations() -> list[str]:
    bad = []
    for package, forbidden in FORBIDDEN.items():
        for path in _modules(package):
            rel = path.relative_to(REPO).as_posix()
            allowed = SCRIPT_EXCEPTIONS.get(rel, (None,))[0]
            for line, imported in imported_packages(path, package):
                if imported in forbidden:
                    bad.append(f"{rel}:{line} imports {imported}")
            for line, imported in script_imported_packages(path, package):
                if imported in forbidden and imported != allowed:
                    bad.append(f"{rel}:{line} imports {imported} (in its __main__ block)")
    return bad


def test_imports_run_one_way():
    assert layering_violations() == []


def test_the_layering_check_sees_a_violation(tmp_path):
    """The walker finds imports at any depth, absolute and inside functions."""
    f = tmp_path / "m.py"
    f.write_text("import numpy\n\ndef g():\n    from dynamics.identification.trials import trial_model\n    import envs.scene\n"
                 "\nif __name__ == '__main__':\n    import training\n")
    assert sorted(p for _, p in imported_packages(f, "recording")) == ["dynamics", "envs", "numpy"]


def test_the_one_script_exception_is_still_needed():
    """envs/expert.py is the only file whose ``__main__`` block may import upward, and it does
    (so the exception is dropped once the entry point no longer needs it)."""
    assert list(SCRIPT_EXCEPTIONS) == ["envs/expert.py"]
    for rel, (allowed, _why) in SCRIPT_EXCEPTIONS.items():
        package = rel.split("/", 1)[0]
        assert allowed in {p for _, p in script_imported_packages(REPO / rel, package)}, rel
        assert allowed in FORBIDDEN[package], rel


def test_every_package_is_checked():
    for package in PACKAGES:
        assert _modules(package), f"no modules found for {package}"


def test_arm_joints_are_the_mjcf_hinges():
    """The one list of arm joint names is the arm model's hinge joints, base to tip."""
    m = load_model("arm")
    hinges = tuple(m.joint(j).name for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE)
    assert ARM_JOINTS == hinges


@pytest.mark.parametrize("name", ["dynamics.eom.derive", "envs.kinematics"])
def test_arm_joints_have_one_home(name):
    import importlib

    mod = importlib.import_module(name)
    value = getattr(mod, "VX300S_ARM_JOINTS", None) or getattr(mod, "ARM_JOINTS")
    assert value is ARM_JOINTS


def readme_layout() -> dict[str, str]:
    """The README's layout table: path -> what it holds."""
    text = (REPO / "README.md").read_text()
    section = text.split("## Layout and development", 1)[1]
    rows = {}
    for line in section.splitlines():
        m = re.match(r"\| `([^`]+)` \| (.*) \|$", line)
        if m:
            rows[m.group(1)] = m.group(2)
        elif rows and not line.startswith("|"):
            break
    return rows


def test_readme_layout_matches_the_tree():
    rows = readme_layout()
    assert rows, "no layout table under '## Layout and development' in README.md"
    for path, text in rows.items():
        folder = REPO / path
        assert folder.is_dir(), f"README layout names {path}, which is not a folder"
        named = re.findall(r"`([\w*]+\.py)`", text)
        for name in named:  # every module it names is there (cli*.py: at least one)
            assert list(folder.rglob(name)), f"README layout: {path} has no {name}"
    packages = {p.parent.name + "/" for p in REPO.glob("*/__init__.py")} - {"build/"}
    assert packages <= set(rows), f"packages missing from the README layout: {sorted(packages - set(rows))}"
    assert {f"{p}/" for p in PACKAGES} <= set(rows)
