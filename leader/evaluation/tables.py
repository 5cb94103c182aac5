"""The paper's table (Table 1) from a run log: Markdown and CSV, mean +- two standard deviations of the mean.

Rows are planners; the columns are the paper's four (cumulative reward,
collision rate per 1000 steps, travelled distance, smoothness factor) with
the at-fault collision rate beside the collision rate (the collisions that
count against the ego, :func:`leader.metrics.at_fault`; the collision rate
counts them all), then mean speed, the share of episodes with any collision,
and what the fixed trial budget cost in wall time per decision (mean, and the
mean over episodes of each episode's 99th percentile). One table over all
maps, one per map.

Because every planner drives run ``k`` from the same seed on the same route,
LEADER's differences to a baseline are also given run by run (paired), which
removes the spread that routes and crowds share.

Run logs from before the at-fault count have no such field: a figure over
rows of which any lacks it is "n/a" (blank in the CSV), never a zero.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

import numpy as np

from leader import attention, metrics
from leader.metrics import summarise

PLANNER_LABELS = {p.name: p.label for p in attention.PLANNERS}
PLANNER_ORDER = attention.planner_names()
# (metric, column title, scale, higher is better); the paper's four first.
COLUMNS = (
    ("reward", "Cumulative reward", 1.0, True),
    ("collisions_per_1000_steps", "Collision rate, all [/1000 steps]", 1.0, False),
    ("at_fault_per_1000_steps", "At-fault collision rate [/1000 steps]", 1.0, False),
    ("distance_m", "Travelled distance [m]", 1.0, True),
    ("smoothness", "Smoothness factor", 1.0, True),
    ("mean_speed", "Mean speed [m/s]", 1.0, True),
    ("any_collision_share", "Episodes with a collision", 1.0, False),
    ("latency_mean_s", "Decision latency mean [ms]", 1000.0, None),
    ("latency_p99_s", "Decision latency p99 [ms]", 1000.0, None),
)
PAIRED = ("reward", "collisions_per_1000_steps", "at_fault_per_1000_steps", "distance_m", "smoothness",
          "mean_speed")
ALL = "all"
MISSING = "n/a"
"""A cell whose figure some of its runs lack (logs from before a metric was recorded)."""


def label(planner: str) -> str:
    return PLANNER_LABELS.get(planner, planner)


def planners_in(rows: list[dict]) -> list[str]:
    present = {r["planner"] for r in rows}
    return [p for p in PLANNER_ORDER if p in present] + sorted(present - set(PLANNER_ORDER))


def maps_in(rows: list[dict]) -> list[str]:
    seen: list[str] = []
    for r in rows:
        if r["map"] not in seen:
            seen.append(r["map"])
    return seen


def summaries(rows: list[dict]) -> dict[tuple[str, str], dict]:
    """``{(scope, planner): summarise(...)}`` for scope ``all`` and every map."""
    out = {}
    for scope in [ALL, *maps_in(rows)]:
        for planner in planners_in(rows):
            mine = [r for r in rows if r["planner"] == planner and scope in (ALL, r["map"])]
            if mine:
                out[scope, planner] = summarise(mine)
    return out


def fmt(mean: float | None, err: float | None, scale: float = 1.0) -> str:
    """``mean +- err`` with the error to two significant digits and the mean to the same place;
    :data:`MISSING` for a figure that is not there (None)."""
    if mean is None:
        return MISSING
    mean, err = mean * scale, (float("nan") if err is None else err * scale)
    if not math.isfinite(err) or err <= 1e-9 * max(1.0, abs(mean)):  # no spread, or only rounding's
        return f"{mean:.3g}"
    decimals = max(0, 1 - int(math.floor(math.log10(abs(err)))))
    return f"{mean:.{decimals}f} ± {err:.{decimals}f}"


def _table(stats: dict[tuple[str, str], dict], scopes: list[str], planners: list[str], with_map: bool) -> str:
    head = (["Map"] if with_map else []) + ["Planner", "Runs"] + [c[1] for c in COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for scope in scopes:
        for planner in planners:
            s = stats.get((scope, planner))
            if s is None:
                continue
            cells = ([scope] if with_map else []) + [label(planner), str(s["episodes"])]
            cells += [fmt(s[m], s[m + "_2sem"], scale) for m, _, scale, _ in COLUMNS]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def paired(rows: list[dict], a: str, b: str, scope: str = ALL) -> dict:
    """Planner ``a`` minus planner ``b`` on the runs both drove (same map, route, run index).

    Returns:
        ``{"pairs": n, METRIC: mean difference, METRIC + "_2sem": two SEM}``; both None for a metric
        that some of the pairs lack (:data:`leader.metrics.OPTIONAL_NAMES`).
    """
    def keyed(p):
        return {(r["map"], r["route"], int(r["run"])): r for r in rows
                if r["planner"] == p and scope in (ALL, r["map"])}

    ra, rb = keyed(a), keyed(b)
    both = sorted(set(ra) & set(rb))
    out: dict = {"pairs": len(both)}
    for m in PAIRED:
        if not all(metrics.has_all([ra[k], rb[k]], m) for k in both):
            out[m] = out[m + "_2sem"] = None
            continue
        d = np.array([ra[k][m] - rb[k][m] for k in both], dtype=np.float64)
        out[m] = float(d.mean()) if len(d) else float("nan")
        out[m + "_2sem"] = float(2 * d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else float("nan")
    return out


def apart(s_a: dict, s_b: dict, metric: str) -> int:
    """+1 if ``a``'s interval lies wholly above ``b``'s, -1 if wholly below, 0 if they overlap."""
    lo_a, hi_a = s_a[metric] - s_a[metric + "_2sem"], s_a[metric] + s_a[metric + "_2sem"]
    lo_b, hi_b = s_b[metric] - s_b[metric + "_2sem"], s_b[metric] + s_b[metric + "_2sem"]
    return 1 if lo_a > hi_b else -1 if hi_a < lo_b else 0


def headline(stats: dict, learned: str = "leader", baselines=("uniform", "ttc"), scope: str = ALL) -> list[str]:
    """The paper's claim checked on the overall table: one plain sentence per baseline, and a verdict."""
    if (scope, learned) not in stats:
        return [f"No {label(learned)} runs in this table."]
    lines, met = [], True
    s_l = stats[scope, learned]
    for b in baselines:
        if (scope, b) not in stats:
            continue
        s_b = stats[scope, b]
        reward = apart(s_l, s_b, "reward")
        col = apart(s_l, s_b, "collisions_per_1000_steps")
        dist = apart(s_l, s_b, "distance_m")
        smooth = apart(s_l, s_b, "smoothness")
        ok = reward == 1 and col == -1 and dist >= 0 and smooth >= 0
        met &= ok
        word = {1: "higher, intervals apart", -1: "lower, intervals apart", 0: "intervals overlap"}
        lines.append(
            f"{label(learned)} vs {label(b)}: reward {s_l['reward']:.3g} vs {s_b['reward']:.3g} ({word[reward]}); "
            f"collision rate {s_l['collisions_per_1000_steps']:.3g} vs {s_b['collisions_per_1000_steps']:.3g} "
            f"({word[col]}); distance {s_l['distance_m']:.4g} vs {s_b['distance_m']:.4g} m ({word[dist]}); "
            f"smoothness {s_l['smoothness']:.3g} vs {s_b['smoothness']:.3g} ({word[smooth]}).")
    lines.append("Headline claim met (lower collision rate and higher reward than every baseline with the "
                 "two-SEM intervals apart, distance and smoothness not worse): " + ("yes." if met else "no."))
    return lines


