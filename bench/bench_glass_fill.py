"""The camera's glass-fill estimate (:mod:`envs.glass_fill`) against the simulator's count.

Each scene: ``ViperXPour-v0`` reset with a seed; the glass and the table plane are located
on an overview RGB-D capture of the start (640x480, depth noise on, as the camera expert
does); then a drawn number of the cup's particles (0 to all, uniform) is moved into the glass
and let settle (:func:`envs.glass_fill.fill_scene`), and the glass's liquid is estimated from a
second capture. The error is ``estimate - truth``, ml, by fill level. The data are simulated:
rendered images with a modelled depth noise, not a real camera's.

Fit the gain on seeds below 10 000, report from 10 000 on::

    python -m bench.bench_glass_fill --fit --scenes 100 --seed 1000
    python -m bench.bench_glass_fill --scenes 200 --seed 10000 --json docs/results/glass_fill.json
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

#: Fill-level bins of the table, ml (of the default 100 ml).
BINS = ((0.0, 20.0), (20.0, 40.0), (40.0, 60.0), (60.0, 80.0), (80.0, 100.01))


def run(scenes: int, seed: int, *, visual_randomization: bool = False, gain: float | None = None,
        progress: bool = True) -> dict:
    """``scenes`` seeded scenes: per scene the truth and the estimate, ml; statistics by fill."""
    import gymnasium as gym

    import envs  # noqa: F401  (registers the env)
    from envs import glass_fill as G
    from envs import perception as P
    from outputs import error_stats, provenance

    started = provenance()
    env = gym.make("ViperXPour-v0", visual_randomization=visual_randomization)
    u = env.unwrapped
    cam = P.RGBDCamera(u.model, calibration=u.nominal_cameras)
    rows = []
    t0 = time.perf_counter()
    it = range(scenes)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="glass fill", unit="scene")
    try:
        for i in it:
            s = seed + i
            env.reset(seed=s)
            rng = np.random.default_rng(s)
            start = P.estimate(cam.capture(u.data, "overview"), seed=s)
            n = int(rng.integers(0, u.n_particles + 1))
            truth = G.fill_scene(env, n, rng=rng)
            row = {"seed": s, "moved": n, "truth_ml": truth, "glass_found": bool(start.glass.found)}
            if start.glass.found:
                est = G.glass_fill(cam.capture(u.data, "overview"), start.plane, start.glass.position,
                                   **({} if gain is None else {"gain": gain}))
                row.update(estimate_ml=est.ml, volume_ml=est.volume_ml, seen_fraction=est.seen_fraction,
                           reason=est.reason)
            else:
                row.update(estimate_ml=float("nan"), volume_ml=float("nan"), seen_fraction=0.0,
                           reason=start.glass.reason)
            row["error_ml"] = row["estimate_ml"] - truth
            rows.append(row)
    finally:
        cam.close()
        env.close()
    err = np.array([r["error_ml"] for r in rows])
    truth = np.array([r["truth_ml"] for r in rows])
    by_fill = {}
    for lo, hi in BINS:
        sel = (truth >= lo) & (truth < hi)
        by_fill[f"{lo:.0f}-{min(hi, 100.0):.0f} ml"] = {"abs_error_ml": error_stats(np.abs(err[sel])),
                                                        "bias_ml": float(np.nanmean(err[sel])) if sel.any() else None}
    return {
        "scenes": scenes, "seeds": [seed, seed + scenes - 1], "visual_randomization": visual_randomization,
        "gain": G.FILL_GAIN if gain is None else gain,
        "abs_error_ml": error_stats(np.abs(err)), "bias_ml": float(np.nanmean(err)),
        "by_fill": by_fill, "no_estimate": int(np.count_nonzero(~np.isfinite(err))),
        "data": "simulated renders with a modelled depth noise (not a real camera)",
        "wall_s": time.perf_counter() - t0, "per_scene": rows, "provenance": started,
    }


def fit_gain(rows: list[dict]) -> float:
    """The least-squares gain ``truth ~ gain * volume`` over the scenes with an estimate."""
    v = np.array([r["volume_ml"] for r in rows])
    t = np.array([r["truth_ml"] for r in rows])
    ok = np.isfinite(v)
    return float(v[ok] @ t[ok] / (v[ok] @ v[ok]))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.bench_glass_fill", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", type=int, default=200)
    p.add_argument("--seed", type=int, default=10000, help="first scene seed (tune below 10000)")
    p.add_argument("--fit", action="store_true", help="fit the gain on these scenes and print it")
    p.add_argument("--visual-randomization", action="store_true")
    p.add_argument("--json", type=Path, default=None, help="write the results here (.json)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    if a.scenes < 1:
        p.error(f"--scenes must be >= 1, got {a.scenes}")
    if a.fit and a.seed + a.scenes > 10000:
        p.error(f"--fit tunes on seeds below 10000; --seed {a.seed} --scenes {a.scenes} reaches {a.seed + a.scenes - 1}")
    from outputs import check_cli_outputs, write_json

    check_cli_outputs(p, [("--json", a.json, (".json",))])
    res = run(a.scenes, a.seed, visual_randomization=a.visual_randomization, progress=not a.no_progress)
    s = res["abs_error_ml"]
    print(f"glass fill over {a.scenes} scenes: |error| median {s['median']:.1f} p90 {s['p90']:.1f} ml, "
          f"bias {res['bias_ml']:+.1f} ml, no estimate {res['no_estimate']}")
    for name, row in res["by_fill"].items():
        st = row["abs_error_ml"]
        if st["n"]:
            print(f"  {name:>9}: n={st['n']:3d} |error| median {st['median']:5.1f} p90 {st['p90']:5.1f} ml, "
                  f"bias {row['bias_ml']:+.1f}")
    if a.fit:
        res["fitted_gain"] = fit_gain(res["per_scene"])
        print(f"fitted gain: {res['fitted_gain']:.3f} (now {res['gain']:.3f})")
    if a.json is not None:
        write_json(a.json, res)
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
