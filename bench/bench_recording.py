"""Cost of rerun recording on a ViperXPour-v0 trial at the control rate (issue 7 target: ≤ 25 %).

The same seeded expert episode runs with recording off (the default ``NullRecorder``
path, i.e. exactly what a command does without ``--rerun``) and on (``--rerun`` to a
temporary file), interleaved off/on/off/on so machine load affects both alike. Two trials:

* ``images from obs``: ``obs_mode="state+rgb"`` (84×84 overview image rendered by the env
  for the policy every step); the recording logs that image, the 3D scene (bodies + all
  particles), every joint signal, reward, fractions and actions. This is the issue's
  "at the control rate with images on" case.
* ``recorder renders``: ``obs_mode="state"``; the recording renders its own 120×160
  overview image each step (what ``python -m envs.expert --rerun`` does), so the ratio
  includes that rendering.

Run: ``python -m bench.bench_recording [--steps 300] [--repeats 2] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

TARGET = 1.25  # on/off wall-time ratio allowed by the issue


def _trial(obs_mode: str, rrd: Path | None, steps: int, seed: int) -> tuple[float, int]:
    """One expert episode prefix of ``steps`` control steps; returns (wall s, steps run)."""
    import gymnasium as gym
    import numpy as np

    import envs  # noqa: F401  (registers ViperXPour-v0)
    from envs.expert import PourExpert
    from recording import open_recording, trial_logger

    env = gym.make("ViperXPour-v0", obs_mode=obs_mode)
    expert = PourExpert("servo")
    obs, info = env.reset(seed=seed)
    env.step(np.zeros(env.action_space.shape, dtype=np.float32))  # warm up renderers/caches
    obs, info = env.reset(seed=seed)
    t0 = time.perf_counter()
    with open_recording(rrd, "viperx-pour-bench") as rec:
        log = trial_logger(rec, env)
        log.reset(obs, info, meta={"seed": seed})
        state, start, n = None, True, 0
        for n in range(1, steps + 1):
            o = obs["state"] if isinstance(obs, dict) else obs
            action, state = expert.predict(o, state, episode_start=start)
            start = False
            obs, r, term, trunc, info = env.step(action)
            log.step(obs, action, r, info)
            if term or trunc:
                break
        log.close()
    wall = time.perf_counter() - t0
    env.close()
    return wall, n


def measure(obs_mode: str, steps: int, repeats: int, seed: int, folder: Path) -> dict:
    off, on, sizes = [], [], []
    n_steps = 0
    for k in range(repeats):
        w, n_steps = _trial(obs_mode, None, steps, seed)
        off.append(w)
        path = folder / f"bench_{obs_mode.replace('+', '_')}_{k}.rrd"
        w, _ = _trial(obs_mode, path, steps, seed)
        on.append(w)
        sizes.append(path.stat().st_size)
    off_m, on_m = statistics.median(off), statistics.median(on)
    return {
        "obs_mode": obs_mode,
        "steps": n_steps,
        "repeats": repeats,
        "off_s": off,
        "on_s": on,
        "off_ms_per_step": 1e3 * off_m / n_steps,
        "on_ms_per_step": 1e3 * on_m / n_steps,
        "ratio_median": on_m / off_m,
        "ratio_best": min(on) / min(off),
        "rrd_bytes_per_step": statistics.median(sizes) / (n_steps + 1),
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
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_recording_") as tmp:
        kinds = [("images from obs", "state+rgb")]
        if not args.only_obs_images:
            kinds.append(("recorder renders", "state"))
        for label, mode in kinds:
            print(f"measuring {label} ({mode}): {args.repeats} × (off, on) × {args.steps} steps ...", flush=True)
            res = measure(mode, args.steps, args.repeats, args.seed, Path(tmp))
            res["trial"] = label
            rows.append(res)
    print()
    print("| trial | obs_mode | off ms/step | on ms/step | on/off (median) | on/off (best) | rrd kB/step | target |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        ok = "ok" if r["ratio_median"] <= TARGET else "MISSED"
        print(
            f"| {r['trial']} | {r['obs_mode']} | {r['off_ms_per_step']:.2f} | {r['on_ms_per_step']:.2f} | "
            f"{r['ratio_median']:.3f} | {r['ratio_best']:.3f} | {r['rrd_bytes_per_step'] / 1e3:.1f} | "
            f"≤ {TARGET:.2f}: {ok} |"
        )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"target_ratio": TARGET, "results": rows}, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
