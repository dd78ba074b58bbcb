"""Env speed of ``ViperXPour-v0`` against Gymnasium's ``Pusher-v5`` (issue 5 targets).

Measures env steps per second on one core (the process is pinned to one CPU where the OS
allows), in the same run:

* ``Pusher-v5`` with random actions (the reference);
* ``ViperXPour-v0`` ``obs_mode="state"`` with random actions, for each particle count;
* ``obs_mode="rgb"`` (84x84 overview camera) with random actions, for each particle count;
* expert-driven episodes (grasp, carry, pour: the contact-heavy case), timing only
  ``env.step``, with the ``servo`` and ``ctc`` controllers at the default particle count.

Targets (reported, not asserted), as ratios measured in the same run because absolute
speeds differ by 2x between machines: at the default particle count, ``"state"`` at least
0.04 x Pusher-v5's steps/s, and ``"rgb"`` 84x84 at least 0.3 x the state mode's steps/s.
Each number is the median of ``--repeats`` rounds; every round measures every case in turn
(all envs are made first), so that a slow spell of a shared machine hits all cases alike. The JSON records the CPU, the library
versions and the git commit (``outputs.provenance``).

With random actions the arm rarely touches the cup, so the cup of liquid mostly sleeps
(MuJoCo's sleeping islands, on in this env): that is what early exploration costs. The
expert rows (grasp, carry, pour: everything awake and in contact) show the other end.
Both wall-clock rates and rates per CPU-second of this process are printed: on a shared,
busy machine the wall-clock rate mostly measures the other jobs, while CPU time still
measures this code (Mesa's llvmpipe is kept to one thread so CPU time is one core's).

Run: ``python -m bench.bench_env [--particles 8,16,24,40] [--steps 1500] [--repeats 3]
[--json PATH] [--markdown PATH]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
# One core: keep Mesa's software rasteriser (llvmpipe) to a single thread as well.
os.environ.setdefault("LP_NUM_THREADS", "1")

STATE_VS_PUSHER = 0.04  # state steps/s at least this times Pusher-v5's, same run
RGB_VS_STATE = 0.3  # rgb 84x84 steps/s at least this times the state mode's, same run


def _pin_one_core() -> str:
    try:
        cpu = sorted(os.sched_getaffinity(0))[0]
        os.sched_setaffinity(0, {cpu})
        return f"pinned to CPU {cpu}"
    except (AttributeError, OSError):
        return "not pinned (no sched_setaffinity)"


class _Clock:
    """Wall time and this process's CPU time (all its threads), accumulated."""

    def __init__(self) -> None:
        self.wall = self.cpu = 0.0

    def __enter__(self):
        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc) -> None:
        self.wall += time.perf_counter() - self._w
        self.cpu += time.process_time() - self._c


