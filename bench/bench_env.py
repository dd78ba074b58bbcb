"""Env speed of ``ViperXPour-v0`` against Gymnasium's ``Pusher-v5`` (issue 5 targets).

Measures env steps per second on one core (the process is pinned to one CPU where the OS
allows), in the same run:

* ``Pusher-v5`` with random actions (the reference; measured before and after, averaged);
* ``ViperXPour-v0`` ``obs_mode="state"`` with random actions, for each particle count;
* ``obs_mode="rgb"`` (84x84 overview camera) with random actions, for each particle count;
* expert-driven episodes (grasp, carry, pour: the contact-heavy case), timing only
  ``env.step``, with the ``servo`` and ``ctc`` controllers at the default particle count.

Targets (reported, not asserted): >= 400 steps/s in ``"state"`` and >= 150 steps/s in
``"rgb"`` at the default particle count. Each number is the median of ``--repeats`` runs.

Run: ``python -m bench.bench_env [--particles 8,16,24,40] [--steps 1500] [--repeats 3]
[--json PATH] [--markdown PATH]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

STATE_TARGET = 400.0
RGB_TARGET = 150.0


def _pin_one_core() -> str:
    try:
        cpu = sorted(os.sched_getaffinity(0))[0]
        os.sched_setaffinity(0, {cpu})
        return f"pinned to CPU {cpu}"
    except (AttributeError, OSError):
        return "not pinned (no sched_setaffinity)"


def _random_steps(env, steps: int, seed: int) -> float:
    """Steps/s of ``steps`` random-action steps (resets excluded from the timing)."""
    import numpy as np

    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    elapsed = 0.0
    t = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            elapsed += time.perf_counter() - t
            env.reset()
            t = time.perf_counter()
    elapsed += time.perf_counter() - t
    del np
    return steps / elapsed


def _expert_steps(controller: str, episodes: int, seed: int) -> float:
    """Steps/s of expert episodes, timing only ``env.step`` (not the expert's planning)."""
    import gymnasium as gym

    from envs.expert import PourExpert

    env = gym.make("ViperXPour-v0", controller=controller)
    expert = PourExpert(controller)
    steps, elapsed = 0, 0.0
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        state, start, done = None, True, False
        while not done:
            action, state = expert.predict(obs, state, episode_start=start)
            start = False
            t = time.perf_counter()
            obs, _, term, trunc, _ = env.step(action)
            elapsed += time.perf_counter() - t
            steps += 1
            done = term or trunc
    env.close()
    return steps / elapsed


def _median(xs: list[float]) -> float:
    xs = sorted(xs)
    return xs[len(xs) // 2]


def run(particles: list[int], steps: int, repeats: int, default: int, progress: bool = True) -> dict:
    import gymnasium as gym

    import envs  # noqa: F401  (registers ViperXPour-v0)

    rows: list[dict] = []
    jobs = [("Pusher-v5", "state", None, "random", {})]
    for n in particles:
        jobs.append(("ViperXPour-v0", "state", n, "random", {"n_particles": n}))
    for n in particles:
        jobs.append(("ViperXPour-v0", "rgb", n, "random", {"n_particles": n, "obs_mode": "rgb", "image_size": 84}))
    jobs.append(("ViperXPour-v0", "state", default, "random, ctc", {"controller": "ctc"}))
    jobs.append(("Pusher-v5", "state", None, "random", {}))
    it = jobs
    if progress:
        from tqdm import tqdm

        it = tqdm(jobs, desc="bench_env", unit="case")
    pusher = []
    for env_id, mode, n, how, kw in it:
        env = gym.make(env_id, **kw)
        _random_steps(env, 50, 0)  # warm-up (renderer, caches)
        rate = _median([_random_steps(env, steps, 1 + r) for r in range(repeats)])
        env.close()
        if env_id == "Pusher-v5":
            pusher.append(rate)
            continue
        rows.append({"env": env_id, "obs_mode": mode, "particles": n, "actions": how, "steps_per_s": rate})
    for ctrl in ("servo", "ctc"):
        rate = _median([_expert_steps(ctrl, 1, 100 + r) for r in range(repeats)])
        rows.append({"env": "ViperXPour-v0", "obs_mode": "state", "particles": default,
                     "actions": f"expert, {ctrl}", "steps_per_s": rate})
    ref = sum(pusher) / len(pusher)
    for r in rows:
        r["vs_pusher"] = r["steps_per_s"] / ref
        if r["particles"] == default and r["actions"] == "random":
            r["target"] = STATE_TARGET if r["obs_mode"] == "state" else RGB_TARGET
            r["meets_target"] = r["steps_per_s"] >= r["target"]
    return {"pusher_v5_steps_per_s": pusher, "pusher_mean": ref, "default_particles": default, "rows": rows}


def markdown(res: dict) -> str:
    lines = [
        f"Pusher-v5 (same run, random actions): {res['pusher_mean']:.0f} steps/s",
        "",
        "| obs_mode | particles | actions | steps/s | vs Pusher-v5 | target |",
        "|---|---:|---|---:|---:|---|",
    ]
    for r in res["rows"]:
        tgt = ""
        if "target" in r:
            tgt = f"≥ {r['target']:.0f}: {'met' if r['meets_target'] else 'missed'}"
        lines.append(
            f"| {r['obs_mode']} | {r['particles']} | {r['actions']} | {r['steps_per_s']:.0f} | "
            f"{r['vs_pusher']:.2f} | {tgt} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from envs.pour_env import ViperXPourEnv
    import inspect

    default = inspect.signature(ViperXPourEnv.__init__).parameters["n_particles"].default
    p = argparse.ArgumentParser(prog="python -m bench.bench_env", description=__doc__.split("\n")[0])
    p.add_argument("--particles", default=f"8,16,{default},40", help="comma-separated particle counts")
    p.add_argument("--steps", type=int, default=1500, help="random-action steps per measurement")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--markdown", type=Path, default=None)
    args = p.parse_args(argv)
    try:
        particles = sorted({int(x) for x in args.particles.split(",") if x.strip()})
    except ValueError:
        p.error(f"--particles must be comma-separated integers, got {args.particles!r}")
    if args.steps < 10 or args.repeats < 1:
        p.error("--steps must be >= 10 and --repeats >= 1")
    if default not in particles:
        particles = sorted(set(particles) | {default})
    print(_pin_one_core(), file=sys.stderr)
    res = run(particles, args.steps, args.repeats, default)
    text = markdown(res)
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=2))
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
