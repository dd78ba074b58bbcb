"""The project's layering and its one-home facts (issue 12).

Imports run one way: assets -> dynamics -> envs -> training, with recording below everything it
draws (it is handed what to draw). The check walks every module's AST, so an import inside a
function, or in a ``__main__`` block, counts as much as one at the top: there is no exception.
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import mujoco
import numpy as np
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



def _package_of(module: str) -> str:
    return module.split(".", 1)[0]


def imported_packages(path: Path, package: str) -> list[tuple[int, str]]:
    """(line, top-level package) of every import in the file at ``path`` (relative ones resolved),
    its ``__main__`` block included."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, _package_of(a.name)) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: inside the file's own package
                out.append((node.lineno, package))
            elif node.module:
                out.append((node.lineno, _package_of(node.module)))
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
            for line, imported in imported_packages(path, package):
                if imported in forbidden:
                    bad.append(f"{rel}:{line} imports {imported}")
    return bad


def test_imports_run_one_way():
    assert layering_violations() == []


def test_the_layering_check_sees_a_violation(tmp_path):
    """The walker finds imports at any depth, absolute, inside functions and in a ``__main__`` block."""
    f = tmp_path / "m.py"
    f.write_text("import numpy\n\ndef g():\n    from dynamics.identification.trials import trial_model\n    import envs.scene\n"
                 "\nif __name__ == '__main__':\n    import training\n")
    assert sorted(p for _, p in imported_packages(f, "recording")) == ["dynamics", "envs", "numpy", "training"]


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


