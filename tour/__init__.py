"""The main job: a tour of the project that writes every artefact to one output folder.

Run it with ``make demo`` (or ``python -m tour --out out``). It sits above every other package
(it runs the whole project) and calls their library functions. Each stage prints what
it measured and saves its artefacts under ``--out``; the last line is the folder's path.

Stages (``--only`` picks some):
  model     load the vx300s MJCF, print its joints and parameters, render the scene
  eom       derive the Lagrangian EOM (or load it from the cache), check it against MuJoCo
  friction  fit joint friction by least squares, print truth vs fitted, plot the held-out trial
  expert    the model-based expert pours once: video, still, rerun recording
  policy    the shipped SB3 state policy pours once: video, rerun recording
  image_policy  the shipped image policy (camera + proprioception only) pours once
  arm       an arm that is not the file: draw one, log it as a robot would, identify it, and
            weigh the liquid on it believing the shipped file and then the identified model

Artefacts in ``--out``: ``scene.png``; ``friction/`` (plots, ``fit.json``) and
``friction.rrd``; ``expert_pour.mp4``, ``expert_pour.png``, ``expert.json``, ``expert.rrd``,
``expert_amount.json``, ``expert_amount_camera.json`` (the same amount with nothing privileged);
``policy_pour.mp4``, ``policy.json``, ``policy.rrd``; ``image_policy_pour.mp4``,
``image_policy.json``, ``image_policy.rrd``; ``arm/`` (``arm.xml`` and ``arm.json``: the drawn
arm; ``log.npz``: its robot-like log, the truth beside it; ``id.xml``, ``id.json``: the
identified model; ``observer_nominal.json``, ``observer_identified.json``); ``summary.json``. Open a recording
with ``rerun out/expert.rrd``.

The folder is marked as the tour's (``.viperx-pour-tour.json``), so running the tour again
into it replaces its artefacts; a non-empty folder without that mark is refused unless
``--force`` is given, and no other file in it is ever replaced or deleted.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from assets import load_model, model_path  # noqa: E402

# Wide enough for the tables when stdout is a file or a CI log.
console = Console(width=None if sys.stdout.isatty() else 120)


def render_overview(model: mujoco.MjModel, data: mujoco.MjData, path: Path,
                    width: int = 640, height: int = 480) -> Path:
    """Render the fixed ``overview`` camera to a PNG file (headless)."""
    import imageio.v3 as iio

    with mujoco.Renderer(model, height, width) as renderer:
        renderer.update_scene(data, camera="overview")
        iio.imwrite(path, renderer.render())
    return path


def stage_model(out: Path) -> dict:
    """Print the arm's joints and dissipation parameters; render the scene."""
    model = load_model("scene")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)

    table = Table(title=f"vx300s joints ({model_path('scene')})")
    for col in ("joint", "type", "range", "damping", "frictionloss", "armature", "actuator kp", "limit"):
        table.add_column(col, justify="right" if col != "joint" else "left")
    joints = []
    for j in range(model.njnt):
        jnt = model.joint(j)
        dof = jnt.dofadr[0]
        act = next((a for a in range(model.nu) if model.actuator_trnid[a, 0] == j), None)
        kp = model.actuator_gainprm[act, 0] if act is not None else float("nan")
        limit = model.actuator_forcerange[act, 1] if act is not None else float("nan")
        kind = "hinge" if jnt.type[0] == mujoco.mjtJoint.mjJNT_HINGE else "slide"
        row = dict(name=jnt.name, type=kind, range=jnt.range.tolist(), damping=float(model.dof_damping[dof]),
                   frictionloss=float(model.dof_frictionloss[dof]), armature=float(model.dof_armature[dof]),
                   kp=float(kp), limit=float(limit))
        joints.append(row)
        table.add_row(jnt.name, kind, f"{jnt.range[0]:+.3f} … {jnt.range[1]:+.3f}", f"{row['damping']:.3g}",
                      f"{row['frictionloss']:.3g}", f"{row['armature']:.3g}", f"{kp:.4g}", f"{limit:.3g}")
    console.print(table)
    image = render_overview(model, data, out / "scene.png")
    console.print(f"rendered the overview camera to {image}")
    return {"joints": joints, "total_mass_kg": float(model.body_subtreemass[model.body("base_link").id]),
            "pinch_home_m": data.site("pinch").xpos.tolist(), "scene_png": str(image)}


def _run(main, argv: list[str], what: str) -> None:
    """Run a command's ``main(argv)`` in-process; a non-zero exit stops the tour."""
    console.print(f"[dim]$ python -m {what} {' '.join(argv)}[/dim]")
    rc = main(argv)
    if rc:
        raise SystemExit(f"tour: `python -m {what}` failed with exit code {rc}")


