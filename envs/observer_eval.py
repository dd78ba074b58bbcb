"""Score the pour envs' ``observed_liquid_ml`` against the simulator's truth, and plot it.

The expert (:mod:`envs.expert`) pours; at every step the observer's estimate
(:mod:`envs.liquid_observer`, joint readings only) is compared with ``info["cup_ml"]``, the
liquid the simulator counts in the cup. Scored: every step flagged valid, split into *moving*
(some arm joint faster than ``V_STICK``, from the joint readings) and *still*. Coverage: the
share of the post-lift steps (truth: the cup grasped and more than :data:`LIFT_TRUTH` above
where it stood) on which the estimate is valid.

CLI::

    python -m envs.observer_eval --controller servo --episodes 50 --seed 10000 \\
        --json docs/results/observer_servo.json --plot docs/img/observer_servo.png
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from .liquid import liquid_masks

__all__ = ["true_payload", "evaluate", "plot_trace", "main", "LIFT_TRUTH"]

LIFT_TRUTH = 0.02  # m: the cup counts as lifted this far above its resting height (truth)


def true_payload(env: Any) -> tuple[float, np.ndarray]:
    """The held cup's true mass (kg: cup and the particles in it) and centre of mass in the
    pinch frame (3,) m, from the simulator's object state (for scoring only)."""
    from . import scene as sc

    m, d = env.model, env.data
    in_cup = liquid_masks(
        d.xpos[env.particle_ids], d.xpos[env.cup_id], d.xmat[env.cup_id].reshape(3, 3),
        d.xpos[env.glass_id], d.xmat[env.glass_id].reshape(3, 3),
        sc.CUP_INNER_RADIUS, sc.CUP_HEIGHT + env.particle_radius, sc.GLASS_INNER_RADIUS, sc.GLASS_HEIGHT,
    )[0]
    masses = np.r_[m.body_mass[env.cup_id], m.body_mass[env.particle_ids[in_cup]]]
    pos = np.vstack([d.xipos[env.cup_id], d.xipos[env.particle_ids[in_cup]]])
    total = float(masses.sum())
    com = masses @ pos / total
    rot = d.site_xmat[env.pinch_id].reshape(3, 3)
    return total, rot.T @ (com - d.site_xpos[env.pinch_id])


