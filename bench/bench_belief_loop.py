"""From a log to a pour on arms that differ from the file: identify each arm, then believe it.

For each arm seed: the arm is drawn (``envs.draw_arm``: masses and inertias ×U(0.85, 1.15),
centres of mass ±1 cm, damping and frictionloss ×U(0.7, 1.3)) and written to an MJCF; the pour
env simulates it (``robot=``). A robot-like log of it (``make-log --model ARM --unperturbed``:
4096-tick encoders, 0.229 rpm velocity steps, torque noise of 1 % of each limit, jittered
sampling, a 5 ms torque delay) is identified (``identify --inertial --write-model``, starting
from the shipped file: the identification never reads the arm's file or its draw). Then, on that
arm, with the shipped file as the belief and with the identified one (``belief=``):

* the liquid observer (``envs.observer_eval``: the privileged amount expert pours, the observer
  only weighs): its error over the valid moving and still steps;
* the torque-metered amount expert (``envs.expert --estimator torque``): its success.

Every arm gets its own log and identification, and ``--episodes`` layouts (env seeds
``10 × arm seed + k``, k < 10), the same layouts under both beliefs.

Run: ``python -m bench.bench_belief_loop --arms 10000-10019 --controller ctc --json docs/results/belief_loop_ctc.json``
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

BELIEFS = ("nominal", "identified")
LOG_DURATION = 300.0  # s, what docs/identify.md recommends
LOG_RATE = 500.0  # Hz
LOG_DELAY = 0.005  # s


def _seeds(text: str) -> list[int]:
    """``--arms``: ``10000-10019`` or ``3,5`` (argparse type)."""
    out: list[int] = []
    try:
        for part in text.split(","):
            a, _, b = part.partition("-")
            out.extend(range(int(a), int(b or a) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds as A-B or A,B,..., got {text!r}") from None
    if not out:
        raise argparse.ArgumentTypeError(f"no seeds in {text!r}")
    return out


def _ml(x: float | None) -> str:
    return "—" if x is None else f"{x:.1f}"


def identify_arm(seed: int, *, work: Path, duration: float = LOG_DURATION, reg=None) -> dict:
    """Draw arm ``seed``, log it like a robot and identify it; returns the paths and the fit's numbers."""
    import numpy as np

    from dynamics.identification.identify_pipeline import run_identification
    from dynamics.identification.robot_log import SensorModel, make_log
    from envs.draw_arm import draw_arm

    t0 = time.perf_counter()
    arm = draw_arm(seed=seed, out=work / f"arm_{seed}.xml")
    r = make_log(robot_seed=seed, model=arm.path, unperturbed=True, duration=duration,
                 sensor=SensorModel(rate=LOG_RATE, delay=LOG_DELAY))
    log = work / f"log_{seed}.npz"
    np.savez(log, **r.log)
    t1 = time.perf_counter()
    ident = work / f"id_{seed}.xml"
    doc = run_identification(model=None, data=log, inertial=True, write_model=ident, regressor=reg)
    names = list(arm.summary["joints"])
    truth_d = np.array([arm.summary["joints"][n]["damping"] for n in names])
    truth_f = np.array([arm.summary["joints"][n]["frictionloss"] for n in names])
    got_d = np.array([doc["joints"][n]["damping"] for n in names])
    got_f = np.array([doc["joints"][n]["frictionloss"] for n in names])
    # The identified masses are per link (a joint's body and the bodies welded to it), the truth per body.
    masses = {"truth_body_kg": {b: v["mass_kg"] for b, v in arm.summary["bodies"].items()},
              "identified_link_kg": {j: v["mass"] for j, v in doc["links"].items()}}
    return {"arm": str(arm.path), "belief": str(ident), "draw": arm.summary, "log_s": duration,
            "make_log_s": t1 - t0, "identify_s": time.perf_counter() - t1,
            "damping_err_pct": dict(zip(names, (100 * (got_d / truth_d - 1)).tolist())),
            "frictionloss_err_pct": dict(zip(names, (100 * (got_f / truth_f - 1)).tolist())),
            "masses": masses, "warnings": doc.get("written_model", {}).get("warnings", [])}