# ------------------------------------------------------------------ the rooms of envs/
#: The longest a module in these packages may be, lines.
MAX_MODULE_LINES = 600
SIZE_CHECKED = ("envs",)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking_block(node: ast.stmt) -> bool:
    """``if TYPE_CHECKING:`` (or ``typing.TYPE_CHECKING``) at module level: never run."""
    test = node.test if isinstance(node, ast.If) else None
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def internal_imports(path: Path, package: str) -> set[str]:
    """The modules of ``package`` that the file at ``path`` imports anywhere in it (inside
    functions too; its module-level ``__main__`` block and the imports for type annotations
    only, under ``if TYPE_CHECKING:``, left out: neither runs on import), relative imports resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    script = {id(n) for block in tree.body if _is_main_block(block) for n in ast.walk(block)}
    script |= {id(n) for block in tree.body if _is_type_checking_block(block)  # its ``else:`` runs
               for stmt in block.body for n in ast.walk(stmt)}
    here = _module_name(path).split(".")
    base = here if path.name == "__init__.py" else here[:-1]
    known = {_module_name(p) for p in _modules(package)}
    out = set()
    for node in ast.walk(tree):
        if id(node) in script:
            continue
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            root = base[: len(base) - node.level + 1] if node.level else []
            mod = ".".join(root + ([node.module] if node.module else []))
            # ``from . import scene`` names the module scene (its package's ``__init__`` has run
            # already, so that is no edge into the package); ``from .scene import X`` names scene.
            subs = [f"{mod}.{a.name}" for a in node.names]
            names = subs if all(n in known for n in subs) else [mod] + subs
        else:
            continue
        for name in names:
            while name and name not in known:
                name = name.rpartition(".")[0]
            if name and name != _module_name(path):
                out.add(name)
    return out


def import_cycles(package: str) -> list[list[str]]:
    """Every cycle in the import graph among ``package``'s modules (lazy imports count), each
    as the modules around it; a package's ``__init__`` importing its own modules is no cycle
    (Python runs it first), so edges into the package itself are left out."""
    graph = {_module_name(p): internal_imports(p, package) - {package} for p in _modules(package)}
    cycles, state = [], {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return cycles


#: Modules still over the limit, and why; each is dropped once it is cut (a test checks that it
#: still is over, so the list cannot go stale).
OVERSIZED: dict[str, str] = {}


def oversized_modules(package: str, limit: int = MAX_MODULE_LINES) -> list[str]:
    return [f"{p.relative_to(REPO).as_posix()}: {n} lines"
            for p in _modules(package) if (n := len(p.read_text().splitlines())) > limit]


@pytest.mark.parametrize("package", SIZE_CHECKED)
def test_no_module_is_over_the_size_limit(package):
    assert [m for m in oversized_modules(package) if m.split(":")[0] not in OVERSIZED] == []


def test_each_size_exception_is_still_needed():
    over = {m.split(":")[0] for package in SIZE_CHECKED for m in oversized_modules(package)}
    assert set(OVERSIZED) <= over, f"no longer over {MAX_MODULE_LINES} lines: {sorted(set(OVERSIZED) - over)}"


@pytest.mark.parametrize("package", PACKAGES)
def test_no_import_cycle_in_a_package(package):
    """Within each package (between packages the layering above already rules cycles out)."""
    assert import_cycles(package) == []


def test_the_cycle_check_sees_a_lazy_cycle(tmp_path, monkeypatch):
    """A cycle closed by an import inside a function, relative or absolute, is found."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("from .a import A\n")
    (pkg / "a.py").write_text("from . import b\nA = 1\n")
    (pkg / "b.py").write_text("def f():\n    from .c import C\n")
    (pkg / "c.py").write_text("def g():\n    import pkg.a\n")
    (pkg / "d.py").write_text("from .a import A\n")
    monkeypatch.setattr(sys.modules[__name__], "REPO", tmp_path)
    assert import_cycles("pkg") == [["pkg.a", "pkg.b", "pkg.c", "pkg.a"]]
    # An import for annotations only never runs: no edge. The same import at run time is one.
    (pkg / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import pkg.a\n")
    assert import_cycles("pkg") == []
    (pkg / "c.py").write_text("import typing\nif typing.TYPE_CHECKING:\n    pass\nelse:\n    import pkg.a\n")
    assert import_cycles("pkg") == [["pkg.a", "pkg.b", "pkg.c", "pkg.a"]]
    (pkg / "big.py").write_text("x = 1\n" * (MAX_MODULE_LINES + 1))
    assert oversized_modules("pkg") == [f"pkg/big.py: {MAX_MODULE_LINES + 1} lines"]


def test_arm_handles_are_mujocos_ids():
    """ArmHandles.from_model finds in the scene what MuJoCo's own name lookup finds."""
    from envs import scene as sc
    from envs.vx300s import VX300S, ArmHandles

    m = sc.build_model(sc.SceneParams())
    h = ArmHandles.from_model(m)
    obj = mujoco.mjtObj
    ids = lambda kind, names: [mujoco.mj_name2id(m, kind, n) for n in names]  # noqa: E731
    assert list(h.arm_joints) == ids(obj.mjOBJ_JOINT, VX300S.arm_joints)
    assert list(h.arm_qpos) == [m.jnt_qposadr[j] for j in ids(obj.mjOBJ_JOINT, VX300S.arm_joints)]
    assert list(h.arm_dofs) == [m.jnt_dofadr[j] for j in ids(obj.mjOBJ_JOINT, VX300S.arm_joints)]
    assert list(h.arm_actuators) == ids(obj.mjOBJ_ACTUATOR, VX300S.arm_joints)
    assert h.gripper_actuator == mujoco.mj_name2id(m, obj.mjOBJ_ACTUATOR, "gripper")
    assert list(h.finger_joints) == ids(obj.mjOBJ_JOINT, ("left_finger", "right_finger"))
    assert list(h.finger_qpos) == [m.jnt_qposadr[j] for j in ids(obj.mjOBJ_JOINT, ("left_finger", "right_finger"))]
    assert list(h.finger_bodies) == ids(obj.mjOBJ_BODY, ("left_finger_link", "right_finger_link"))
    assert list(h.pad_geoms) == ids(obj.mjOBJ_GEOM, ("left_finger_pad", "right_finger_pad"))
    assert h.pinch_site == mujoco.mj_name2id(m, obj.mjOBJ_SITE, "pinch")
    assert np.array_equal(h.joint_lo, m.jnt_range[h.arm_joints, 0])
    assert -1 not in [*h.arm_joints, *h.arm_actuators, *h.finger_bodies, *h.pad_geoms]


def test_a_model_without_the_arm_is_refused_naming_what_is_missing():
    from envs.vx300s import VX300S, ArmHandles

    spec = mujoco.MjSpec.from_file(str(__import__("assets").model_path("arm")))
    spec.delete(spec.site("pinch"))
    with pytest.raises(ValueError, match="no site 'pinch'"):
        ArmHandles.from_model(spec.compile(), VX300S)


def test_the_believed_arm_is_the_shipped_file_and_not_the_simulated_model():
    """The env steps its own scene; the controller, observer and expert believe the shipped arm
    file through models of their own."""
    import gymnasium as gym

    import envs  # noqa: F401
    from assets import model_path
    from envs.expert import expert_for
    from envs.vx300s import RobotModel

    env = gym.make("ViperXPour-v0")
    try:
        u = env.unwrapped
        assert u.belief == RobotModel.shipped()
        assert u.belief.servo_path == model_path("arm") and u.belief.torque_path == model_path("arm_torque")
        expert = expert_for(env)
        assert expert.ik.belief is u.belief and u.liquid_observer.belief is u.belief
        believed = [expert.ik.model, u.liquid_observer.payload.model]
        assert all(b is not u.model for b in believed)
        assert believed[0] is not believed[1]
        assert u.belief.servo_model() is not u.belief.servo_model()  # a fresh model each time
    finally:
        env.close()


# ------------------------------------------------------------------ the rooms of training/
def test_no_module_in_training_is_over_the_size_limit():
    assert oversized_modules("training") == []