def headroom(stats: dict, low: str = "uniform", ceiling: str = "oracle", scope: str = ALL) -> list[str]:
    """How much of the collision gap from ``low`` (DESPOT-Uniform) to the true-intention ceiling each planner takes.

    The share is ``(c_low - c) / (c_low - c_ceiling)`` on the collision rate, paired with nothing (the
    planners drive the same runs, so the means compare like for like); 1 is the ceiling, 0 is no better
    than ``low``, negative is worse.
    """
    if (scope, low) not in stats or (scope, ceiling) not in stats:
        return []
    metric = "collisions_per_1000_steps"
    c_low, c_top = stats[scope, low][metric], stats[scope, ceiling][metric]
    gap = c_low - c_top
    lines = [f"{label(ceiling)} knows every observed agent's true intention; it is evaluated, never "
             f"trained with, and no other planner can read the truth. Collision gap from {label(low)} to it: "
             f"{c_low:.3g} - {c_top:.3g} = {gap:.3g} per 1000 steps."]
    if gap <= 0:
        return lines + ["The ceiling is not safer than the low end here: no headroom to share."]
    shares = [f"{label(p)} {(c_low - stats[scope, p][metric]) / gap:.0%}" for s, p in stats
              if s == scope and p not in (low, ceiling)]
    if shares:
        lines.append("Share of that gap each planner takes: " + ", ".join(shares) + ".")
    return lines


