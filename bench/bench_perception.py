"""Localisation error of :mod:`envs.perception` over seeded scenes, for each camera.

For each scene (``ViperXPour-v0`` reset with seed ``seed + i``):

* **overview**: one RGB-D capture (640x480, depth noise on) from the fixed overview camera
  with the arm at its start pose; the cup and the glass are estimated from it.
* **wrist**: the arm is placed (kinematically) at the expert's "above" waypoint for the
  cup *as the overview camera estimated it* (where the expert stops to look), and the
  cup is re-estimated from the wrist camera (the glass is out of its view there: the
  wrist camera refines only the cup).

The error is the distance between the estimated and the true bottom centre (the body's
origin), mm. A missed detection counts as an error of 1000 mm in every statistic
(and is counted in ``n_missed``; ``envs.perception.MISS_MM``). Statistics use the runner schema
(``outputs.error_stats``: mean, median, p90, p95, max, n). The scene data are simulated:
rendered images with a modelled depth noise, not a real camera's.

Tune on seeds below 10 000, report from 10 000 on::

    python -m bench.bench_perception --scenes 200 --seed 10000 --json docs/results/perception.json \\
        --plot docs/img/perception_error.png --picture docs/img/perception_view.png
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

TARGET_MEDIAN_MM, TARGET_P95_MM = 5.0, 10.0
CASES = (("overview", "cup"), ("overview", "glass"), ("wrist", "cup"))


def _err_mm(det, truth: np.ndarray) -> float:
    from envs.perception import MISS_MM

    return float(np.linalg.norm(det.position - truth) * 1e3) if det.found else MISS_MM


def run(scenes: int, seed: int, *, keep_frames: bool = False, progress: bool = True,
        visual_randomization: bool = False) -> dict:
    """Estimate both objects in ``scenes`` seeded scenes; the errors per camera and object.

    ``visual_randomization``: the env option (lights, colours, camera poses varied; the
    estimator keeps the MJCF's nominal camera poses as its calibration)."""
    import gymnasium as gym

    import envs  # noqa: F401  (registers the env)
    from envs import perception as P
    from envs.perception import MISS_MM
    from envs.expert import PourExpert
    from envs.kinematics import ArmIK, quat_from_yaw_tilt
    from outputs import provenance

    started = provenance()
    env = gym.make("ViperXPour-v0", visual_randomization=visual_randomization)
    u = env.unwrapped
    m, d = u.model, u.data
    cam = P.RGBDCamera(m, calibration=u.nominal_cameras)
    ik = ArmIK()
    errors = {f"{c}/{o}": [] for c, o in CASES}
    reasons = {k: {} for k in errors}
    rows, frames = [], {}
    t0 = time.perf_counter()
    it = range(scenes)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="perception", unit="scene")
    for i in it:
        s = seed + i
        env.reset(seed=s)
        cam.rng = np.random.default_rng(s)  # the depth noise of each scene is seeded too
        truth = {"cup": d.xpos[u.cup_id].copy(), "glass": d.xpos[u.glass_id].copy()}
        f_over = cam.capture(d, "overview")
        est = {"overview": P.estimate(f_over, seed=s)}
        f_wrist = None
        if est["overview"].cup.found:
            pts = PourExpert.approach_points(est["overview"].cup.position)
            q, _ = ik.solve(pts["above"], quat_from_yaw_tilt(pts["yaw"]), d.qpos[u.arm_qpos])
            d.qpos[u.arm_qpos] = q
            mujoco.mj_forward(m, d)
            f_wrist = cam.capture(d, "wrist_cam")
            est["wrist"] = P.estimate(f_wrist, seed=s, objects=("cup",))
        row = {"seed": s}
        for c, o in CASES:
            key = f"{c}/{o}"
            det = getattr(est[c], o) if c in est else None
            if det is None:
                e, why = MISS_MM, "overview missed the cup (no wrist view)"
            else:
                e, why = _err_mm(det, truth[o]), det.reason
            errors[key].append(e)
            row[key] = e if e < MISS_MM else None
            if e >= MISS_MM:
                reasons[key][why] = reasons[key].get(why, 0) + 1
        rows.append(row)
        if keep_frames and i == 0:
            frames = {"overview": (f_over, est["overview"]), "wrist": (f_wrist, est.get("wrist")),
                      "truth": truth}
    env.close()
    cam.close()
    elapsed = time.perf_counter() - t0
    cases = {}
    for key, vals in errors.items():
        st = P.error_stats_with_misses(vals)
        st["missed_reasons"] = reasons[key]
        st["meets_target"] = bool(st["median"] <= TARGET_MEDIAN_MM and st["p95"] <= TARGET_P95_MM)
        cases[key] = st
    out = {
        "runner": "bench.bench_perception",
        "scenes": scenes,
        "visual_randomization": visual_randomization,
        "seeds": [seed, seed + scenes - 1],
        "resolution": [P.WIDTH, P.HEIGHT],
        "depth_noise": dataclasses.asdict(P.DepthNoise()),
        "miss_counts_as_mm": MISS_MM,
        "target_mm": {"median": TARGET_MEDIAN_MM, "p95": TARGET_P95_MM},
        "error_mm": cases,
        "seconds": elapsed,
        "data": "simulated renders with a modelled depth noise (not a real camera)",
        "per_scene": rows,
        "provenance": started,
    }
    return (out, frames) if keep_frames else out


