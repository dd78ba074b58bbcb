"""The README's commands write into out/, never into the tracked docs/; ``bench.results`` finds
every one that makes a table or figure and maps it onto docs/ for ``make results``."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest

from bench import results

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_no_readme_command_writes_into_docs():
    for block in results._blocks(README):
        for line, text in block:
            words = shlex.split(text)
            bad = [v for f, v in zip(words, words[1:]) if f in results.OUTPUT_FLAGS and v.startswith("docs/")]
            assert not bad, f"README line {line} writes {bad}: {text}"


def test_the_figure_commands_map_onto_the_tracked_files():
    cmds = results.readme_commands(README)
    mapped = {w.replace("out/results/", "docs/results/").replace("out/img/", "docs/img/")
              for c in cmds for w in c.writes}
    for tracked in ("docs/results/perception.json", "docs/img/perception_error.png",
                    "docs/results/identify_observer_arm.json", "docs/results/robust/eval_bc_rgb_servo_full.json"):
        assert tracked in mapped
        assert (ROOT / tracked).is_file(), tracked  # what the README's numbers come from exists
    # The chain: the log that identify reads is made first (into out/, not tracked).
    texts = [c.text for c in cmds]
    log = next(i for i, t in enumerate(texts) if "make-log" in t and "observer_arm.npz" in t)
    fit = next(i for i, t in enumerate(texts) if t.startswith("python -m dynamics identify --data out/observer_arm.npz"))
    assert log < fit and cmds[log].writes == ()


def test_a_block_keeps_only_what_the_figures_need():
    text = "\n".join([
        "```bash",
        "python -m training.distill --out runs/student --episodes 300   # a training run: not rerun",
        "python -m dynamics make-log --robot-seed 1 --out out/a.npz",
        "python -m dynamics identify --data out/a.npz \\",
        "    --json out/results/a.json",
        "python -m envs.expert --episodes 1 --video out/pour.mp4",
        "```",
        "Inline: `python -m bench.bench_eom --plot out/img/e.png` too.",
    ])
    cmds = results.readme_commands(text)
    assert len(cmds) == 3 and [w in c.text for w, c in zip(("make-log", "identify", "bench_eom"), cmds)] == [True] * 3
    assert cmds[1].writes == ("out/results/a.json",) and cmds[1].line == 4
    assert cmds[1].mapped() == "python -m dynamics identify --data out/a.npz --json docs/results/a.json"


def test_an_unknown_word_is_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        results.main(["--only", "no-such-command-here"])
    assert exc.value.code == 2 and "no README figure command contains it" in capsys.readouterr().err