def evaluate(episodes: int, seed: int, controller: str = "servo", *, env_id: str | None = None,
             observer_kwargs: dict | None = None, trace_episode: int | None = 0,
             progress: bool = False, friction_source: str | None = None,
             env_kwargs: dict | None = None, keep_errors: bool = False) -> dict:
    """Run the expert for ``episodes`` seeds from ``seed`` and score the observer.

    Returns a dict with ``error_moving_ml`` / ``error_still_ml`` / ``error_all_ml`` (the
    :func:`outputs.error_stats` of |observed − true| over the valid steps), ``coverage``
    (``{"min", "mean"}`` over episodes), ``com_error_m`` (the tracker's centre of mass vs the
    truth, valid moving steps), ``success_rate``, ``per_episode`` rows and ``trace`` (the
    time series of episode ``trace_episode``: ``t`` s, ``true_ml``, ``observed_ml``, ``valid``).
    ``friction_source`` says in the result where ``observer_kwargs["friction"]`` came from.
    ``env_kwargs``: more env arguments (``robot``, ``belief``, ``robot_randomization``: the arm
    simulated and the arm the observer and the expert believe), recorded in the result.
    ``keep_errors``: also return every valid step's error, ``errors_moving_ml`` / ``errors_still_ml``
    (to pool runs).
    """
    import gymnasium as gym

    from outputs import error_stats, provenance

    from . import ENV_ID  # noqa: F401  (registers the envs)
    from .expert import expert_for
    from .liquid_observer import LiquidObserver
    from .tasks import TASK_ENV_IDS

    started = provenance()
    sensor = (observer_kwargs or {}).get("sensor")
    env_id = env_id or TASK_ENV_IDS["amount"]
    env = gym.make(env_id, controller=controller, **(env_kwargs or {}))
    u = env.unwrapped
    if observer_kwargs:
        u.liquid_observer = LiquidObserver(u, **observer_kwargs)
    expert = expert_for(env)
    err_mv, err_st, com_err, rows, trace = [], [], [], [], None
    it = range(episodes)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"observer ({controller})", unit="ep")
    for e in it:
        obs, info = env.reset(seed=seed + e)
        robot = info.get("robot")  # the drawn arm (robot_randomization), never seen by the observer
        state, start, done = None, True, False
        lifted = valid_lifted = 0
        ep_mv, ep_st = [], []
        tr = {"t": [], "true_ml": [], "observed_ml": [], "valid": []} if e == trace_episode else None
        while not done:
            action, state = expert.predict(obs, state, episode_start=start)
            start = False
            obs, _, term, trunc, info = env.step(action)
            done = term or trunc
            rise = u.cup_rise()
            if info["grasped"] and rise > LIFT_TRUTH:
                lifted += 1
                valid_lifted += bool(info["observed_liquid_valid"])
            if info["observed_liquid_valid"]:
                err = abs(info["observed_liquid_ml"] - info["cup_ml"])
                (ep_mv if info["arm_moving"] else ep_st).append(err)
                if info["arm_moving"]:
                    _, com = true_payload(u)
                    com_err.append(float(np.linalg.norm(u.liquid_observer.tracker.estimate().com - com)))
            if tr is not None:
                tr["t"].append(float(u.data.time))
                tr["true_ml"].append(float(info["cup_ml"]))
                tr["observed_ml"].append(float(info["observed_liquid_ml"]))
                tr["valid"].append(bool(info["observed_liquid_valid"]))
        err_mv += ep_mv
        err_st += ep_st
        if tr is not None:
            trace = tr
        rows.append({
            "seed": seed + e, "is_success": bool(info["is_success"]), "lifted_steps": lifted,
            **({"robot": robot} if robot is not None else {}),
            "coverage": valid_lifted / lifted if lifted else None,
            "median_error_moving_ml": float(np.median(ep_mv)) if ep_mv else None,
            "median_error_still_ml": float(np.median(ep_st)) if ep_st else None,
        })
    env.close()
    cov = [r["coverage"] for r in rows if r["coverage"] is not None]
    return {
        "runner": "envs.observer_eval", "env_id": env_id, "controller": controller,
        "env_kwargs": dict(env_kwargs or {}),
        "torques": ("exact (the simulator's actuator forces on the arm joints, noise-free)" if sensor is None
                    else "robot-like: JointSensor (white torque noise, quantised torque, encoder, velocity)"
                    if sensor.torque_noise > 0 else
                    "robot-like, commanded torque: JointSensor without torque noise (the torque the "
                    "controller commands, quantised; encoder, velocity)"),
        "sensor": None if sensor is None else asdict(sensor),
        "friction": _friction_doc(observer_kwargs, friction_source),
        "observer_kwargs": {k: v for k, v in (observer_kwargs or {}).items() if k not in ("sensor", "friction")},
        "observer": u.liquid_observer.settings(),
        "n_episodes": episodes, "seeds": [seed, seed + episodes - 1],
        "success_rate": float(np.mean([r["is_success"] for r in rows])),
        "coverage": {"min": float(min(cov)) if cov else None, "mean": float(np.mean(cov)) if cov else None},
        "error_moving_ml": error_stats(err_mv),
        "error_still_ml": error_stats(err_st),
        "error_all_ml": error_stats(err_mv + err_st),
        "com_error_m": error_stats(com_err),
        "per_episode": rows,
        **({"errors_moving_ml": err_mv, "errors_still_ml": err_st} if keep_errors else {}),
        "trace": trace,
        "provenance": started,
    }


def _friction_doc(observer_kwargs: dict | None, source: str | None) -> str | dict:
    """The result's ``friction`` entry: the nominal one, or the identified values and their file."""
    fr = (observer_kwargs or {}).get("friction")
    if fr is None:
        return "nominal (MJCF damping and frictionloss)"
    fm, params = fr
    from dynamics.eom.derive import VX300S_ARM_JOINTS

    return {"source": source or "given", "model": fm.name,
            "damping": dict(zip(VX300S_ARM_JOINTS, np.max(np.stack(list(fm.viscous(params).values()), -1), -1).tolist())),
            "frictionloss": dict(zip(VX300S_ARM_JOINTS, fm.coulomb_level(params).tolist()))}


def plot_trace(trace: dict, path: str | Path, title: str = "") -> Path:
    """Estimate vs truth over one episode (``trace`` of :func:`evaluate`) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(trace["t"])
    valid = np.asarray(trace["valid"], bool)
    obs = np.where(valid, np.asarray(trace["observed_ml"], float), np.nan)
    fig, ax = plt.subplots(figsize=(7, 3.2), dpi=120)
    ax.plot(t, trace["true_ml"], color="k", lw=1.5, label="liquid in the cup (simulator)")
    ax.plot(t, obs, color="tab:orange", lw=1.0, label="observer (joint torques), valid steps")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("liquid (ml)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8, loc="lower left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_title(s: dict, sensor: str) -> str:
    """The plot's title for a summary of :func:`evaluate` (two lines)."""
    return (f"{s['env_id']}, {s['controller']}, {sensor} joint readings, seed {s['seeds'][0]}\n"
            "liquid in the cup: observed from joint torques vs the simulator's count")


