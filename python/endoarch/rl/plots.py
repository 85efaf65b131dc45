"""Training curves (like the paper's Fig. 5) and example tip trajectories (like Fig. 6)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    if not path.exists():
        return {}
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    out = {}
    for k in rows[0]:
        try:
            out[k] = np.array([_number(r[k]) for r in rows])
        except ValueError:
            out[k] = np.array([r[k] for r in rows])
    return out


def _number(text: str) -> float:
    if text in ("", "None"):
        return np.nan
    if text in ("True", "False"):
        return float(text == "True")
    return float(text)


def _rolling(x: np.ndarray, n: int) -> np.ndarray:
    if len(x) == 0:
        return x
    c = np.cumsum(np.insert(x.astype(float), 0, 0.0))
    k = np.minimum(np.arange(1, len(x) + 1), n)
    return (c[1:] - c[np.arange(1, len(x) + 1) - k]) / k


def plot_runs(run_dirs, out) -> Path:
    """Evaluation success, translation speed and trajectory length against exploration steps
    (top row) and episodes (bottom row); exploration success (rolling 100 episodes) dashed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = [("success", "success rate", 100.0), ("average_translation_speed", "translation speed [mm/s]", 1.0),
               ("trajectory_length", "trajectory length [mm]", 1.0)]
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), squeeze=False)
    for ci, run in enumerate(run_dirs):
        run = Path(run)
        ev, ep = _read_csv(run / "eval.csv"), _read_csv(run / "episodes.csv")
        color = f"C{ci % 10}"
        label = run.name
        for row, xkey in enumerate(("env_steps", "episodes")):
            for col, (key, ylabel, scale) in enumerate(metrics):
                ax = axes[row, col]
                if ev and key in ev:
                    ax.plot(ev[xkey], scale * ev[key], "o-", color=color, ms=3, label=f"{label} (eval)")
                if ep and key in ep:
                    x = ep["env_steps"] if xkey == "env_steps" else ep["episode"]
                    ax.plot(x, scale * _rolling(ep[key], 100), "--", color=color, lw=0.8, alpha=0.7,
                            label=f"{label} (exploration)")
                ax.set_xlabel("exploration steps" if xkey == "env_steps" else "episodes")
                ax.set_ylabel(ylabel + (" [%]" if key == "success" else ""))
                ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_trajectories(records: list[dict], out, max_panels: int = 6) -> Path:
    """Tip trajectories in the LAO tracking frame over the projected vessel centerlines."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recs = [r for r in records if "tip_2d" in r][:max_panels]
    n = max(1, len(recs))
    cols = min(3, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.2 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, r in zip(axes.flat, recs):
        ax.axis("on")
        frame, arch = r["frame"], r["arch"]
        for branch in arch.branches.values():
            c = frame.project(branch.centerline)
            ax.plot(c[:, 0], c[:, 1], color="0.75", lw=max(1.0, 2.0 * float(np.mean(branch.radii))),
                    alpha=0.6, solid_capstyle="round")
        tip = r["tip_2d"]
        ax.plot(tip[:, 0], tip[:, 1], color="C0" if r["success"] else "C3", lw=1.2)
        ax.plot(*tip[0], "ko", ms=3)
        ax.plot(*r["target_2d"], "*", color="gold", ms=12, mec="k")
        ax.set_title(f"{r['geometry_id']} -> {r['target_branch']}: "
                     f"{'reached' if r['success'] else 'missed'} ({r['steps']} steps)", fontsize=8)
        ax.set_aspect("equal")
        ax.set_xlabel("x' [mm]")
        ax.set_ylabel("z' [mm]")
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
