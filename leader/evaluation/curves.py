"""Learning curves of a training run (the paper's figure 3): reward, collision rate and speed against iterations.

Reads, in this order of preference, from a run folder of ``leader train``:

- ``curves.csv``: one row per finished training episode (``updates`` is the
  learner's iteration count, ``phase`` says warm-up or learned);
- any other ``*.csv`` or ``*.jsonl`` with the same kind of columns (for
  ``log.jsonl``: the ``recent_*`` running means);
- TensorBoard event files (``charts/episodic_return``, ``charts/collision_rate``,
  ``charts/mean_speed``, against environment steps), through tensorboard's
  ``EventAccumulator``.

    curves = load_curves("runs/leader-s1")
    plot_curves(curves, "docs/learning_curves.png", baselines={"uniform": summary, ...})
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# (metric, panel title)
PANELS = (
    ("reward", "(a) average cumulative reward"),
    ("collisions_per_1000_steps", "(b) collision rate [/1000 steps]"),
    ("mean_speed", "(c) average speed [m/s]"),
)
ALIASES = {
    "reward": ("reward", "episodic_return", "charts/episodic_return", "recent_reward", "cumulative_reward",
               "return"),
    "collisions_per_1000_steps": ("collisions_per_1000_steps", "collision_rate", "charts/collision_rate",
                                  "recent_collision_rate"),
    "mean_speed": ("mean_speed", "charts/mean_speed", "recent_mean_speed", "average_speed", "speed"),
}
# The x axis: the learner's iterations where the log has them.
X_ALIASES = ("updates", "iteration", "iterations", "iter", "env_steps", "global_step", "step", "episode")
X_LABELS = {"updates": "training iterations (learner updates)", "env_steps": "environment steps (decisions)",
            "episode": "training episodes"}


class CurvesError(ValueError):
    """No learning curves where they were looked for."""


@dataclass
class Curves:
    """Learning curves: per metric, (x, y) arrays in log order.

    Attributes:
        source: the file the curves came from.
        x_name: what x counts (``updates``, ``env_steps``, ...).
        series: metric -> ((n,) x, (n,) y).
        warmup_until: x where the warm-up (uniform attention, critic only) ended, or None.
        episode_steps: the median training episode length [decisions], where the log says.
    """

    source: str
    x_name: str
    series: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    warmup_until: float | None = None
    episode_steps: float | None = None


def _pick(names, aliases) -> str | None:
    for a in aliases:
        if a in names:
            return a
    return None


def _from_rows(rows: list[dict], source: str, x: str | None = None) -> Curves | None:
    if not rows:
        return None
    names = set().union(*(r.keys() for r in rows))
    x_name = _pick(names, (x,) if x else X_ALIASES)
    found = {m: _pick(names, ALIASES[m]) for m, _ in PANELS}
    if x_name is None or not any(found.values()):
        return None
    curves = Curves(source=source, x_name=x_name)
    for metric, col in found.items():
        if col is None:
            continue
        pts = [(float(r[x_name]), float(r[col])) for r in rows
               if r.get(col) not in (None, "") and r.get(x_name) not in (None, "")]
        if pts:
            xy = np.array(pts, dtype=np.float64)
            curves.series[metric] = (xy[:, 0], xy[:, 1])
    steps = [float(r["steps"]) for r in rows if r.get("steps") not in (None, "")]
    if steps:
        curves.episode_steps = float(np.median(steps))
    if "phase" in names:
        warm = [float(r[x_name]) for r in rows if r.get("phase") == "warmup" and r.get(x_name) not in (None, "")]
        learned = [r for r in rows if r.get("phase") not in (None, "", "warmup")]
        if warm and learned:
            curves.warmup_until = max(warm)
    return curves if curves.series else None


def _read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _read_jsonl(path: Path) -> list[dict]:
    rows = []
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue  # a line cut short by a live writer
        if isinstance(row, dict):
            rows.append(row)
    return rows


def _from_tensorboard(run_dir: Path) -> Curves | None:
    files = sorted(run_dir.rglob("events.out.tfevents.*"))
    if not files:
        return None
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    curves = Curves(source="", x_name="env_steps")
    for folder in sorted({f.parent for f in files}):
        acc = EventAccumulator(str(folder), size_guidance={"scalars": 0})
        acc.Reload()
        tags = set(acc.Tags().get("scalars", []))
        for metric, _ in PANELS:
            tag = _pick(tags, ALIASES[metric])
            if tag is None or metric in curves.series:
                continue
            events = acc.Scalars(tag)
            if events:
                curves.series[metric] = (np.array([e.step for e in events], dtype=np.float64),
                                         np.array([e.value for e in events], dtype=np.float64))
                curves.source = str(folder)
    return curves if curves.series else None


def load_curves(run_dir: str | os.PathLike, x: str | None = None) -> Curves:
    """The learning curves of a run folder (or of one log file).

    ``x``: the column to plot against (e.g. ``env_steps``, which every run's
    log has, to put runs of different learners on one axis); default the first
    of :data:`X_ALIASES` the log has. TensorBoard events are always against
    environment steps.

    Raises:
        CurvesError: nothing readable with an x column and at least one curve.
    """
    run_dir = Path(run_dir)
    if run_dir.is_file():
        rows = _read_csv(run_dir) if run_dir.suffix == ".csv" else _read_jsonl(run_dir)
        curves = _from_rows(rows, str(run_dir), x)
        if curves is None:
            raise CurvesError(f"{run_dir}: no iteration column and learning-curve columns")
        return curves
    if not run_dir.is_dir():
        raise CurvesError(f"{run_dir}: no such run folder")
    candidates = [run_dir / "curves.csv"] + sorted(p for p in run_dir.glob("*.csv") if p.name != "curves.csv")
    candidates += sorted(run_dir.glob("*.jsonl"))
    for path in candidates:
        if path.is_file() and path.stat().st_size > 0:
            curves = _from_rows(_read_csv(path) if path.suffix == ".csv" else _read_jsonl(path), str(path), x)
            if curves is not None:
                return curves
    curves = _from_tensorboard(run_dir) if x in (None, "env_steps") else None
    if curves is None:
        raise CurvesError(f"{run_dir}: no learning curves (curves.csv, *.jsonl or TensorBoard events) found")
    return curves


def smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing running mean over ``window`` points (shorter at the start)."""
    y = np.asarray(y, dtype=np.float64)
    if window <= 1 or len(y) == 0:
        return y.copy()
    c = np.concatenate([[0.0], np.cumsum(y)])
    idx = np.arange(1, len(y) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


RUN_COLOURS = ("tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def plot_curves(curves: Curves | dict[str, Curves], path: str | os.PathLike, baselines: dict[str, dict] | None = None,
                window: int | None = None, title: str | None = None) -> Path:
    """Three panels like the paper's figure 3, written as a PNG.

    Args:
        curves: from :func:`load_curves`: one run (drawn as LEADER's training),
            or several as name -> curves, each drawn under its name (load them
            against one x, e.g. ``env_steps``).
        path: the PNG to write.
        baselines: planner -> :func:`leader.metrics.summarise` output, drawn as
            horizontal lines with their 2-SEM band (planners that do not learn).
            A cumulative reward depends on the episode's length: its level is
            drawn only where the summary's ``max_steps`` (if given) matches
            the training episodes' length; the per-step panels always.
        window: running-mean window in points (default: about a 25th of the run).
        title: the figure's title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from leader.evaluation.tables import label

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    runs = curves if isinstance(curves, dict) else {"LEADER": curves}
    if not runs:
        raise CurvesError("no learning curves to plot")
    x_names = {c.x_name for c in runs.values()}
    if len(x_names) > 1:
        raise CurvesError(f"the runs' curves are against different x columns ({', '.join(sorted(x_names))}): "
                          "load them against one (load_curves(..., x='env_steps'))")
    x_name = x_names.pop()
    lengths = {c.episode_steps for c in runs.values()}
    episode_steps = lengths.pop() if len(lengths) == 1 else None
    mixed_lengths = episode_steps is None and len(lengths) > 0
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), constrained_layout=True)
    colours = {"uniform": "tab:blue", "ttc": "tab:orange", "belief": "tab:green"}
    for ax, (metric, heading) in zip(axes, PANELS):
        ax.set_title(heading)
        ax.set_xlabel(X_LABELS.get(x_name, x_name))
        ax.grid(alpha=0.3)
        drawn = False
        for k, (name, run) in enumerate(runs.items()):
            if metric not in run.series:
                continue
            x, y = run.series[metric]
            w = window or max(1, int(math.ceil(len(y) / 25)))
            colour = RUN_COLOURS[k % len(RUN_COLOURS)]
            ax.plot(x, y, color=colour, alpha=0.18, lw=0.8)
            ax.plot(x, smooth(y, w), color=colour, lw=2.0, label=f"{name} training (mean of {w})")
            drawn = True
            if run.warmup_until is not None and len(runs) == 1:
                ax.axvspan(float(x.min()), run.warmup_until, color="0.85", alpha=0.5,
                           lw=0, label="warm-up (uniform q, critic only)")
        if not drawn:
            ax.text(0.5, 0.5, "not in the log", ha="center", va="center", transform=ax.transAxes)
        for planner, s in (baselines or {}).items():
            if metric not in s:
                continue
            if metric == "reward" and (mixed_lengths or (
                    s.get("max_steps") is not None and episode_steps is not None
                    and abs(float(s["max_steps"]) - episode_steps) > 0.5)):
                continue
            c = colours.get(planner, "0.4")
            m, e = s[metric], s.get(metric + "_2sem", float("nan"))
            ax.axhline(m, color=c, ls="--", lw=1.4, label=f"{label(planner)} (evaluation runs)")
            if math.isfinite(e):
                ax.axhspan(m - e, m + e, color=c, alpha=0.12, lw=0)
    handles = {}
    for ax in axes:
        for h, name in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(name, h)
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=min(len(handles), 5),
                   fontsize=9, frameon=False)
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