def _random_steps(env, steps: int, seed: int) -> tuple[float, float]:
    """(wall, CPU) steps/s of ``steps`` random-action steps (resets not timed)."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    clock = _Clock()
    for a in actions:
        with clock:
            _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / clock.wall, steps / clock.cpu


def _expert_steps(controller: str, episodes: int, seed: int) -> tuple[float, float]:
    """(wall, CPU) steps/s of expert episodes, timing only ``env.step``."""
    import gymnasium as gym

    from envs.expert import PourExpert
    from envs.tasks import ENV_ID

    env = gym.make(ENV_ID, controller=controller)
    expert = PourExpert(controller)
    steps, clock = 0, _Clock()
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        state, start, done = None, True, False
        while not done:
            action, state = expert.predict(obs, state, episode_start=start)
            start = False
            with clock:
                obs, _, term, trunc, _ = env.step(action)
            steps += 1
            done = term or trunc
    env.close()
    return steps / clock.wall, steps / clock.cpu


def _median(runs: list[tuple[float, float]]) -> tuple[float, float]:
    """Per-column median of (wall, CPU) rates."""
    cols = [sorted(c) for c in zip(*runs)]
    return tuple(c[len(c) // 2] for c in cols)


def run(particles: list[int], steps: int, repeats: int, default: int, progress: bool = True) -> dict:
    import gymnasium as gym

    import envs  # noqa: F401  (registers ViperXPour-v0)
    from envs.controllers import CONTROLLER_NAMES
    from envs.tasks import ENV_ID

    rows: list[dict] = []
    jobs = [("Pusher-v5", "state", None, "random", {})]
    for n in particles:
        jobs.append((ENV_ID, "state", n, "random", {"n_particles": n}))
    for n in particles:
        jobs.append((ENV_ID, "rgb", n, "random", {"n_particles": n, "obs_mode": "rgb", "image_size": 84}))
    jobs.append((ENV_ID, "state", default, "random, ctc", {"controller": "ctc"}))
    # All envs exist at once and every repeat measures each case in turn (round robin), so a
    # slow spell of a shared machine slows all cases alike instead of skewing one ratio.
    made = []
    for env_id, mode, n, how, kw in jobs:
        env = gym.make(env_id, **kw)
        _random_steps(env, 50, 0)  # warm-up (renderer, caches)
        made.append(env)
    runs: list[list[tuple[float, float]]] = [[] for _ in jobs]
    it = range(repeats)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="bench_env rounds", unit="round")
    for r in it:
        for k, env in enumerate(made):
            runs[k].append(_random_steps(env, steps, 1 + r))
    for env in made:
        env.close()
    pusher = runs[0]
    for (env_id, mode, n, how, kw), res in zip(jobs[1:], runs[1:]):
        wall, cpu = _median(res)
        rows.append({"env": env_id, "obs_mode": mode, "particles": n, "actions": how,
                     "steps_per_s": wall, "steps_per_cpu_s": cpu})
    for ctrl in CONTROLLER_NAMES:
        wall, cpu = _median([_expert_steps(ctrl, 1, 100 + r) for r in range(repeats)])
        rows.append({"env": ENV_ID, "obs_mode": "state", "particles": default,
                     "actions": f"expert, {ctrl}", "steps_per_s": wall, "steps_per_cpu_s": cpu})
    pusher = [_median(pusher)]
    ref = sum(p[0] for p in pusher) / len(pusher)
    ref_cpu = sum(p[1] for p in pusher) / len(pusher)
    state = next(r for r in rows if r["obs_mode"] == "state" and r["particles"] == default
                 and r["actions"] == "random")
    for r in rows:
        r["vs_pusher"] = r["steps_per_s"] / ref
        r["vs_pusher_cpu"] = r["steps_per_cpu_s"] / ref_cpu
        r["vs_state"] = r["steps_per_s"] / state["steps_per_s"]
        if r["particles"] == default and r["actions"] == "random":
            if r["obs_mode"] == "state":
                r["target"] = f">= {STATE_VS_PUSHER} x Pusher-v5"
                r["meets_target"] = r["vs_pusher"] >= STATE_VS_PUSHER
            else:
                r["target"] = f">= {RGB_VS_STATE} x state"
                r["meets_target"] = r["vs_state"] >= RGB_VS_STATE
    from outputs import provenance

    return {"pusher_v5": pusher, "pusher_mean": ref, "pusher_mean_cpu": ref_cpu,
            "default_particles": default, "rows": rows, "provenance": provenance()}


def markdown(res: dict) -> str:
    lines = [
        f"Pusher-v5 (same run, random actions): {res['pusher_mean']:.0f} steps/s wall, "
        f"{res['pusher_mean_cpu']:.0f} steps per CPU-second",
        "",
        "| obs_mode | particles | actions | steps/s (wall) | steps/CPU-s | vs Pusher-v5 | vs state | target |",
        "|---|---:|---|---:|---:|---:|---:|---|",
    ]
    for r in res["rows"]:
        tgt = ""
        if "target" in r:
            tgt = f"{r['target']}: {'met' if r['meets_target'] else 'missed'}"
        lines.append(
            f"| {r['obs_mode']} | {r['particles']} | {r['actions']} | {r['steps_per_s']:.0f} | "
            f"{r['steps_per_cpu_s']:.0f} | {r['vs_pusher']:.3f} | {r['vs_state']:.2f} | {tgt} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from envs.pour_env import ViperXPourEnv
    import inspect

    default = inspect.signature(ViperXPourEnv.__init__).parameters["n_particles"].default
    p = argparse.ArgumentParser(prog="python -m bench.bench_env", description=__doc__.split("\n")[0])
    p.add_argument("--particles", default="16,50,100", help="comma-separated particle counts (the default count is always added)")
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
    from outputs import check_cli_outputs

    from bench.report import publish

    check_cli_outputs(p, [("--json", args.json, (".json",)), ("--markdown", args.markdown, (".md",))])
    print(_pin_one_core(), file=sys.stderr)
    res = run(particles, args.steps, args.repeats, default)
    publish(markdown(res), res, markdown=args.markdown, json=args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