def stage_eom(out: Path) -> dict:
    """Derive (or load) the EOM, time each stage and print its errors against MuJoCo."""
    from dataclasses import asdict

    from dynamics import derive_eom
    from dynamics.eom.check import compare
    from dynamics.eom.cli_eom import print_check, print_derive

    start = time.perf_counter()
    eom = derive_eom(progress=True)
    print_derive(eom, time.perf_counter() - start)
    res = compare(model_path("arm_torque"), eom, 1000)
    if not print_check(res, eom.backend, vmax=3.0):
        raise SystemExit("tour: the EOM does not match MuJoCo")
    return {"backend": eom.backend, "joints": list(eom.joint_names), **asdict(res)}


def stage_friction(out: Path) -> dict:
    """Least-squares friction fit against the MJCF truth, with plots and a recording."""
    from dynamics.cli import main as dynamics_main

    fit_json = out / "friction" / "fit.json"
    _run(dynamics_main, ["fit-friction", "--quiet", "--out", str(out / "friction"), "--json", str(fit_json),
                         "--rerun", str(out / "friction.rrd")], "dynamics")
    return {"json": str(fit_json), "plots": sorted(str(p) for p in (out / "friction").glob("*.png")),
            "rerun": str(out / "friction.rrd")}


def stage_expert(out: Path) -> dict:
    """One expert pour, recorded three ways (video + still, JSON, rerun), and one pour of a
    drawn amount (ViperXPourAmount-v0, JSON), metered from the simulator's fractions and again
    with nothing privileged (the cameras and the joint-torque observer)."""
    from envs.tasks import AMOUNT_ENV_ID
    from outputs import write_json
    from envs.expert_runner import record_episode, run_episodes, summary_line

    res = run_episodes(1, seed=0, progress=False, rerun=out / "expert.rrd")
    console.print(summary_line(res))
    write_json(out / "expert.json", res)
    video = record_episode(out / "expert_pour.mp4", seed=0, still=out / "expert_pour.png")
    console.print(f"wrote {out / 'expert.json'}, {video['video']}, {video['still']} and {out / 'expert.rrd'}")
    amount = run_episodes(1, seed=0, progress=False, env_id=AMOUNT_ENV_ID)
    console.print(summary_line(amount))
    write_json(out / "expert_amount.json", amount)
    row = amount["per_episode"][0]
    # The same amount with nothing privileged: the cameras find the cup and the glass, the arm's
    # joint torques weigh what has left the cup.
    blind = run_episodes(1, seed=0, progress=False, env_id=AMOUNT_ENV_ID, perception="camera", estimator="torque")
    console.print("nothing privileged (camera + torque): " + summary_line(blind))
    write_json(out / "expert_amount_camera.json", blind)
    brow = blind["per_episode"][0]
    return {"success_rate": res["success_rate"], "poured_ml": res["poured_ml"]["mean"],
            "spilled_ml": res["spilled_ml"]["mean"], "video": str(out / "expert_pour.mp4"),
            "rerun": str(out / "expert.rrd"),
            "amount": {"success": row["success"], "target_ml": row["target_ml"], "poured_ml": row["poured_ml"],
                       "json": str(out / "expert_amount.json")},
            "amount_camera_torque": {"success": brow["success"], "target_ml": brow["target_ml"],
                                     "poured_ml": brow["poured_ml"], "json": str(out / "expert_amount_camera.json")}}


def shipped_policy(kind: str = "state") -> Path:
    """The shipped policy from the state vector (``kind="state"``) or from the camera (``"image"``)."""
    from training.policy_io import IMAGE_POLICY, STATE_POLICY

    path = {"state": STATE_POLICY, "image": IMAGE_POLICY}[kind]
    if not path.is_file():
        raise SystemExit(f"tour: the shipped {kind} policy {path} is missing")
    return path


def _policy_pour(out: Path, kind: str, name: str) -> dict:
    """One unseen-seed episode of a shipped policy: table, JSON, video and rerun recording."""
    import torch

    from outputs import write_json
    from training.evaluate import DEFAULT_SEED, format_table, run_evaluation, write_video

    torch.set_num_threads(1)
    policy = shipped_policy(kind)
    report = run_evaluation(policy=policy, episodes=1, seed=DEFAULT_SEED, rerun=out / f"{name}.rrd")
    console.print(format_table(report["results"]))
    write_json(out / f"{name}.json", report)
    video = write_video(out / f"{name}_pour.mp4", policy, DEFAULT_SEED)
    console.print(f"wrote {out / f'{name}.json'}, {video} and {out / f'{name}.rrd'}")
    return {"policy": str(policy), "results": report, "video": str(video), "rerun": str(out / f"{name}.rrd")}


def stage_policy(out: Path) -> dict:
    """The shipped state policy on one unseen-seed episode."""
    return _policy_pour(out, "state", "policy")