def markdown(rows: list[dict], title: str = "Results") -> str:
    """The tables of a run log as Markdown: all maps, per map, and LEADER's paired differences."""
    if not rows:
        return f"## {title}\n\nNo runs.\n"
    stats = summaries(rows)
    planners = planners_in(rows)
    maps = maps_in(rows)
    steps = sorted({int(r["max_steps"]) for r in rows if "max_steps" in r})
    trials = sorted({int(r["trials"]) for r in rows if "trials" in r})
    out = [f"## {title}", ""]
    out.append(f"Runs per planner over {len(maps)} map(s) ({', '.join(maps)}); episodes of at most "
               f"{'/'.join(map(str, steps))} decisions, {'/'.join(map(str, trials))} IS-DESPOT trials per "
               "decision for every planner. Mean ± two standard deviations of the mean (2 SEM). The "
               "collision rate counts every collision, the at-fault rate those that count against the ego "
               "(all but those where it stood and was struck, or an agent closed on its rear or side).")
    driven = route_note(rows, [stats[ALL, p]["distance_m"] for p in planners])
    if driven:
        out += ["", driven]
    old = sum(1 for r in rows if r.get("at_fault_collisions") is None)
    if old:
        out.append("")
        out.append(f"{old} of the {len(rows)} runs were logged before at-fault collisions were counted: "
                   f"at-fault figures over any of them are {MISSING}.")
    counts = {p: stats[ALL, p]["episodes"] for p in planners}
    if len(set(counts.values())) > 1:
        out.append("")
        out.append("Unequal run counts (a partial protocol): " + ", ".join(f"{label(p)} {n}" for p, n in
                                                                           counts.items()) + ".")
    for planner in sorted({r["planner"] for r in rows if r.get("checkpoint_sha256")}):
        digests = sorted({r["checkpoint_sha256"] for r in rows
                          if r["planner"] == planner and r.get("checkpoint_sha256")})
        out.append("")
        out.append(f"{label(planner)} checkpoint (SHA-256, first 16 hex digits): "
                   + ", ".join(f"`{d}`" for d in digests)
                   + (" -- more than one: these runs mix checkpoints." if len(digests) > 1 else "."))
    out += ["", "### All maps", "", _table(stats, [ALL], planners, with_map=False), ""]
    if "oracle" in planners:
        out += headroom(stats) + [""]
    out += ["### Per map", "", _table(stats, maps, planners, with_map=True), ""]
    out += behaviour_pairs(rows, planners)
    out += uniform_pairs(rows, planners)
    if "leader" in planners:
        others = [p for p in planners if p != "leader"]
        if others:
            out += ["### LEADER minus each baseline, run by run (same seed, route and run index)", ""]
            head = ["Baseline", "Pairs"] + [t for m, t, _, _ in COLUMNS if m in PAIRED]
            out += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            for b in others:
                d = paired(rows, "leader", b)
                cells = [label(b), str(d["pairs"])] + [fmt(d[m], d[m + "_2sem"]) for m in PAIRED]
                out.append("| " + " | ".join(cells) + " |")
            out.append("")
            # The paper's claim is LEADER against DESPOT-Uniform and DESPOT-TTC: against any other
            # planner (a ceiling, a variant) the sentence would claim what the paper never did.
            baselines = [b for b in ("uniform", "ttc") if b in others]
            if baselines:
                out += headline(stats, baselines=baselines)
                out.append("")
    return "\n".join(out)


