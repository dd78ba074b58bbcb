"""Break the task on purpose and check that the test suite notices (mutation testing).

Each mutant is one deliberate bug in the logic that decides an outcome (what counts as
in the glass, success, termination, reward). For each, the tracked files are copied to a
scratch folder, the bug is applied there (the checkout is never touched), and the task's
tests run on the copy. A mutant is *killed* when at least one test fails; a surviving
mutant means the suite cannot see that bug. The unmutated copy runs first and must pass.

Run after every change to the task::

    python -m bench.mutants                 # all mutants, the task's test files
    python -m bench.mutants --only rim,sign --json out/mutants.json

Exit status: 0 when every mutant is killed, 1 otherwise, 2 on a usage error.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TESTS = ("tests/test_task_truth.py", "tests/test_amount.py", "tests/test_env.py", "tests/test_expert.py")


@dataclass(frozen=True)
class Mutant:
    name: str
    what: str
    path: str
    old: str
    new: str


MUTANTS = (
    Mutant("rim", "inside_container without its rim-height limit", "envs/liquid.py",
           "& (local[:, 2] > 0.0) & (local[:, 2] < height)", "& (local[:, 2] > 0.0)"),
    Mutant("spill", "is_success ignoring spill (liquid outside both containers)", "envs/pour_env.py",
           "fr.in_glass >= SUCCESS_GLASS and fr.outside <= SUCCESS_OUTSIDE and not cup_in_glass",
           "fr.in_glass >= SUCCESS_GLASS and not cup_in_glass"),
    Mutant("terminate", "an env that never terminates", "envs/pour_env.py",
           "return obs, reward, reason is not None, False, info", "return obs, reward, False, False, info"),
    Mutant("sign", "the sign of the pour reward term flipped", "envs/reward.py",
           '"pour": cfg.reward_pour_weight * (fr.in_glass - prev.in_glass)',
           '"pour": -cfg.reward_pour_weight * (fr.in_glass - prev.in_glass)'),
    Mutant("loophole", "the old count: liquid in the cup counts as in the glass when the cup is in it",
           "envs/liquid.py",
           "in_glass = inside_container(points, glass_pos, glass_mat, glass_inner_radius, glass_height) & ~in_cup",
           "in_glass = inside_container(points, glass_pos, glass_mat, glass_inner_radius, glass_height)\n"
           "    in_cup = in_cup & ~in_glass"),
    Mutant("cup_in_glass", "success while the cup is in or touching the glass", "envs/containers.py",
           "        return bool(inside.any())\n", "        return False\n"),
    Mutant("amount_tolerance", "amount success ignoring the tolerance", "envs/pour_amount_env.py",
           "and err <= self.tolerance_ml\n", "\n"),
    Mutant("pour_over", "amount success before the pour is over", "envs/pour_amount_env.py",
           "            self._pour_over\n            and err", "            True\n            and err"),
    Mutant("pour_over_latch", "the pour stays over once it was over (a second tilt still succeeds)",
           "envs/pour_amount_env.py", "        self._pour_over = bool(\n",
           "        self._pour_over = self._pour_over or bool(\n"),
    Mutant("episode_leak", "reset keeps the last episode's liquid count (the reward's previous step)",
           "envs/pour_env.py", "        self._fr = self._fractions()\n        self._steps = 0",
           "        self._steps = 0"),
    Mutant("unstable_success", "a blown-up step keeps the last success", "envs/pour_env.py",
           "            info[\"is_success\"] = False  # a blown-up simulation never counts as a pour\n", ""),
)


def _tracked_files() -> list[str]:
    out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z"], capture_output=True, check=True)
    return [p for p in out.stdout.decode().split("\0") if p]


def _copy_tree(dst: Path) -> None:
    files = _tracked_files()
    # Untracked new modules (a change not yet committed, in any package the tests import) travel too.
    for extra in ("assets", "dynamics", "envs", "training", "recording", "outputs", "tests"):
        for p in (ROOT / extra).rglob("*.py"):
            rel = str(p.relative_to(ROOT))
            if rel not in files:
                files.append(rel)
    for rel in files:
        src = ROOT / rel
        if not src.is_file():
            continue
        target = dst / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, target)


def _run_tests(cwd: Path, tests: list[str]) -> tuple[bool, float, str]:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONDONTWRITEBYTECODE="1")
    t0 = time.perf_counter()
    res = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *tests],
        cwd=cwd, env=env, capture_output=True, text=True,
    )
    tail = "\n".join((res.stdout + res.stderr).strip().splitlines()[-3:])
    return res.returncode == 0, time.perf_counter() - t0, tail


def apply(mutant: Mutant, root: Path) -> None:
    """Apply ``mutant`` to the copy at ``root`` (its text must occur exactly once)."""
    p = root / mutant.path
    text = p.read_text()
    n = text.count(mutant.old)
    if n != 1:
        raise RuntimeError(f"mutant {mutant.name!r}: its text occurs {n} times in {mutant.path} (expected once); "
                           "update bench/mutants.py to the changed code")
    p.write_text(text.replace(mutant.old, mutant.new))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.mutants", description=__doc__.split("\n")[0])
    p.add_argument("--only", default=None, help="comma-separated mutant names (default: all): "
                   + ", ".join(m.name for m in MUTANTS))
    p.add_argument("--tests", default=",".join(TESTS), help="comma-separated test files to run")
    p.add_argument("--json", type=Path, default=None, help="write the results here")
    args = p.parse_args(argv)
    chosen = list(MUTANTS)
    if args.only:
        names = [n.strip() for n in args.only.split(",") if n.strip()]
        unknown = sorted(set(names) - {m.name for m in MUTANTS})
        if unknown:
            p.error(f"unknown mutant(s) {unknown}; choose from {', '.join(m.name for m in MUTANTS)}")
        chosen = [m for m in MUTANTS if m.name in names]
    tests = [t for t in args.tests.split(",") if t.strip()]
    sys.path.insert(0, str(ROOT))
    from outputs import check_cli_outputs

    check_cli_outputs(p, [("--json", args.json, (".json",))])
    results = []
    with tempfile.TemporaryDirectory(prefix="viperx-mutants-") as tmp:
        base = Path(tmp) / "clean"
        _copy_tree(base)
        ok, secs, tail = _run_tests(base, tests)
        print(f"{'unmutated':<18} {'pass' if ok else 'FAIL':>8} {secs:6.1f} s")
        if not ok:
            print(f"the unmutated suite fails; fix it before judging mutants:\n{tail}")
            return 1
        for m in chosen:
            work = Path(tmp) / m.name
            shutil.copytree(base, work)
            apply(m, work)
            passed, secs, tail = _run_tests(work, tests)
            status = "SURVIVED" if passed else "killed"
            print(f"{m.name:<18} {status:>8} {secs:6.1f} s  {m.what}")
            results.append({"name": m.name, "what": m.what, "file": m.path, "killed": not passed,
                            "seconds": secs, "tail": tail})
            shutil.rmtree(work, ignore_errors=True)
    survived = [r["name"] for r in results if not r["killed"]]
    print(f"{len(results) - len(survived)} of {len(results)} mutants killed"
          + (f"; survived: {', '.join(survived)}" if survived else ""))
    if args.json is not None:
        from outputs import provenance, write_json

        write_json(args.json, {"tests": tests, "mutants": results, "provenance": provenance()})
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
