"""Cost of rerun recording on a ViperXPour-v0 trial at the control rate (issue 7 target: ≤ 25 %).

The same seeded expert episode runs with recording off (the default ``NullRecorder``
path, i.e. exactly what a command does without ``--rerun``) and on (``--rerun`` to a
temporary file), interleaved off/on/off/on so machine load affects both alike. Reported:
wall-time ratio on/off (noisy on a shared machine), process-CPU-time ratio (includes
rerun's background threads, insensitive to other processes), and the *direct* ratio:
trial wall time over trial wall time minus the time spent inside the recording calls.
Two trials:

* ``images from obs``: ``obs_mode="state+rgb"`` (84×84 overview image rendered by the env
  for the policy every step); the recording logs that image, the 3D scene (bodies + all
  particles), every joint signal, reward, fractions and actions. This is the issue's
  "at the control rate with images on" case.
* ``recorder renders``: ``obs_mode="state"``; the recording renders its own 120×160
  overview image each step (what ``python -m envs.expert --rerun`` does), so the ratio
  includes that rendering.
* ``no images``: ``obs_mode="state"`` recorded without camera images (the cost of the
  3D scene, joint series and scalars alone).

Run: ``python -m bench.bench_recording [--steps 300] [--repeats 2] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

TARGET = 1.25  # on/off wall-time ratio allowed by the issue


def _trial(obs_mode: str, rrd: Path | None, steps: int, seed: int, cameras: tuple[str, ...] | None = None) -> dict:
    """One expert episode of up to ``steps`` control steps.

    Returns wall and process-CPU seconds of the whole trial, the wall seconds spent inside
    recording calls (opening, per-step logging, closing: the direct cost), and the steps.
    """
    import gymnasium as gym
    import numpy as np

    import envs  # noqa: F401  (registers ViperXPour-v0)
    from envs.expert import PourExpert
    from envs.tasks import ENV_ID
    from recording import open_recording, trial_logger

    env = gym.make(ENV_ID, obs_mode=obs_mode)
    expert = PourExpert("servo")
    obs, info = env.reset(seed=seed)
    env.step(np.zeros(env.action_space.shape, dtype=np.float32))  # warm up renderers/caches
    obs, info = env.reset(seed=seed)
    clock = time.perf_counter
    t0, c0 = clock(), time.process_time()
    s = clock()
    rec = open_recording(rrd, "viperx-pour-bench")
    plot = env.unwrapped.recording_plot()  # what the task asks the recording to plot
    log = trial_logger(rec, env, plot=plot) if cameras is None else trial_logger(rec, env, plot=plot, cameras=cameras)
    log.reset(obs, info, meta={"seed": seed})
    in_log = clock() - s
    state, start, n = None, True, 0
    for n in range(1, steps + 1):
        o = obs["state"] if isinstance(obs, dict) else obs
        action, state = expert.predict(o, state, episode_start=start)
        start = False
        obs, r, term, trunc, info = env.step(action)
        s = clock()
        log.step(obs, action, r, info)
        in_log += clock() - s
        if term or trunc:
            break
    s = clock()
    log.close()
    rec.close()
    in_log += clock() - s
    out = {"wall": clock() - t0, "cpu": time.process_time() - c0, "in_log": in_log, "steps": n}
    env.close()
    return out


def measure(obs_mode: str, steps: int, repeats: int, seed: int, folder: Path, cameras=None) -> dict:
    off, on, sizes = [], [], []
    for k in range(repeats):
        off.append(_trial(obs_mode, None, steps, seed))
        path = folder / f"bench_{obs_mode.replace('+', '_')}_{k}.rrd"
        on.append(_trial(obs_mode, path, steps, seed, cameras))
        sizes.append(path.stat().st_size)
    n = off[0]["steps"]
    med = lambda runs, key: statistics.median(r[key] for r in runs)  # noqa: E731
    off_wall, on_wall = med(off, "wall"), med(on, "wall")
    in_log = med(on, "in_log")
    return {
        "obs_mode": obs_mode,
        "steps": n,
        "repeats": repeats,
        "off": off,
        "on": on,
        "off_ms_per_step": 1e3 * off_wall / n,
        "on_ms_per_step": 1e3 * on_wall / n,
        "ratio_wall": on_wall / off_wall,
        "ratio_cpu": med(on, "cpu") / med(off, "cpu"),
        # the time inside recording calls, relative to the same trial without them
        "ratio_direct": on_wall / (on_wall - in_log),
        "log_ms_per_step": 1e3 * in_log / n,
        "rrd_bytes_per_step": statistics.median(sizes) / (n + 1),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.bench_recording", description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=300, help="control steps per trial (25 Hz; 300 = a full episode)")
    p.add_argument("--repeats", type=int, default=2, help="off/on pairs per trial kind")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=None, help="also write the results here")
    p.add_argument("--only-obs-images", action="store_true", help="skip the recorder-renders trial")
    args = p.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        p.error("--steps and --repeats must be >= 1")
    from outputs import check_cli_outputs

    check_cli_outputs(p, [("--json", args.json, (".json",))])
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_recording_") as tmp:
        kinds = [("images from obs", "state+rgb", None)]
        if not args.only_obs_images:
            kinds += [("recorder renders", "state", None), ("no images", "state", ())]
        for label, mode, cams in kinds:
            print(f"measuring {label} ({mode}): {args.repeats} × (off, on) × {args.steps} steps ...", flush=True)
            res = measure(mode, args.steps, args.repeats, args.seed, Path(tmp), cams)
            res["trial"] = label
            rows.append(res)
    print()
    print(
        "| trial | obs_mode | off ms/step | on ms/step | in recording calls ms/step "
        "| on/off wall | on/off CPU | direct ratio | rrd kB/step | target ≤ 1.25 (direct) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ok = "ok" if r["ratio_direct"] <= TARGET else "MISSED"
        print(
            f"| {r['trial']} | {r['obs_mode']} | {r['off_ms_per_step']:.2f} | {r['on_ms_per_step']:.2f} | "
            f"{r['log_ms_per_step']:.2f} | {r['ratio_wall']:.3f} | {r['ratio_cpu']:.3f} | "
            f"{r['ratio_direct']:.3f} | {r['rrd_bytes_per_step'] / 1e3:.1f} | {ok} |"
        )
    if args.json is not None:
        from outputs import provenance, write_json

        write_json(args.json, {"target_ratio": TARGET, "results": rows, "provenance": provenance()})
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