def route_lengths(rows: list[dict]) -> dict[tuple[str, str], float] | None:
    """The length [m] of each (map, route) the rows drive: the run log's ``route_length_m``, or, for logs
    from before it was logged, the project scene of the map's name; None where any route is unknown."""
    from sim2d.errors import MapError
    from sim2d.scene import project_scene

    lengths, scenes = {}, {}
    for r in rows:
        key = (str(r["map"]), str(r["route"]))
        if key in lengths:
            continue
        if r.get("route_length_m") is not None:
            lengths[key] = float(r["route_length_m"])
            continue
        try:
            if key[0] not in scenes:
                scenes[key[0]] = project_scene(key[0])
            scene = scenes[key[0]]
            lengths[key] = float(scene.route_path(scene.route(key[1])).length)
        except (MapError, KeyError, ValueError):
            return None
    return lengths


def route_note(rows: list[dict], distances: list[float]) -> str:
    """The sentence that puts an episode's travelled distance beside the routes' lengths: an episode of
    at most N decisions drives only the first part of a long route. Empty where a route's length is unknown.

    Args:
        rows: the run log's rows.
        distances: each planner's mean travelled distance [m] over the table.
    """
    lengths = route_lengths(rows)
    if not lengths or not distances:
        return ""

    def span(lo: float, hi: float) -> str:
        return f"{lo:,.0f} m" if round(lo) == round(hi) else f"{lo:,.0f}-{hi:,.0f} m"

    return (f"Routes of {span(min(lengths.values()), max(lengths.values()))}, of which an episode drives about "
            f"its first {span(min(distances), max(distances))} (the travelled distance column, each "
            "planner's mean).")