def _line(s: dict) -> str:
    mv, st = s["error_moving_ml"], s["error_still_ml"]
    return (f"{s['env_id']} controller={s['controller']} episodes={s['n_episodes']} seeds={s['seeds']} "
            f"coverage min={s['coverage']['min']:.3f} mean={s['coverage']['mean']:.3f} | "
            f"|error| moving median={mv['median']:.2f} p90={mv['p90']:.2f} ml (n={mv['n']}), "
            f"still median={st['median']:.2f} p90={st['p90']:.2f} ml (n={st['n']}) | "
            f"CoM error median={1e3 * s['com_error_m']['median']:.1f} mm")


def main(argv: list[str] | None = None) -> int:
    from outputs import check_cli_outputs, write_json

    from .arguments import add_robot_arguments, check_robot_flags, robot_kwargs
    from .controllers import CONTROLLER_NAMES
    from .liquid_observer import NOISY_GAIN, OBSERVER_GAIN, JointSensor
    from .tasks import TASK_ENV_IDS

    p = argparse.ArgumentParser(prog="python -m envs.observer_eval", description=__doc__.split("\n")[0])
    p.add_argument("--env", default=TASK_ENV_IDS["amount"], choices=list(TASK_ENV_IDS.values()))
    p.add_argument("--controller", default="servo", choices=list(CONTROLLER_NAMES))
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0, help="first seed (tune below 10000, report from 10000 on)")
    p.add_argument("--sensor", default="exact", choices=["exact", "noisy"],
                   help="exact joint readings, or robot-like ones (envs.liquid_observer.JointSensor)")
    p.add_argument("--torque", default="measured", choices=["measured", "command"],
                   help="with --sensor noisy: the torque read from the motor current (noisy), or the "
                        "torque the controller commands (no current noise; only for ctc, whose motors "
                        "take a torque command)")
    p.add_argument("--gain", type=float, default=None,
                   help=f"observer gain, 1/s (default {OBSERVER_GAIN} exact, {NOISY_GAIN} noisy)")
    p.add_argument("--friction", type=Path, default=None,
                   help="the observer's joint friction from `python -m dynamics identify --json` "
                        "(default: the MJCF's, nominal)")
    add_robot_arguments(p)
    p.add_argument("--json", type=Path, default=None, help="write the results here (its folder must exist)")
    p.add_argument("--plot", type=Path, default=None, help="PNG of estimate vs truth over the first episode")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    check_cli_outputs(p, [("--json", args.json, (".json",)), ("--plot", args.plot, (".png",))])
    kw: dict = {}
    if args.torque == "command" and (args.sensor != "noisy" or args.controller != "ctc"):
        p.error("--torque command needs --sensor noisy and --controller ctc (the servos compute their torque "
                f"inside the motor: only the measured current is there), got --sensor {args.sensor} "
                f"--controller {args.controller}")
    if args.sensor == "noisy":
        sensor = JointSensor(seed=args.seed) if args.torque == "measured" else JointSensor(seed=args.seed, torque_noise=0.0)
        kw = {"sensor": sensor, "gain": NOISY_GAIN if args.gain is None else args.gain}
    elif args.gain is not None:
        kw = {"gain": args.gain}
    if "gain" in kw and not 0 < kw["gain"] <= 200:
        p.error(f"--gain must be in (0, 200] 1/s, got {kw['gain']}")
    source = None
    if args.friction is not None:
        from dynamics.observer import SOFT_FRICTION_WIDTH, FrictionFileError, identified_friction

        try:
            fm, fp = identified_friction(args.friction)
        except FrictionFileError as exc:
            p.error(f"--friction: {exc}")
        kw["friction"] = (fm.with_width(SOFT_FRICTION_WIDTH), fp)
        source = f"identified: python -m dynamics identify --json {args.friction}"
    env_kwargs = robot_kwargs(args)
    try:  # a file of another arm is refused by name before any episode
        check_robot_flags(args)
    except ValueError as exc:
        p.error(str(exc))
    if "joint_sensor" in env_kwargs:
        p.error(f"--joint-sensor {args.joint_sensor}: here the observer's readings are chosen by --sensor "
                "(noisy: the same robot-like readings); leave --joint-sensor out")
    s = evaluate(args.episodes, args.seed, args.controller, env_id=args.env, observer_kwargs=kw, progress=True,
                 friction_source=source, env_kwargs=env_kwargs)
    print(_line(s))
    if args.json is not None:
        write_json(args.json, s)
        print(f"wrote {args.json}")
    if args.plot is not None:
        plot_trace(s["trace"], args.plot, title=plot_title(s, args.sensor))
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
