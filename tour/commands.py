"""The ``viperx-pour`` command (installed with the package): each of the project's command lines
under one name, beside its ``python -m`` form. ``viperx-pour COMMAND --help`` shows a command's
options; ``viperx-pour`` alone lists them::

    viperx-pour tour --out out
    viperx-pour expert --episodes 5 --seed 10000
    viperx-pour identify --log log.npz --write-model id.xml
"""

from __future__ import annotations

import importlib
import sys

__all__ = ["COMMANDS", "main"]

#: command -> (module whose ``main(argv)`` runs it, arguments put before the user's, what it does).
COMMANDS: dict[str, tuple[str, tuple[str, ...], str]] = {
    "tour": ("tour", (), "the guided tour: every part of the project once, artefacts in --out"),
    "expert": ("envs.expert_runner", (), "the model-based expert on the pour tasks (python -m envs.expert)"),
    "draw-arm": ("envs.draw_arm", (), "an arm that differs from the file, as an MJCF"),
    "observer-eval": ("envs.observer_eval", (), "the liquid observer's error over pours"),
    **{name: ("dynamics.cli", (name,), f"python -m dynamics {name}")
       for name in ("derive", "check", "simulate", "fit-friction", "make-log", "identify", "observe")},
    **{name.replace("_", "-"): (f"training.{name}", (), f"python -m training.{name}")
       for name in ("train", "evaluate", "distill", "sweep", "finetune", "graft", "ship", "plot",
                    "reward_terms", "estimate_check", "export")},
    "recording": ("recording.__main__", (), "summarise a rerun recording (python -m recording)"),
}


def _usage() -> str:
    width = max(map(len, COMMANDS))
    rows = "\n".join(f"  {name:<{width}}  {what}" for name, (_, _, what) in COMMANDS.items())
    return f"usage: viperx-pour COMMAND [options]   (viperx-pour COMMAND --help)\n\ncommands:\n{rows}"


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(_usage())
        return 0 if args else 2
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f"viperx-pour: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module, before, _ = COMMANDS[name]
    return int(importlib.import_module(module).main([*before, *rest]) or 0)


if __name__ == "__main__":
    sys.exit(main())