def behaviour_pairs(rows: list[dict], planners: list[str]) -> list[str]:
    """Markdown lines: each planner with behaviour hypotheses minus the planner it extends
    (``PlannerSpec.base``), run by run; none where the table holds no such pair."""
    known = {p.name for p in attention.PLANNERS}
    pairs = [(p, attention.planner(p).base) for p in planners if p in known and attention.planner(p).base in planners]
    if not pairs:
        return []
    head = ["Planner", "minus", "Pairs"] + [t for m, t, _, _ in COLUMNS if m in PAIRED]
    out = ["### Each planner minus the one it extends (behaviour hypotheses), run by run (same seed, route and run index)", "",
           "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for a, b in pairs:
        d = paired(rows, a, b)
        out.append("| " + " | ".join([label(a), label(b), str(d["pairs"])]
                                     + [fmt(d[m], d[m + "_2sem"]) for m in PAIRED]) + " |")
    return out + [""]


CEILINGS = ("oracle_yield", "oracle")
"""The ceilings, the one that knows most first: the contested set's rule is read off the first present."""
KEEP_SHARE = 0.5
"""The contested set is worth keeping where its ceiling removes at least this share of DESPOT-Uniform's
at-fault collisions, with the paired interval clear of zero."""


def uniform_pairs(rows: list[dict], planners: list[str], low: str = "uniform") -> list[str]:
    """Markdown lines: every other planner minus DESPOT-Uniform, run by run, and how much of Uniform's
    at-fault collision rate the ceiling removes (:func:`ceiling_verdict`); none without Uniform."""
    others = [p for p in planners if p != low and p != "leader"]
    if low not in planners or not others:
        return []
    head = ["Planner", "Pairs"] + [t for m, t, _, _ in COLUMNS if m in PAIRED]
    out = [f"### Each planner minus {label(low)}, run by run (same seed, route and run index)", "",
           "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for a in others:
        d = paired(rows, a, low)
        out.append("| " + " | ".join([label(a), str(d["pairs"])] + [fmt(d[m], d[m + "_2sem"]) for m in PAIRED])
                   + " |")
    verdict = ceiling_verdict(rows, low)
    return out + [""] + ([verdict, ""] if verdict else [])


def ceiling_gap(rows: list[dict], low: str = "uniform") -> dict | None:
    """The ceiling against ``low`` on the at-fault collision rate, run by run: ``ceiling`` (the first of
    :data:`CEILINGS` present), ``low_rate`` (``low``'s mean), ``diff`` (:func:`paired`), ``share`` of
    ``low``'s rate removed (None where ``low`` has none) and ``kept`` (the contested set's rule: at least
    :data:`KEEP_SHARE` with the paired interval below zero); None where the rows lack the two planners or
    the at-fault figures."""
    present = {r["planner"] for r in rows}
    ceiling = next((c for c in CEILINGS if c in present), None)
    if ceiling is None or low not in present:
        return None
    metric = "at_fault_per_1000_steps"
    d = paired(rows, ceiling, low)
    base = [r.get(metric) for r in rows if r["planner"] == low]
    if d[metric] is None or any(v is None for v in base) or not base:
        return None
    c_low = float(np.mean(base))
    share = -d[metric] / c_low if c_low > 0 else None
    kept = share is not None and share >= KEEP_SHARE and d[metric] + d[metric + "_2sem"] < 0
    return dict(ceiling=ceiling, low_rate=c_low, diff=d, share=share, kept=kept)


def ceiling_verdict(rows: list[dict], low: str = "uniform") -> str | None:
    """One sentence: the share of ``low``'s at-fault collision rate that the ceiling removes, its paired
    interval, and whether that meets the contested set's rule (:func:`ceiling_gap`); None where the table
    lacks the two planners or the at-fault figures."""
    gap = ceiling_gap(rows, low)
    if gap is None:
        return None
    ceiling, c_low, d, metric = gap["ceiling"], gap["low_rate"], gap["diff"], "at_fault_per_1000_steps"
    if gap["share"] is None:
        return f"{label(low)} has no at-fault collisions here: {label(ceiling)} has nothing to remove."
    lo, hi = d[metric] - d[metric + "_2sem"], d[metric] + d[metric + "_2sem"]
    return (f"{label(ceiling)} minus {label(low)} at-fault: {fmt(d[metric], d[metric + '_2sem'])} per 1000 steps "
            f"over {d['pairs']} pairs (interval {lo:.3g} to {hi:.3g}), {gap['share']:.0%} of {label(low)}'s "
            f"{c_low:.3g}. Ceiling removes at least {KEEP_SHARE:.0%} with the paired interval below zero: "
            + ("yes." if gap["kept"] else "no."))


def csv_text(rows: list[dict]) -> str:
    """One CSV row per (scope, planner): runs, each metric's mean and 2 SEM, the pooled collision rates
    (all and at fault); a figure that some of the runs lack is blank."""
    stats = summaries(rows)
    names = [m for m, *_ in COLUMNS]
    pooled = ["collisions_per_1000_steps_pooled", "at_fault_per_1000_steps_pooled"]
    head = ["scope", "planner", "runs"] + [x for m in names for x in (m, m + "_2sem")] + pooled
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    for (scope, planner), s in stats.items():
        figures = [x for m in names for x in (m, m + "_2sem")] + pooled
        w.writerow([scope, planner, s["episodes"]] + ["" if s[x] is None else f"{s[x]:.6g}" for x in figures])
    return buf.getvalue()


def write_tables(rows: list[dict], out: str | os.PathLike, title: str = "Results") -> str:
    """``OUT/table.md`` and ``OUT/table.csv``; returns the Markdown."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md = markdown(rows, title)
    (out / "table.md").write_text(md + "\n" if not md.endswith("\n") else md)
    (out / "table.csv").write_text(csv_text(rows) if rows else "")
    return md
