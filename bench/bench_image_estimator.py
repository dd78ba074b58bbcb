"""The image student's estimator, variant against variant, on the same scenes (issue #13's ablation).

    python -m bench.bench_image_estimator --json docs/results/image_estimator_ablation.json

Each variant trains a fresh :class:`training.image_policy.StateEstimator` on ``--scenes`` layout
scenes (:func:`training.imitation.distill_data.collect_layouts`: a reset each, no arm sweep, the cup on the
table, visual randomisation on unless the variant says otherwise) for ``--epochs`` epochs, and is
scored on ``--val-scenes`` other scenes (always with visual randomisation): the median and 95th
percentile of the cup's and the glass's position error (mm) and the anchor keypoints' image error
(px). The variants change one thing each against ``anchors+ce+lift`` at 84 px, the distilled
policy's design: the image size, the camera, the anchor loss (off / position error only / with
the cross-entropy), the ray lift, and visual randomisation in the training scenes. The seconds per
training sample (forward + backward, one thread) give the cost side. A short schedule, so the
numbers rank the variants; a full run trains on far more frames.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Variant", "VARIANTS", "run", "main"]


@dataclass(frozen=True)
class Variant:
    name: str
    image_size: int = 84
    camera: str = "overview"
    anchor_weight: float = 10.0
    anchor_ce: bool = True
    lift: bool = True
    train_randomization: bool = True


BASE = Variant("anchors+ce+lift, 84 px")
VARIANTS = (
    BASE,
    replace(BASE, name="64 px", image_size=64),
    replace(BASE, name="112 px", image_size=112),
    replace(BASE, name="no lift (MLP places the objects)", lift=False),
    replace(BASE, name="anchor position error only (no cross-entropy)", anchor_ce=False),
    replace(BASE, name="no anchors, no lift (regression only)", anchor_weight=0.0, lift=False),
    replace(BASE, name="trained without visual randomisation", train_randomization=False),
    replace(BASE, name="wrist camera (regression only)", camera="wrist_cam", anchor_weight=0.0, lift=False),
)


def _scenes(v: Variant, scenes: int, seed: int, randomization: bool):
    from training import distill
    from training.imitation import distill_data, distill_request

    req = distill_request.DistillRequest(out=Path("."), image_size=v.image_size, camera=v.camera,
                                         visual_randomization=randomization)
    return distill_data.collect_layouts(distill._teacher_env_kwargs(req), layouts=scenes, steps=0, every=1,
                                        grasped=0.0, seed=seed, progress=False)


def run_variant(v: Variant, *, scenes: int, val_scenes: int, epochs: int, seed: int) -> dict[str, Any]:
    import torch as th

    from training.image_policy import POUR_STATE_INDEX as idx
    from training.imitation import distill_data, distill_fits, distill_labels, distill_request

    th.manual_seed(0)
    train = _scenes(v, scenes, seed, v.train_randomization)
    val = _scenes(v, val_scenes, seed + scenes, True)
    ds = distill_data.Dataset.concat([train, val])
    rows_train, rows_val = np.arange(train.steps), np.arange(train.steps, ds.steps)
    req = distill_request.DistillRequest(out=Path("."), image_size=v.image_size, camera=v.camera, lift=v.lift)
    model, proj = distill_fits._build_model(req, *distill_fits._statistics(train.teacher), idx)
    ext = model.actor.features_extractor
    anchors = distill_labels.anchor_targets(proj, ds.teacher)
    t0 = time.process_time()
    distill_fits.fit_estimator(ext, ds, rows_train, epochs, 128, 1e-3, idx, progress=False, anchors=anchors,
                               anchor_weight=v.anchor_weight, anchor_ce=v.anchor_ce)
    per_sample = (time.process_time() - t0) / (epochs * len(rows_train))
    errors = distill_fits.estimator_errors(ext, ds, rows_val, idx)
    row: dict[str, Any] = {"variant": v.name, **v.__dict__, "cpu_s_per_sample": per_sample,
                           "cup_mm": errors["cup_pos"], "glass_mm": errors["glass_pos"], "anchor_px": None}
    if anchors is not None:
        with th.no_grad():
            _, kp = ext.estimate_with_anchors(distill_fits._obs_tensor(ds, rows_val, idx))
        px = np.linalg.norm((kp.numpy() - anchors[rows_val]) * (v.image_size / 2), axis=-1)
        row["anchor_px"] = {name: float(np.nanmedian(px[:, k])) for k, name in enumerate(("cup", "glass"))}
    return row


def run(*, scenes: int, val_scenes: int, epochs: int, seed: int, names: list[str] | None = None) -> dict[str, Any]:
    import torch as th

    from outputs import provenance

    th.set_num_threads(1)
    prov = provenance()
    t0 = time.monotonic()
    rows = [run_variant(v, scenes=scenes, val_scenes=val_scenes, epochs=epochs, seed=seed)
            for v in VARIANTS if names is None or v.name in names]
    return {"scenes": scenes, "val_scenes": val_scenes, "epochs": epochs, "seed": seed, "rows": rows,
            "wall_s": time.monotonic() - t0, "provenance": prov}


def table(result: dict[str, Any]) -> str:
    lines = ["| variant | cup: median / p95 mm | glass: median / p95 mm | anchor error, median px (cup, glass) "
             "| CPU ms per sample |", "|---|---:|---:|---:|---:|"]
    for r in result["rows"]:
        a = r["anchor_px"]
        anchor = "—" if a is None else f"{a['cup']:.2f}, {a['glass']:.2f}"
        lines.append(f"| {r['variant']} | {r['cup_mm']['median']:.1f} / {r['cup_mm']['p95']:.1f} "
                     f"| {r['glass_mm']['median']:.1f} / {r['glass_mm']['p95']:.1f} "
                     f"| {anchor} "
                     f"| {1000 * r['cpu_s_per_sample']:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from bench.report import publish
    from outputs import check_cli_outputs

    p = argparse.ArgumentParser(prog="python -m bench.bench_image_estimator", description=__doc__.split("\n")[0])
    p.add_argument("--scenes", type=int, default=2000, help="training scenes (>= 1)")
    p.add_argument("--val-scenes", type=int, default=200, help="held-out scenes (>= 1)")
    p.add_argument("--epochs", type=int, default=24, help="estimator epochs (>= 1)")
    p.add_argument("--seed", type=int, default=200_000, help="first scene's seed")
    p.add_argument("--variant", action="append", default=None, help="run only this variant (repeatable)")
    p.add_argument("--json", type=Path, default=None, help="write the results here (its folder must exist)")
    p.add_argument("--markdown", type=Path, default=None, help="write the table here")
    args = p.parse_args(argv)
    for name in ("scenes", "val_scenes", "epochs"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    known = [v.name for v in VARIANTS]
    for name in args.variant or []:
        if name not in known:
            p.error(f"--variant {name!r}: choose from {known}")
    check_cli_outputs(p, [("--json", args.json, (".json",)), ("--markdown", args.markdown, (".md",))])
    result = run(scenes=args.scenes, val_scenes=args.val_scenes, epochs=args.epochs, seed=args.seed,
                 names=args.variant)
    publish(table(result), result, markdown=args.markdown, json=args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
