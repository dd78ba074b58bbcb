"""Plots of an identification's held-out validation (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path


__all__ = ["plot_validation"]


def plot_validation(pred: dict, ol: dict, names: list[str], path: str | Path, title: str = "",
                    driven_by: str = "measured torque") -> Path:
    """Held-out torque (measured vs predicted) and open-loop positions per joint, one PNG.

    ``pred`` from :func:`dynamics.identification.inertial_id.predict`, ``ol`` from
    :func:`dynamics.identification.identified_model.open_loop_error`.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(names)
    fig, ax = plt.subplots(n, 2, figsize=(12, 1.8 * n), sharex="col", squeeze=False)
    t = pred["t"] - pred["t"][0]
    for i, name in enumerate(names):
        a = ax[i, 0]
        a.plot(t, pred["tau"][:, i], lw=1, label="measured (filtered)")
        a.plot(t, pred["tau_hat"][:, i], lw=1, ls="--", label="identified model")
        a.set_ylabel(f"{name}\nN·m", fontsize=8)
        a.text(0.01, 0.85, f"NRMSE {100 * pred['nrmse'][i]:.1f} %", transform=a.transAxes, fontsize=8)
        b = ax[i, 1]
        b.plot(ol["t"], ol["q"][:, i], lw=1, label="measured")
        b.plot(ol["t"], ol["q_sim"][:, i], lw=1, ls="--", label=f"open-loop model ({driven_by})")
        b.set_ylabel("rad", fontsize=8)
        b.text(0.01, 0.85, f"max |Δq| {ol['per_joint'][i]:.3f} rad", transform=b.transAxes, fontsize=8)
    ax[0, 0].legend(fontsize=7, loc="upper right")
    ax[0, 1].legend(fontsize=7, loc="upper right")
    ax[0, 0].set_title("torque (held-out log)", fontsize=9)
    ax[0, 1].set_title(f"positions, {ol['duration_s']:.0f} s open loop", fontsize=9)
    ax[-1, 0].set_xlabel("t (s)")
    ax[-1, 1].set_xlabel("t (s)")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
