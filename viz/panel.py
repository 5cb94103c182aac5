"""Text of the GUI panels: belief beside attention as bars, the episode's figures, the legend.

Plain HTML strings with inline styles (no scripts, nothing fetched), so the
panel works offline in every browser viser serves.
"""

from __future__ import annotations

import html

import numpy as np

from leader.driving import reward
from viz import palette
from viz.frame import Frame

ACTION_LABELS = {-1: "-", **dict(enumerate(reward.ACTION_NAMES))}


def _rgb(c) -> str:
    return f"rgb({int(c[0])},{int(c[1])},{int(c[2])})"


def _bar(value: float, colour: str) -> str:
    width = max(0.0, min(1.0, float(value))) * 100.0
    return (f'<div style="background:#e4e4e4;height:10px;width:100%;border-radius:2px">'
            f'<div style="background:{colour};height:10px;width:{width:.1f}%;border-radius:2px"></div></div>')


def belief_attention_html(frame: Frame | None, agent_id: int | None) -> str:
    """Bars of the highlighted agent's belief b and attention q per intention, coloured by q's rank."""
    if frame is None or agent_id is None:
        return "<p style='font-size:0.85em'>No agent highlighted.</p>"
    slot = frame.observed_slot(agent_id)
    if slot < 0:
        return f"<p style='font-size:0.85em'>Agent {agent_id} is not among the observed agents.</p>"
    valid = frame.path_valid[slot]
    if not frame.is_decision:
        return f"<p style='font-size:0.85em'>Agent {agent_id}: no decision yet.</p>"
    levels = palette.rank_levels(frame.q[slot], valid)
    rows = []
    for m in np.flatnonzero(valid):
        colour = _rgb(palette.RANK_COLOURS[levels[m]])
        b, q = frame.belief[slot, m], frame.q[slot, m]
        rows.append(
            f"<tr><td style='padding-right:4px'><span style='color:{colour}'>&#9632;</span>&nbsp;{m}</td>"
            f"<td style='width:42%'>{_bar(b, '#888')}</td><td style='font-size:0.8em'>{b:.2f}</td>"
            f"<td style='width:42%'>{_bar(q, colour)}</td><td style='font-size:0.8em'>{q:.2f}</td></tr>")
    return ("<div style='font-size:0.85em'>"
            f"<b>Agent {agent_id}</b> (slot {slot}): belief b (grey) and attention q (rank colour)"
            "<table style='width:100%;border-collapse:collapse'>"
            "<tr><th></th><th>b</th><th></th><th>q</th><th></th></tr>" + "".join(rows) + "</table>"
            + _behaviour_rows(frame, slot) + "</div>")


ATTENDED_MARGIN = 0.02
"""A behaviour's proposal above its belief by more than this is drawn in colour."""


def _behaviour_rows(frame: Frame, slot: int) -> str:
    """The agent's belief over its behaviour towards the ego beside the attention's proposal over it,
    for planners that attend over behaviours (else nothing)."""
    if not frame.has_behaviours:
        return ""
    from leader.driving.model import BEHAVIOURS

    rows = []
    for k, name in enumerate(BEHAVIOURS):
        b, q = frame.behaviour_belief[slot, k], frame.behaviour_q[slot, k]
        # Sampled clearly more often than believed (not by the proposal's small floor alone): the
        # planner attends to this behaviour.
        colour = _rgb(palette.MOST_ATTENDED) if q > b + ATTENDED_MARGIN else "#888"
        rows.append(
            f"<tr><td style='padding-right:4px'>{html.escape(name)}</td>"
            f"<td style='width:36%'>{_bar(b, '#888')}</td><td style='font-size:0.8em'>{b:.2f}</td>"
            f"<td style='width:36%'>{_bar(q, colour)}</td><td style='font-size:0.8em'>{q:.2f}</td></tr>")
    return ("<div style='margin-top:4px'>towards the ego: belief (grey) and proposal (coloured where it "
            "samples more often than believed)</div><table style='width:100%;border-collapse:collapse'>"
            + "".join(rows) + "</table>")


def legend_html() -> str:
    """The colour key of the scene."""
    ranks = " ".join(f"<span style='color:{_rgb(c)}'>&#9632;</span>{n}"
                     for c, n in zip(palette.RANK_COLOURS, palette.RANK_NAMES))
    kinds = " ".join(f"<span style='color:{_rgb(c)}'>&#9632;</span>{n}"
                     for c, n in zip(palette.KIND_COLOURS, palette.KIND_NAMES))
    return ("<div style='font-size:0.8em'>"
            f"Attention rank, low to high: {ranks}<br>"
            f"<span style='color:{_rgb(palette.HIGHLIGHT)}'>&#9632;</span>highlighted agent: all its intentions; "
            f"<span style='color:{_rgb(palette.MOST_ATTENDED)}'>&#9632;</span>others: most-attended one, dotted<br>"
            f"<span style='color:{_rgb(palette.EGO)}'>&#9632;</span>ego and its path; {kinds}<br>"
            f"<span style='color:{_rgb(palette.JUNCTION_CENTRELINE)}'>&#9632;</span>junction lanes</div>")


def figures(frames: list[Frame]) -> dict[str, np.ndarray]:
    """Running figures of an episode's decision frames.

    Returns:
        ``time`` [s] (3 decisions per second), ``reward`` (cumulative),
        ``collisions`` (cumulative), ``distance`` (travelled, cumulative [m]),
        ``speed`` [m/s] after each decision.
    """
    frames = [f for f in frames if f.is_decision]
    if not frames:
        empty = np.zeros(0)
        return dict(time=empty, reward=empty, collisions=empty, distance=empty, speed=empty)
    xy = np.stack([f.ego_xy for f in frames])
    step = np.concatenate([[0.0], np.hypot(*np.diff(xy, axis=0).T)])
    return dict(time=np.array([f.t for f in frames], dtype=np.float64) / 3.0,
                reward=np.cumsum([f.reward for f in frames]),
                collisions=np.cumsum([f.collisions for f in frames]).astype(np.float64),
                distance=np.cumsum(step), speed=np.array([f.speed_after for f in frames]))


def status_markdown(frame: Frame | None, figs: dict[str, np.ndarray], planner: str, notice: str = "") -> str:
    """The status block: planner, decision, speed and the episode's figures so far."""
    if frame is None:
        return "No episode."
    speed = float(frame.ego[3])
    lines = [f"**{html.escape(planner)}**, step {max(frame.t, 0)}",
             f"action **{ACTION_LABELS.get(frame.action, '?')}**, speed {speed:.1f} m/s, "
             f"V-hat {frame.value:.2f}, {frame.trials} trials in {1000 * frame.latency_s:.0f} ms"]
    if len(figs["time"]):
        lines.append(f"reward {figs['reward'][-1]:.2f}, collisions {int(figs['collisions'][-1])}, "
                     f"travelled {figs['distance'][-1]:.1f} m")
    if notice:
        lines.append(f"_{html.escape(notice)}_")
    return "  \n".join(lines)