def plot_errors(result: dict, path: Path) -> None:
    """Cumulative distribution of the error per camera and object."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for key, style in (("overview/cup", "-"), ("overview/glass", "--"), ("wrist/cup", "-.")):
        v = np.sort([r[key] if r[key] is not None else np.inf for r in result["per_scene"]])
        y = np.arange(1, len(v) + 1) / len(v)
        st = result["error_mm"][key]
        ax.step(v, y, style, where="post",
                label=f"{key}: median {st['median']:.2f}, p95 {st['p95']:.2f} mm, missed {st['n_missed']}")
    ax.axvline(TARGET_P95_MM, color="grey", lw=0.8, ls=":")
    ax.set_xscale("log")
    ax.set_xlabel("localisation error of the bottom centre, mm")
    ax.set_ylabel(f"fraction of {result['scenes']} scenes")
    ax.set_title(f"Perception error, seeds {result['seeds'][0]}..{result['seeds'][1]} (simulated RGB-D)",
                 fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def draw_estimates(frames: dict, path: Path) -> None:
    """The overview and wrist views with the estimated cup and glass outlines drawn on."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from envs import perception as P
    from envs import scene as sc

    fig, axes = plt.subplots(1, 2, figsize=(12.8, 4.8))
    ang = np.linspace(0, 2 * np.pi, 64)
    for ax, name in zip(axes, ("overview", "wrist")):
        frame, est = frames[name]
        if frame is None:
            ax.set_axis_off()
            continue
        ax.imshow(frame.rgb)
        for obj, r, hgt, colour in (("cup", P.CUP_R, sc.CUP_HEIGHT, "lime"),
                                    ("glass", P.GLASS_R, sc.GLASS_HEIGHT, "magenta")):
            det = getattr(est, obj)
            if not det.found:
                continue
            for z in (0.0, hgt):
                ring = det.position + np.stack([r * np.cos(ang), r * np.sin(ang), np.full_like(ang, z)], 1)
                uv = P.project(frame, ring)
                ax.plot(uv[:, 0], uv[:, 1], color=colour, lw=1.2)
            c = P.project(frame, det.position)
            ax.plot(*c, "+", color=colour, ms=10)
            err = np.linalg.norm(det.position - frames["truth"][obj]) * 1e3
            ax.text(c[0] + 8, c[1] + 14, f"{obj} ({err:.1f} mm)", color=colour, fontsize=8)
        ax.set_title(f"{name} camera, 640x480: estimated bottom centres (+) and outlines", fontsize=9)
        ax.set_axis_off()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=100, format="png")
    plt.close(fig)
    # A 256-colour palette keeps the two renders under 100 kB.
    from PIL import Image

    buf.seek(0)
    Image.open(buf).convert("RGB").quantize(colors=256, method=Image.Quantize.FASTOCTREE).save(path, optimize=True)


def main(argv: list[str] | None = None) -> int:
    from outputs import check_cli_outputs, write_json

    p = argparse.ArgumentParser(prog="python -m bench.bench_perception", description=__doc__.split("\n")[0])
    p.add_argument("--scenes", type=int, default=200, help="number of seeded scenes (>= 1)")
    p.add_argument("--seed", type=int, default=10000, help="first scene's seed (tune below 10000)")
    p.add_argument("--json", type=Path, default=None, help="write the results here (its folder must exist)")
    p.add_argument("--plot", type=Path, default=None, help="PNG of the error distributions")
    p.add_argument("--picture", type=Path, default=None,
                   help="PNG of the first scene's views with the estimates (the same with --scenes 1)")
    p.add_argument("--visual-randomization", action="store_true",
                   help="the env option: lights, colours and camera poses (5 mm, 0.5 deg) varied")
    args = p.parse_args(argv)
    if args.scenes < 1:
        p.error(f"--scenes must be >= 1, got {args.scenes}")
    check_cli_outputs(p, [("--json", args.json, (".json",)), ("--plot", args.plot, (".png",)),
                          ("--picture", args.picture, (".png",))])
    result, frames = run(args.scenes, args.seed, keep_frames=True, visual_randomization=args.visual_randomization)
    for key, st in result["error_mm"].items():
        print(f"{key:15s} median {st['median']:7.2f} mm  p95 {st['p95']:7.2f} mm  max {st['max']:7.1f} mm  "
              f"missed {st['n_missed']}/{result['scenes']}  {st['missed_reasons'] or ''}")
    if args.json is not None:
        write_json(args.json, result)
        print(f"wrote {args.json}")
    if args.plot is not None:
        plot_errors(result, args.plot)
        print(f"wrote {args.plot}")
    if args.picture is not None:
        draw_estimates(frames, args.picture)
        print(f"wrote {args.picture}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