def run_arm(seed: int, *, controller: str, episodes: int, work: Path, duration: float, reg=None,
            sensor: str = "exact") -> dict:
    """:func:`identify_arm`, then the observer and the torque-metered expert on that arm with each belief."""
    from envs.expert_runner import run_episodes
    from envs.liquid_observer import NOISY_GAIN, JointSensor
    from envs.observer_eval import evaluate
    from envs.tasks import TASK_ENV_IDS

    out = identify_arm(seed, work=work, duration=duration, reg=reg)
    env_id = TASK_ENV_IDS["amount"]
    out["runs"] = {}
    for belief in BELIEFS:
        kw = {"robot": out["arm"], **({"belief": out["belief"]} if belief == "identified" else {})}
        # Noisy readings for the torque-metered expert's own observer too (the env's joint_sensor).
        expert_kw = {**kw, "joint_sensor": "dynamixel"} if sensor == "noisy" else kw
        row: dict = {}
        obs_kw = ({"sensor": JointSensor(seed=seed), "gain": NOISY_GAIN} if sensor == "noisy" else None)
        t0 = time.perf_counter()
        s = evaluate(episodes, 10 * seed, controller, env_id=env_id, observer_kwargs=obs_kw, trace_episode=None,
                     env_kwargs=kw, keep_errors=True)
        row["observer"] = {"moving": s["errors_moving_ml"], "still": s["errors_still_ml"],
                           "median_moving_ml": s["error_moving_ml"]["median"], "success_rate": s["success_rate"]}
        e = run_episodes(episodes, 10 * seed, controller, progress=False, env_kwargs=expert_kw, env_id=env_id,
                         estimator="torque")
        row["expert"] = [{"seed": r["seed"], "is_success": bool(r["is_success"]), "abs_error_ml": r.get("abs_error_ml")}
                         for r in e["per_episode"]]
        row["expert_observer_error_ml"] = e.get("observer_error_ml")
        row["wall_s"] = time.perf_counter() - t0
        out["runs"][belief] = row
    return out


def summarise(arms: list[dict]) -> dict:
    """Pooled over the arms: the observer's error statistics and the expert's success, per belief."""
    from outputs import error_stats

    out = {}
    for belief in BELIEFS:
        mv = [e for a in arms for e in a["runs"][belief]["observer"]["moving"]]
        st = [e for a in arms for e in a["runs"][belief]["observer"]["still"]]
        ok = [r["is_success"] for a in arms for r in a["runs"][belief]["expert"]]
        per_arm = [a["runs"][belief]["observer"]["median_moving_ml"] for a in arms]
        out[belief] = {"observer_error_moving_ml": error_stats(mv), "observer_error_still_ml": error_stats(st),
                       "observer_median_moving_per_arm_ml": per_arm,
                       "expert_success_rate": sum(ok) / len(ok) if ok else None, "expert_episodes": len(ok)}
    return out


def main(argv: list[str] | None = None) -> int:
    from outputs import check_cli_outputs, provenance, write_json

    p = argparse.ArgumentParser(prog="python -m bench.bench_belief_loop", description=__doc__.split("\n")[0])
    p.add_argument("--arms", type=_seeds, default="10000-10019", help="arm seeds, e.g. 10000-10019 or 3,5")
    p.add_argument("--controller", default="ctc", choices=["servo", "ctc"])
    p.add_argument("--sensor", default="exact", choices=["exact", "noisy"], help="the observer's joint readings")
    p.add_argument("--episodes", type=int, default=3, help="layouts per arm (each belief), 1..10")
    p.add_argument("--duration", type=float, default=LOG_DURATION, help="each arm's log, s (10..3600)")
    p.add_argument("--work", type=Path, default=None, help="keep the arms, logs and identified files here")
    p.add_argument("--json", type=Path, required=True)
    args = p.parse_args(argv)
    check_cli_outputs(p, [("--json", args.json, (".json",))])
    if not 10 <= args.duration <= 3600:
        p.error(f"--duration must be in 10..3600 s, got {args.duration}")
    if not 1 <= args.episodes <= 10:
        p.error(f"--episodes must be in 1..10, got {args.episodes}")
    from dynamics.identification.identify_pipeline import nominal_regressor

    started, t0 = provenance(), time.perf_counter()
    reg = nominal_regressor(None)[1]
    arms = []
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        for seed in args.arms:
            a = run_arm(seed, controller=args.controller, episodes=args.episodes, work=work, duration=args.duration,
                        reg=reg, sensor=args.sensor)
            arms.append(a)
            s = summarise([a])
            print(f"arm {seed}: observer moving median nominal {_ml(s['nominal']['observer_error_moving_ml']['median'])} "
                  f"/ identified {_ml(s['identified']['observer_error_moving_ml']['median'])} ml; expert "
                  f"{s['nominal']['expert_success_rate']:.2f} / {s['identified']['expert_success_rate']:.2f} "
                  f"(identify {a['identify_s']:.0f} s)", flush=True)
            write_json(args.json, {"runner": "bench.bench_belief_loop", "controller": args.controller,
                                   "sensor": args.sensor, "episodes_per_arm": args.episodes,
                                   "log": {"duration_s": args.duration, "rate_hz": LOG_RATE, "delay_s": LOG_DELAY},
                                   "arms_done": len(arms), "summary": summarise(arms), "arms": arms,
                                   "wall_s": time.perf_counter() - t0, "provenance": started})
    s = summarise(arms)
    for b in BELIEFS:
        print(f"{b}: observer moving median {_ml(s[b]['observer_error_moving_ml']['median'])} ml, "
              f"p90 {_ml(s[b]['observer_error_moving_ml']['p90'])} ml; torque-metered expert {s[b]['expert_success_rate']:.2f}")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