def stage_image_policy(out: Path) -> dict:
    """The shipped image policy (camera image + proprioception, no object state) on one episode;
    said and skipped while none is shipped (``python -m training.distill`` trains one)."""
    from training.policy_io import IMAGE_POLICY

    if not IMAGE_POLICY.is_file():
        console.print(f"no image policy shipped yet ({IMAGE_POLICY.name}); skipped")
        return {"skipped": f"{IMAGE_POLICY} is not shipped"}
    return _policy_pour(out, "image", "image_policy")


#: The file that marks a folder as the tour's output (a later tour may write there again).
MARKER = ".viperx-pour-tour.json"


def foreign_contents(out: Path) -> str | None:
    """Why ``out`` must not be written without ``--force``, or None: it is missing, empty, or
    holds a previous tour's output (its :data:`MARKER`)."""
    if not out.is_dir():
        return None
    if (out / MARKER).is_file():
        return None
    entries = sorted(p.name for p in out.iterdir())
    if not entries:
        return None
    shown = ", ".join(entries[:5]) + (f", ... ({len(entries)} entries)" if len(entries) > 5 else "")
    return f"is not empty ({shown})"


ARM_SEED = 3  # the tour's drawn arm (any seed draws another)


def stage_arm(out: Path) -> dict:
    """From a log to a pour on an arm that differs from the file: the commands a lab would run,
    with a drawn arm standing in for the real one."""
    import json

    from dynamics.cli import main as dynamics_main
    from envs.draw_arm import main as draw_main
    from envs.observer_eval import main as observer_main

    d = out / "arm"
    d.mkdir(exist_ok=True)
    arm, log, ident = d / "arm.xml", d / "log.npz", d / "id.xml"
    _run(draw_main, ["--seed", str(ARM_SEED), "--out", str(arm), "--json", str(d / "arm.json")], "envs.draw_arm")
    _run(dynamics_main, ["make-log", "--model", str(arm), "--unperturbed", "--robot-seed", str(ARM_SEED),
                         "--duration", "300", "--out", str(log)], "dynamics")
    _run(dynamics_main, ["identify", "--data", str(log), "--inertial", "--json", str(d / "id.json"),
                         "--write-model", str(ident)], "dynamics")
    errors = {}
    for name, belief in (("nominal", []), ("identified", ["--belief", str(ident)])):
        path = d / f"observer_{name}.json"
        _run(observer_main, ["--controller", "ctc", "--episodes", "1", "--seed", "0", "--robot", str(arm), *belief,
                             "--json", str(path)], "envs.observer_eval")
        errors[name] = json.loads(path.read_text())["error_moving_ml"]["median"]
    shown = {k: "—" if v is None else f"{v:.1f} ml" for k, v in errors.items()}  # None: no valid moving step
    console.print(f"liquid observer on arm {ARM_SEED}, median error while moving: believing the shipped file "
                  f"{shown['nominal']}, believing the identified model {shown['identified']}")
    return {"arm": str(arm), "identified": str(ident), "observer_median_moving_ml": errors}


STAGES = {"model": stage_model, "eom": stage_eom, "friction": stage_friction,
          "expert": stage_expert, "policy": stage_policy, "image_policy": stage_image_policy,
          "arm": stage_arm}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tour", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out"),
                        help="output folder (created if missing; its parent must exist). A non-empty "
                             "folder is refused unless it holds a previous tour's output or --force is given")
    parser.add_argument("--force", action="store_true",
                        help="write into a non-empty folder that is not a previous tour's output "
                             "(files with the artefacts' names are replaced; nothing else is touched)")
    parser.add_argument("--only", nargs="+", choices=list(STAGES), help="run only these stages")
    args = parser.parse_args(argv)

    from outputs import OutputPathError, check_output_dir, write_json

    out = args.out.resolve()
    try:
        problem = foreign_contents(out)
        if problem and not args.force:
            parser.error(f"output folder {out} {problem}; it is not a previous tour's output (no "
                         f"{MARKER} file), so the tour would overwrite files there. Choose an empty "
                         "or new folder, or pass --force")
        out = check_output_dir(out, what="output folder")
    except OutputPathError as exc:
        parser.error(f"cannot write to output folder: {exc}")
    write_json(out / MARKER, {"written_by": "python -m tour",
                              "note": "this folder holds the tour's artefacts; a later tour may replace them"})

    summary: dict = {}
    for name, stage in STAGES.items():
        if args.only and name not in args.only:
            continue
        console.rule(f"[bold]{name}")
        start = time.perf_counter()
        summary[name] = stage(out)
        summary[name]["wall_s"] = round(time.perf_counter() - start, 2)
    write_json(out / "summary.json", summary)  # NaN (a joint without actuator: kp, limit) -> null
    console.rule()
    console.print(f"all artefacts are in [bold]{out}[/bold]")
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
