"""Training curves: success rate (and poured fraction) vs environment steps or wall time, from ``evaluations.csv``."""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_evaluations(path: Path) -> list[dict]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no evaluations file: {path}")
    with path.open() as f:
        return list(csv.DictReader(f))


#: What plot_runs can put on the x axis: name -> (evaluations.csv column, scale, axis label).
X_AXES = {"env_steps": ("env_steps_total", 1.0, "environment steps (expert demos + DAgger + RL)"),
          "wall_time": ("wall_time_s", 1.0 / 60.0, "wall time, min (the run's own clock, resumes added up)")}


def _finish(fig, ax, png_path: Path, title: str, rate: bool = True, x: str = "env_steps") -> Path:
    """Shared axes (``x`` vs a 0..1 rate unless ``rate`` is False), title, and saving the PNG."""
    ax.set_xlabel(X_AXES[x][2])
    if rate:
        ax.set_ylim(-0.03, 1.05)
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    png_path = Path(png_path)
    png_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png_path)
    plt.close(fig)
    return png_path


def plot_curve(csv_path: Path, png_path: Path, title: str = "", reference: dict[str, float] | None = None) -> Path:
    """Plot success rate and poured fraction vs total env steps (expert demos and DAgger rollouts
    included on the x axis); ``reference`` maps labels (e.g. "expert") to success rates drawn as lines."""
    rows = read_evaluations(csv_path)
    if not rows:
        raise ValueError(f"{csv_path} has no evaluation rows")
    x = [int(r["env_steps_total"]) for r in rows]
    succ = [float(r["success_rate"]) for r in rows]
    poured = [float(r["fraction_in_glass"]) for r in rows]
    phases = [r["phase"] for r in rows]
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=100)
    ax.plot(x, succ, "-o", color="C0", label="success rate", ms=4)
    ax.plot(x, poured, "--s", color="C1", label="poured fraction (mean)", ms=3)
    for xi, yi, ph in zip(x, succ, phases):
        if ph != "rl":
            ax.annotate(ph, (xi, yi), textcoords="offset points", xytext=(0, 6), fontsize=7, ha="center")
    for i, (label, value) in enumerate((reference or {}).items()):
        ax.axhline(value, color=f"C{i + 2}", lw=0.8, ls=":", label=f"{label} ({value:.2f})")
    ax.set_ylabel("rate / fraction")
    ax.legend(fontsize=7, loc="lower right")
    return _finish(fig, ax, png_path, title)


#: evaluations.csv columns plot_runs can draw, with their axis labels.
METRICS = {"success_rate": "success rate (the run's evaluation seeds)", "fraction_in_glass": "poured fraction (mean)",
           "episode_return": "episode return (mean)"}


def curve_points(rows: list[dict], metric: str, x: str = "env_steps") -> tuple[list[float], list[float]]:
    """The ``(x, y)`` of one run's evaluation rows: ``x`` a :data:`X_AXES` name (env steps, or
    wall time in minutes), ``y`` the ``metric`` column."""
    if x not in X_AXES:
        raise ValueError(f"--x {x!r}: choose one of {', '.join(X_AXES)}")
    col, scale, _ = X_AXES[x]
    return [float(r[col]) * scale for r in rows], [float(r[metric]) for r in rows]


def plot_runs(runs: dict[str, Path], png_path: Path, title: str = "",
              reference: dict[str, float] | None = None, metric: str = "success_rate",
              x: str = "env_steps") -> Path:
    """``metric`` (a :data:`METRICS` column) vs ``x`` (total env steps, or wall time: a
    :data:`X_AXES` name) for several runs (label -> run folder), one line each."""
    if metric not in METRICS:
        raise ValueError(f"--metric {metric!r}: choose one of {', '.join(METRICS)}")
    if x not in X_AXES:
        raise ValueError(f"--x {x!r}: choose one of {', '.join(X_AXES)}")
    fig, ax = plt.subplots(figsize=(9.6, 3.8), dpi=100)
    for i, (label, run) in enumerate(runs.items()):
        rows = read_evaluations(Path(run) / "evaluations.csv")
        x_values, y = curve_points(rows, metric, x)
        ax.plot(x_values, y, "-o", color=f"C{i}", label=label, ms=4)
        for xi, yi, r in zip(x_values, y, rows):
            if r["phase"] != "rl":  # the stages before RL; every later point is an RL one
                ax.annotate(r["phase"], (xi, yi), textcoords="offset points", xytext=(0, 6), fontsize=7,
                            ha="center", color=f"C{i}")
    for j, (label, value) in enumerate((reference or {}).items()):
        ax.axhline(value, color="0.4" if j == 0 else "0.7", lw=0.9, ls=":", label=f"{label} ({value:.2f})")
    ax.set_ylabel(METRICS[metric])
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # outside: keep the lines visible
    return _finish(fig, ax, png_path, title, rate=metric != "episode_return", x=x)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("run", type=Path, nargs="+",
                    help="training run folder(s) holding evaluations.csv; LABEL=FOLDER names a line")
    ap.add_argument("--out", type=Path, default=None, help="PNG path (default RUN/curve.png for one run)")
    ap.add_argument("--title", default="")
    ap.add_argument("--metric", default="success_rate", choices=sorted(METRICS),
                    help="what to draw per run (several runs, or one with --metric): default success_rate")
    ap.add_argument("--ref", action="append", default=[], metavar="LABEL=RATE",
                    help="horizontal reference line, e.g. expert=0.96")
    ap.add_argument("--x", default="env_steps", choices=sorted(X_AXES),
                    help="x axis for several runs: env_steps (default) or wall_time (minutes)")
    a = ap.parse_args(argv)
    ref = {}
    for item in a.ref:
        label, _, val = item.partition("=")
        ref[label] = float(val)
    if len(a.run) == 1 and "=" not in str(a.run[0]) and a.metric == "success_rate" and a.x == "env_steps":
        out = plot_curve(a.run[0] / "evaluations.csv", a.out or a.run[0] / "curve.png", a.title, ref)
    else:
        if a.out is None:
            ap.error("--out is needed with several runs, --metric or --x")
        runs = {}
        for item in map(str, a.run):
            label, _, folder = item.rpartition("=")
            runs[label or Path(folder).name] = Path(folder)
        out = plot_runs(runs, a.out, a.title, ref, metric=a.metric, x=a.x)
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
