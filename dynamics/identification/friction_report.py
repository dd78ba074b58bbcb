"""Tables, JSON and plots for the friction experiment (matplotlib, Agg backend)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from .identify import FitResult
from .simulate import SimResult
from .trials import Trial

__all__ = ["fit_table", "print_table", "results_json", "plot_heldout", "plot_friction_curves"]

MUJOCO_COLOUR = "tab:blue"
EOM_COLOUR = "tab:orange"


def fit_table(rows: list[dict], heldout: dict[str, np.ndarray] | None, names: Sequence[str],
              title: str):
    """A ``rich`` table: joint, parameter, truth, fitted, error %, held-out max |Δq|."""
    from rich.table import Table

    tab = Table(title=title, show_lines=False)
    for col, just in (("joint", "left"), ("param", "left"), ("truth", "right"),
                      ("fitted", "right"), ("error %", "right"), ("held-out max|Δq| rad", "right")):
        tab.add_column(col, justify=just)
    last = None
    for r in rows:
        i = list(names).index(r["joint"])
        dq = ""
        if heldout is not None and r["joint"] != last:
            dq = f"{heldout['max_abs_q'][i]:.2e}"
        err = r["error_pct"]
        tab.add_row(r["joint"] if r["joint"] != last else "", r["param"], f"{r['truth']:.4g}",
                    f"{r['fitted']:.4g}", "inf" if math.isinf(err) else f"{err:.2f}", dq)
        last = r["joint"]
    return tab


def print_table(*args, **kw) -> None:
    from rich.console import Console

    Console().print(fit_table(*args, **kw))


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return [_jsonable(v) for v in x.tolist()] if x.ndim else _jsonable(x.item())
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else None  # JSON has no NaN/Infinity
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def results_json(path: str | Path, *, model_path: str, settings: dict, names: Sequence[str],
                 truth: dict, results: list[dict]) -> Path:
    """Write the machine-readable results: one entry per (friction model, method)."""
    from outputs import write_json

    doc = {"model": str(model_path), "joints": list(names), "settings": settings,
           "truth": truth, "results": results}
    return write_json(path, _jsonable(doc))  # NaN and Infinity become null


def result_entry(fit: FitResult, rows: list[dict], heldout: dict[str, np.ndarray]) -> dict:
    return {
        "friction": fit.model.name,
        "method": fit.method,
        "param_names": list(fit.model.param_names),
        "params": fit.params,
        "residual": fit.residual,
        "wall_time_s": fit.wall_time,
        "info": fit.info,
        "table": rows,
        "heldout_max_abs_q": heldout["max_abs_q"],
        "heldout_max_abs_qd": heldout["max_abs_qd"],
    }


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: str | Path, dpi: int) -> Path:
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_heldout(heldout: Trial, sim: SimResult, path: str | Path, *, title: str = "",
                 dpi: int = 80) -> Path:
    """One row per joint, q (left) and q̇ (right): MuJoCo vs EOM + friction on the held-out trial."""
    plt = _plt()
    n = heldout.n
    fig, axes = plt.subplots(n, 2, figsize=(10, 1.5 * n + 0.8), sharex=True, squeeze=False)
    for i, name in enumerate(heldout.joint_names):
        for j, (ref, val, unit) in enumerate(((heldout.q, sim.q, "rad"),
                                              (heldout.qd, sim.qd, "rad/s"))):
            ax = axes[i, j]
            ax.plot(heldout.t, ref[:, i], color=MUJOCO_COLOUR, lw=1.6, label="MuJoCo")
            ax.plot(sim.t, val[:, i], color=EOM_COLOUR, lw=1.0, ls="--", label="EOM + friction")
            err = np.max(np.abs(val[:, i] - ref[:, i]))
            ax.set_ylabel(f"{name}\n[{unit}]", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.text(0.99, 0.04, f"max |Δ| {err:.1e}", transform=ax.transAxes, ha="right",
                    va="bottom", fontsize=7)
    axes[0, 0].set_title("q", fontsize=9)
    axes[0, 1].set_title("q̇", fontsize=9)
    axes[-1, 0].set_xlabel("t [s]", fontsize=8)
    axes[-1, 1].set_xlabel("t [s]", fontsize=8)
    axes[0, 1].legend(fontsize=7, loc="upper right")
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(plt, fig, path, dpi)


def plot_friction_curves(trial: Trial, residual: np.ndarray, fits: list[FitResult],
                         truth: dict[str, np.ndarray], path: str | Path, *,
                         v_band: float | None = None, max_points: int = 2500,
                         dpi: int = 80) -> Path:
    """Friction torque vs velocity per joint: measured residual, MJCF truth, fitted curves."""
    plt = _plt()
    from .friction import CoulombViscous

    n = trial.n
    cols = 3 if n > 4 else n
    rows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
    rng = np.random.default_rng(0)
    sel = rng.choice(len(trial), min(max_points, len(trial)), replace=False)
    truth_model = CoulombViscous(v_eps=0.0)
    p_truth = truth_model.from_truth(truth["damping"], truth["frictionloss"])
    colours = ["tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink"]
    for i, name in enumerate(trial.joint_names):
        ax = axes.flat[i]
        v = trial.qd[sel, i]
        ax.scatter(v, residual[sel, i], s=2, color="0.6", alpha=0.5, label="τ − D q̈ − C q̇ − G")
        lim = max(np.max(np.abs(trial.qd[:, i])), 1e-3)
        grid = np.linspace(-lim, lim, 401)
        tv = truth_model.torque(grid[:, None], p_truth[i:i + 1])[:, 0]
        ax.plot(grid, tv, color="k", lw=2.2, label="MJCF truth")
        for c, fit in zip(colours, fits):
            fv = fit.model.with_width(0.0).torque(grid[:, None], fit.params[i:i + 1])[:, 0]
            ax.plot(grid, fv, color=c, lw=1.1, ls="--", label=f"{fit.model.name} / {fit.method}")
        if v_band:
            ax.axvspan(-v_band, v_band, color=MUJOCO_COLOUR, alpha=0.08, label="excluded band")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("q̇ [rad/s]", fontsize=8)
        ax.set_ylabel("friction torque [N·m]", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6, loc="upper left")
    return _save(plt, fig, path, dpi)
