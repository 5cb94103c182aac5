"""The results page (``docs/results.md``), written from the kept run logs by one command.

    leader eval --results-page                       # results/<set>/ -> docs/results.md
    leader eval --results-page --results-dir DIR --page PAGE
    make results

Each kept set is a folder ``results/<set>/``, ``<set>`` one of :data:`SETS`
(main, contested, stress, summit, rl; the page lists them in that order),
holding:

- ``runs.jsonl``: the protocol's run log as ``leader eval`` writes it
  (:class:`leader.evaluation.protocol.RunLog`), every row of one set: the
  protocol's set name that the folder expects (:attr:`SetSpec.protocol_set`:
  ``main`` for the main and rl folders, else the folder's own name);
- ``config.json``: the protocol's settings as ``leader eval`` wrote them beside it;
- ``about.toml``: what the page says about the set, exactly these six fields::

      title = "Held-out routes of the project maps"   # the set's heading on the page, one line
      command = "leader eval --planners uniform,ttc --runs 400 --out results/main"
                                                      # the exact command that wrote the log
      commit = "8947dc7"                              # the git commit it ran on: 7 to 40 hex digits
      date = 2026-12-18                               # the day it ran: a TOML date or "YYYY-MM-DD"
      split = "test"                                  # test (held-out routes) or train; as in config.json
      note = "One to three sentences for the reader."  # at most 600 characters

(``table.md`` and ``table.csv``, which ``leader eval`` writes, may stay beside
them; the page does not read them.)

The contested set's search over crowd settings, on the training routes, is
kept beside it in ``results/contested-search/<candidate>/``, each candidate a
folder of the same three files (rows of the ``contested`` set, split
``train``). The page gives them one table after the contested set: each
candidate's crowd settings (from its config.json), DESPOT-Uniform's and the
ceiling's at-fault rates, their paired difference and whether it meets the
set's rule (:func:`leader.evaluation.tables.ceiling_verdict`); and, for
candidates with q = b with behaviours at more than one K (config.json's
``scenarios``), how much of the gap is sampling. A set whose folder is absent gets one line
saying that it has not been run on today's code yet, and the command that
would make it.

The objective's alignment check, ``results/alignment/`` (``alignment.npz`` of
``leader eval --diagnose alignment`` beside the compared attentions' closed-loop
``runs.jsonl``, ``config.json`` and ``about.toml``, rows of the ``contested``
set), follows the search: each attention's V-hat at the same decisions, paired
with q = b's, beside its closed-loop collisions, and the verdict of
:func:`leader.evaluation.alignment.summary`.

The page opens with a verdict computed from the logs: the planner with the
lowest at-fault collision rate on the contested set, the one built to tell
planners apart (or, without one, on the main set, else the first set
present), the ceilings aside, and whether the paper's headline
holds there (:func:`leader.evaluation.tables.headline`, where LEADER has
rows). Each set's tables are :func:`leader.evaluation.tables.markdown` of its
log. The same logs give the same bytes: the page holds no date or commit but
those of the about.toml files.

Bad input raises :class:`ResultsPageError`, naming the file and the reason.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from leader import attention, metrics
from leader.driving.planner import LEADER_PLANNER
from leader.evaluation import protocol, tables

ABOUT_FILE = "about.toml"
FINDINGS = "findings.md"
"""The page of what was tried before, linked from the top (relative to the page's folder)."""
NOTE_MAX_CHARS = 600
RESULTS_DIR = "results"
PAGE = "docs/results.md"
ROW_FIELDS = ("set", "planner", "map", "route", "run")
"""Fields every run-log row must hold besides its metrics (:data:`leader.metrics.METRIC_NAMES`; the
optional ones, :data:`leader.metrics.OPTIONAL_NAMES`, may be absent or null)."""


class ResultsPageError(ValueError):
    """A kept log that the page cannot be written from; the message names the file and the reason."""


@dataclass(frozen=True)
class SetSpec:
    """One set of the page.

    Attributes:
        name: its folder under the results folder, ``results/<name>/``.
        protocol_set: the set name its log's rows carry (``leader eval`` writes ``main`` for a
            run without ``--stress``, ``--contested`` or ``--summit``, whatever its folder).
        title: its heading while it has not been run (a run's heading is its about.toml title).
        command: the command that makes its log, for the line of a set not run yet.
    """

    name: str
    protocol_set: str
    title: str
    command: str


SETS: tuple[SetSpec, ...] = (
    SetSpec("main", "main", "Held-out routes of the project maps",
            "leader eval --planners uniform,ttc,belief_beh,leader,oracle --runs 400 --out results/main"),
    SetSpec("contested", "contested", "Contested set (held-out routes)",
            "leader eval --contested --planners uniform,ttc,belief_beh,leader,oracle_yield --runs 200 --out results"),
    SetSpec("stress", "stress", "Rare-event stress set (held-out routes)",
            "leader eval --stress --planners uniform,ttc,belief_beh,leader,oracle_yield --runs 200 --out results"),
    SetSpec("summit", "summit", "Generalisation: the real OpenStreetMap maps",
            "leader eval --summit --planners uniform,ttc,belief_beh,leader,oracle --runs 100 --out results"),
    SetSpec("rl", "main", "RL baselines (held-out routes)",
            "leader eval --planners uniform,esac,smbpo --runs 400 --out results/rl"),
)
"""The page's sets, in page order."""

SPLITS = {"test": "held-out routes", "train": "training routes"}
FIELDS = ("title", "command", "commit", "date", "split", "note")
"""The fields of about.toml, each required."""


@dataclass(frozen=True)
class About:
    """A set's ``about.toml`` (the fields are documented at the top of this module)."""

    title: str
    command: str
    commit: str
    date: str
    split: str
    note: str

    @classmethod
    def read(cls, path: Path) -> "About":
        """Parse and check ``path``.

        Raises:
            ResultsPageError: the file is missing or not TOML, a field is missing, unknown, or of the
                wrong form.
        """
        if not path.is_file():
            raise ResultsPageError(f"{path}: missing; every set folder needs one, with the fields "
                                   f"{', '.join(FIELDS)} (leader/evaluation/results_page.py says what each holds)")
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ResultsPageError(f"{path}: not a TOML file ({exc})") from None
        missing = [f for f in FIELDS if f not in data]
        if missing:
            raise ResultsPageError(f"{path}: missing field{'s' if len(missing) > 1 else ''} {', '.join(missing)}")
        unknown = sorted(set(data) - set(FIELDS))
        if unknown:
            raise ResultsPageError(f"{path}: unknown field{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} "
                                   f"(the fields are {', '.join(FIELDS)})")
        date = data["date"]
        if isinstance(date, datetime.date) and not isinstance(date, datetime.datetime):
            data["date"] = date.isoformat()
        for f in FIELDS:
            if not isinstance(data[f], str) or not data[f].strip():
                raise ResultsPageError(f"{path}: {f} must be a non-empty string"
                                       + (" or a TOML date" if f == "date" else ""))
        about = cls(**{f: data[f].strip() for f in FIELDS})
        if "\n" in about.title:
            raise ResultsPageError(f"{path}: title must be one line")
        if not re.fullmatch(r"[0-9a-f]{7,40}", about.commit):
            raise ResultsPageError(f"{path}: commit must be 7 to 40 lower-case hex digits, not {about.commit!r}")
        try:
            if not re.fullmatch(r"\d{4}-\d{2}-\d{2}", about.date):
                raise ValueError
            datetime.date.fromisoformat(about.date)
        except ValueError:
            raise ResultsPageError(f"{path}: date must be a day, YYYY-MM-DD, not {about.date!r}") from None
        if about.split not in SPLITS:
            raise ResultsPageError(f"{path}: split must be one of {', '.join(SPLITS)}, not {about.split!r}")
        if len(about.note) > NOTE_MAX_CHARS:
            raise ResultsPageError(f"{path}: note has {len(about.note)} characters; one to three sentences, "
                                   f"at most {NOTE_MAX_CHARS}")
        return about



@dataclass(frozen=True)
class KeptSet:
    """A set read from its folder: its spec, its about.toml and its log's rows (in log order)."""

    spec: SetSpec
    folder: Path
    about: About
    rows: tuple[dict, ...]


def read_log(path: Path) -> list[dict]:
    """Every row of a kept run log, in file order, strictly: unlike :meth:`protocol.RunLog.read`,
    which skips what it cannot read (a kill in mid-write), a kept log must be whole.

    Raises:
        ResultsPageError: the file is missing or empty; a line is not a JSON object, lacks a field
            (:data:`ROW_FIELDS`, the metrics) or holds one of the wrong type; a run is logged twice;
            the rows are of more than one set.
    """
    if not path.is_file():
        raise ResultsPageError(f"{path}: missing; a set folder holds its run log (leader eval --out writes it)")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ResultsPageError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    needed = [m for m in metrics.METRIC_NAMES if m not in metrics.OPTIONAL_NAMES]
    rows, seen = [], {}
    for i, line in enumerate(text.split("\n"), 1):
        if not line.strip():
            continue
        where = f"{path}:{i}"
        try:
            row = json.loads(line)
        except ValueError as exc:
            raise ResultsPageError(f"{where}: not a JSON line ({exc})") from None
        if not isinstance(row, dict):
            raise ResultsPageError(f"{where}: not a run record (a JSON object), but {type(row).__name__}")
        missing = [f for f in (*ROW_FIELDS, *needed) if f not in row]
        if missing:
            raise ResultsPageError(f"{where}: not a run record, it lacks {', '.join(missing)}")
        for f in ("set", "planner", "map", "route"):
            if not isinstance(row[f], str):
                raise ResultsPageError(f"{where}: {f} must be a string, not {row[f]!r}")
        if not _is_int(row["run"]):
            raise ResultsPageError(f"{where}: run must be an integer, not {row['run']!r}")
        for m in metrics.METRIC_NAMES:
            value = row.get(m)
            if value is None and m in metrics.OPTIONAL_NAMES:
                continue
            if not _is_number(value):
                raise ResultsPageError(f"{where}: {m} must be a finite number, not {value!r}")
        key = protocol.row_key(row)
        if key in seen:
            raise ResultsPageError(f"{where}: run {key} is logged twice (first on line {seen[key]})")
        seen[key] = i
        rows.append(row)
    if not rows:
        raise ResultsPageError(f"{path}: holds no runs")
    sets = sorted({r["set"] for r in rows})
    if len(sets) > 1:
        counts = ", ".join(f"{s} ({sum(r['set'] == s for r in rows)} rows)" for s in sets)
        raise ResultsPageError(f"{path}: rows of more than one set ({counts}); a kept log holds one set")
    return rows


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def read_set(spec: SetSpec, folder: Path) -> KeptSet:
    """A set's folder, checked: its log, its ``config.json`` and its ``about.toml`` agree.

    Raises:
        ResultsPageError: any of the three is missing or malformed, the log's set is not the one the
            folder holds, or about.toml's split is not config.json's.
    """
    if not folder.is_dir():
        raise ResultsPageError(f"{folder}: not a folder (a set is results/<set>/ with runs.jsonl, config.json "
                               f"and {ABOUT_FILE})")
    rows = read_log(folder / protocol.RUNS_FILE)
    log_set = rows[0]["set"]
    if log_set != spec.protocol_set:
        raise ResultsPageError(f"{folder / protocol.RUNS_FILE}: its rows are of the {log_set!r} set, but "
                               f"{folder.name}/ holds the {spec.protocol_set!r} set ({spec.command})")
    config_path = folder / protocol.CONFIG_FILE
    if not config_path.is_file():
        raise ResultsPageError(f"{config_path}: missing; leader eval writes it beside runs.jsonl")
    try:
        config = json.loads(config_path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise ResultsPageError(f"{config_path}: not a JSON file ({exc})") from None
    if not isinstance(config, dict) or "split" not in config:
        raise ResultsPageError(f"{config_path}: not the protocol's settings (no split)")
    if config.get("set", log_set) != log_set:
        raise ResultsPageError(f"{config_path}: set {config['set']!r}, but runs.jsonl's rows are of {log_set!r}")
    about = About.read(folder / ABOUT_FILE)
    if about.split != config["split"]:
        raise ResultsPageError(f"{folder / ABOUT_FILE}: split {about.split!r}, but {config_path.name} says "
                               f"{config['split']!r}")
    return KeptSet(spec, folder, about, tuple(rows))


def read_sets(results_dir: str | os.PathLike) -> list[KeptSet | SetSpec]:
    """Every set of :data:`SETS` in page order: a :class:`KeptSet` where its folder exists, else its
    :class:`SetSpec` (not run yet). Folders of other names are scratch and not read."""
    results_dir = Path(results_dir)
    return [read_set(spec, results_dir / spec.name) if (results_dir / spec.name).exists() else spec
            for spec in SETS]


SEARCH = "contested-search"
"""The folder under the results folder that holds the contested set's search, one candidate per sub-folder."""
SEARCH_SPEC = SetSpec(SEARCH, "contested", "The contested set's search (training routes)",
                      "leader eval --contested --split train --stress-crowd SETTINGS --planners uniform,oracle_yield "
                      "--runs 100 --steps 80 --seed-base 50000 --out results/contested-search/NAME")


def read_search(results_dir: str | os.PathLike) -> list[tuple[KeptSet, dict]]:
    """The contested search's candidates, by folder name, each with its config.json (empty: none kept).

    Raises:
        ResultsPageError: a candidate folder that cannot be read, or one not on the training routes.
    """
    root = Path(results_dir) / SEARCH
    if not root.exists():
        return []
    out = []
    for folder in sorted(f for f in root.iterdir() if f.is_dir()):
        spec = SetSpec(f"{SEARCH}/{folder.name}", SEARCH_SPEC.protocol_set, folder.name, SEARCH_SPEC.command)
        kept = read_set(spec, folder)
        if kept.about.split != "train":
            raise ResultsPageError(f"{folder / ABOUT_FILE}: split {kept.about.split!r}; the contested set's "
                                   "settings are chosen on the training routes (split = \"train\")")
        out.append((kept, json.loads((folder / protocol.CONFIG_FILE).read_text(encoding="utf-8"))))
    return out


# ---------------------------------------------------------------------- the page
def _drivers(stats: dict, planners: list[str]) -> list[str]:
    """The planners that could drive a car: the ceilings (evaluation only) aside."""
    specs = {p.name: p for p in attention.PLANNERS}
    return [p for p in planners if not (p in specs and specs[p].evaluation_only) and (tables.ALL, p) in stats]


VERDICT_SETS = ("contested", "main")
"""The sets the verdict is read off, the first present: the contested set was chosen (on the training
routes) so that knowing the hidden state is worth something there; on the default crowd of the main set
collisions are rare for every planner."""


def verdict(kept: list[KeptSet]) -> list[str]:
    """The page's two verdict lines: the safest planner by at-fault collisions, and the paper's headline.

    Read off the contested set (:data:`VERDICT_SETS`), else the main set, else the first set present.
    """
    if not kept:
        return ["**Best planner:** none named yet: no set has been run on today's code.",
                "**The paper's headline:** not tested: LEADER has not been evaluated on today's code."]
    first = next((k for name in VERDICT_SETS for k in kept if k.spec.name == name), kept[0])
    rows = list(first.rows)
    stats = tables.summaries(rows)
    planners = tables.planners_in(rows)
    where = f"{first.spec.name} set, `results/{first.spec.name}/`"
    metric = "at_fault_per_1000_steps"
    drivers = [p for p in _drivers(stats, planners) if stats[tables.ALL, p][metric] is not None]
    if not drivers:
        best = (f"**Best planner** ({where}): none named: its log has no at-fault collision figures for any "
                "planner but the ceilings.")
    else:
        ranked = sorted(drivers, key=lambda p: (stats[tables.ALL, p][metric], planners.index(p)))
        top, s_top = ranked[0], stats[tables.ALL, ranked[0]]
        best = (f"**Best planner** ({where}): {tables.label(top)}, the lowest at-fault collision rate (the "
                f"ceilings aside), {tables.fmt(s_top[metric], s_top[metric + '_2sem'])} per 1000 steps over "
                f"{s_top['episodes']} runs")
        if len(ranked) > 1:
            nxt = ranked[1]
            s_nxt = stats[tables.ALL, nxt]
            figure = tables.fmt(s_nxt[metric], s_nxt[metric + "_2sem"])
            overlapping = [p for p in ranked[1:] if not _below(s_top, stats[tables.ALL, p], metric)]
            if not overlapping:
                best += f"; its interval lies below every other planner's (next: {tables.label(nxt)}, {figure})."
            else:
                near = overlapping[0]
                s_near = stats[tables.ALL, near]
                n = len(overlapping) - 1
                more = "" if n == 0 else " and one more planner's" if n == 1 else f" and {n} more planners'"
                best += (f"; its interval overlaps {tables.label(near)}'s "
                         f"({tables.fmt(s_near[metric], s_near[metric + '_2sem'])}){more}.")
        else:
            best += ", the only planner there but the ceilings."
    if "leader" not in planners:
        headline = f"**The paper's headline** ({where}): not tested: LEADER has not been evaluated on today's code."
    else:
        baselines = [b for b in ("uniform", "ttc") if b in planners]
        if not baselines:
            headline = (f"**The paper's headline** ({where}): not tested: neither DESPOT-Uniform nor DESPOT-TTC "
                        "has runs there.")
        else:
            headline = f"**The paper's headline** ({where}): " + tables.headline(stats, baselines=baselines)[-1]
    return [best, headline]


def _below(s_a: dict, s_b: dict, metric: str) -> bool:
    """Whether ``a``'s two-SEM interval lies wholly below ``b``'s (no interval: not apart)."""
    errs = (s_a[metric + "_2sem"], s_b[metric + "_2sem"])
    if any(e is None or not math.isfinite(e) for e in errs):
        return False
    return tables.apart(s_a, s_b, metric) == -1


ALIGNMENT = "alignment"
"""The folder of the objective's alignment check: its V-hats (``alignment.npz``, from ``leader eval
--diagnose alignment``) and the compared attentions' closed-loop runs (``runs.jsonl``, with its
``config.json`` and ``about.toml``)."""
ALIGNMENT_SPEC = SetSpec(ALIGNMENT, "contested", "Does the paper's objective follow safety? (contested set, training routes)",
                         "leader eval --diagnose alignment --contested --split train --runs 20 --every 4 "
                         "--loop results/alignment/runs.jsonl --out results/alignment")


def read_alignment(results_dir: str | os.PathLike) -> tuple[KeptSet, dict] | None:
    """The alignment check's closed-loop log and its V-hats (None: not kept).

    Raises:
        ResultsPageError: the folder cannot be read, or its V-hats are missing or malformed.
    """
    import numpy as np

    folder = Path(results_dir) / ALIGNMENT
    if not folder.exists():
        return None
    kept = read_set(ALIGNMENT_SPEC, folder)
    path = folder / "alignment.npz"
    if not path.is_file():
        raise ResultsPageError(f"{path}: missing; leader eval --diagnose alignment writes it")
    try:
        with np.load(path) as data:
            vhat, names = np.array(data["vhat"]), [str(n) for n in data["attentions"]]
    except (OSError, KeyError, ValueError) as exc:
        raise ResultsPageError(f"{path}: not the alignment check's values ({exc})") from None
    if vhat.ndim != 3 or vhat.shape[1] != len(names):
        raise ResultsPageError(f"{path}: vhat of shape {vhat.shape} does not fit {len(names)} attentions")
    values = dict(vhat=vhat, attentions=names)
    forks = folder / "rollouts.npz"  # the closed-loop signal at the same decisions, where it was measured
    if forks.is_file():
        try:
            with np.load(forks) as data:
                scores, fork_names = np.array(data["scores"]), [str(n) for n in data["attentions"]]
        except (OSError, KeyError, ValueError) as exc:
            raise ResultsPageError(f"{forks}: not the closed-loop signal's scores ({exc})") from None
        if scores.ndim != 3 or scores.shape[1] != len(fork_names) or scores.shape[2] != 4:
            raise ResultsPageError(f"{forks}: scores of shape {scores.shape} do not fit {len(fork_names)} "
                                   "attentions x (return, at-fault, collisions, steps)")
        values.update(rollouts=scores, rollout_attentions=fork_names)
    return kept, values


def alignment_section(kept: KeptSet, values: dict) -> list[str]:
    """The alignment check's lines: each attention's V-hat at the same decisions beside its closed loop."""
    from leader.evaluation import alignment

    about = kept.about
    s = alignment.summary(values["vhat"], values["attentions"], list(kept.rows))
    ref = tables.label(s["reference"])
    out = [f"## {about.title}", "",
           f"Run on commit `{about.commit}`, {about.date}, on the {SPLITS[about.split]}; the V-hats are "
           f"`results/{ALIGNMENT}/alignment.npz`, the closed-loop log `results/{ALIGNMENT}/runs.jsonl`:", "",
           "```sh", about.command, "```", "", about.note, "",
           f"V-hat at {s['decisions']} decisions of {ref}'s episodes, each attention planned {s['replans']} times "
           f"there with the same random streams (one search's own noise: {s['replan_noise_sd']:.1f} sd); "
           "LEADER's generator is trained to lower it. At-fault and all collisions per 1000 steps and the "
           "cumulative reward are each attention's own closed-loop runs on the same routes and seeds. "
           "Mean ± 2 SEM.", "",
           "| Attention | V-hat | Minus q = b, paired | Decisions it is lowest | Runs | At-fault collision rate | "
           "At-fault minus q = b, paired | Collision rate, all | Cumulative reward |",
           "|---|---|---|---|---|---|---|---|---|"]
    for name in s["attentions"]:
        v, loop = s["vhat"][name], s["loop"].get(name)
        d = None if loop is None else loop["at_fault_minus_reference"]
        cells = ["n/a"] * 5 if loop is None else [
            str(loop["runs"]), tables.fmt(*loop["at_fault_per_1000_steps"]),
            "0" if name == s["reference"] else "n/a" if d is None else tables.fmt(d[0], d[1]),
            tables.fmt(*loop["collisions_per_1000_steps"]), tables.fmt(*loop["reward"])]
        out.append(f"| {tables.label(name)} | {tables.fmt(v['mean'], v['ci'])} | "
                   f"{tables.fmt(v['minus_reference'], v['minus_reference_ci'])} | {v['g_picks']:.0%} | "
                   + " | ".join(cells) + " |")
    verdict_text = s.get("verdict") or "no closed-loop runs kept: nothing to set V-hat against"
    out += ["", f"Verdict: {verdict_text}.", ""]
    if "rollouts" in values:
        out += rollouts_lines(alignment.rollout_summary(values["rollouts"], values["rollout_attentions"],
                                                        list(kept.rows)))
    return out


def rollouts_lines(s: dict) -> list[str]:
    """The closed-loop signal's table (``rollouts.npz`` of ``leader eval --diagnose rollouts``): each
    attention's forks from the same decisions, beside the same closed-loop runs."""
    ref = tables.label(s["reference"])
    out = [f"The closed-loop signal at {s['decisions']} decisions of {ref}'s episodes (`results/{ALIGNMENT}/"
           f"rollouts.npz`, `leader eval --diagnose rollouts`): from each decision's world state, one fork per "
           f"attention drives {s['horizon_steps']:.0f} decisions with it, every fork from the same world and "
           f"planner streams (`leader train --signal rollout` trains on this signal). The return is the forks' "
           f"discounted return (0.95 per decision); their forks differ at {s['decisions_differing']:.0%} of the "
           "decisions. Mean ± 2 SEM.", "",
           "| Attention | Fork return | Minus q = b, paired | Forks' at-fault collisions | Forks' at-fault rate "
           "[/1000 steps] | Closed-loop at-fault rate |",
           "|---|---|---|---|---|---|"]
    for name in s["attentions"]:
        v, loop = s["signal"][name], s["loop"].get(name)
        out.append(f"| {tables.label(name)} | {tables.fmt(v['ret'], v['ret_ci'])} | "
                   f"{tables.fmt(v['ret_minus_reference'], v['ret_minus_reference_ci'])} | {v['forks_at_fault']} | "
                   f"{tables.fmt(v['at_fault_per_1000_steps'], v['at_fault_ci'])} | "
                   f"{'n/a' if loop is None else tables.fmt(*loop['at_fault_per_1000_steps'])} |")
    verdict_text = s.get("verdict") or "no closed-loop runs kept: nothing to set the forks against"
    return out + ["", f"Verdict: {verdict_text}.", ""]


def set_section(kept: KeptSet) -> list[str]:
    """A kept set's lines: its heading, where and how its log was made, its note, then its tables."""
    about = kept.about
    out = [f"## {about.title}", "",
           f"Run on commit `{about.commit}`, {about.date}, on the {SPLITS[about.split]}; the log is "
           f"`results/{kept.spec.name}/runs.jsonl`:", "",
           "```sh", about.command, "```", "", about.note, ""]
    body = tables.markdown(list(kept.rows), about.title).rstrip("\n").split("\n")
    if body and body[0] == f"## {about.title}":  # the heading is above already
        body = body[1:]
    while body and not body[0].strip():
        body = body[1:]
    return out + body + [""]


def _crowd_text(config: dict) -> str:
    crowd = config.get("crowd") or {}
    return ", ".join(f"{k}={v}" for k, v in crowd.items()) or "the scenes' own"


def search_section(candidates: list[tuple[KeptSet, dict]]) -> list[str]:
    """The contested search's lines: one row per candidate with both DESPOT-Uniform and a ceiling, then
    q = b with behaviours at each K where a crowd has it at more than one."""
    metric = "at_fault_per_1000_steps"
    out = [f"## {SEARCH_SPEC.title}", "",
           "Each candidate crowd was driven on the training routes only, every planner on the same runs "
           f"(seed, route and run index), and the logs are `results/{SEARCH}/<candidate>/runs.jsonl`. The set is "
           f"worth keeping where the ceiling removes at least {tables.KEEP_SHARE:.0%} of DESPOT-Uniform's "
           "at-fault collisions with the paired interval below zero. At-fault collisions per 1000 steps, "
           "mean ± 2 SEM.", ""]
    head = ["Candidate", "Crowd settings", "Pairs", "DESPOT-Uniform", "Ceiling", "Ceiling minus Uniform, paired",
            "Share removed", "Kept by the rule", "Commit"]
    rows = []
    for kept, config in candidates:
        data = list(kept.rows)
        gap = tables.ceiling_gap(data)
        if gap is None:
            continue
        ceiling, d, share = gap["ceiling"], gap["diff"], gap["share"]
        stats = tables.summaries(data)
        s_u, s_c = stats[tables.ALL, "uniform"], stats[tables.ALL, ceiling]
        share = float("nan") if share is None else share
        kept_by_rule = gap["kept"]
        rows.append([kept.folder.name, _crowd_text(config), str(d["pairs"]),
                     tables.fmt(s_u[metric], s_u[metric + "_2sem"]),
                     f"{tables.fmt(s_c[metric], s_c[metric + '_2sem'])} ({tables.label(ceiling).split(' ')[0]})",
                     tables.fmt(d[metric], d[metric + "_2sem"]),
                     f"{share:.0%}" if math.isfinite(share) else "n/a", "yes" if kept_by_rule else "no",
                     f"`{kept.about.commit}`"])
    if rows:
        out += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        out += ["| " + " | ".join(r) + " |" for r in rows] + [""]
    # Sampling: q = b with behaviours at more than one K on the same crowd.
    by_crowd: dict[str, list[tuple[int, KeptSet]]] = {}
    seed_base: dict[str, int] = {}
    for kept, config in candidates:
        if any(r["planner"] == "belief_beh" for r in kept.rows):
            k = config.get("scenarios") or LEADER_PLANNER.num_scenarios
            by_crowd.setdefault(_crowd_text(config), []).append((int(k), kept))
            seed_base.setdefault(_crowd_text(config), config.get("seed_base"))
    for crowd, ks in by_crowd.items():
        if len({k for k, _ in ks}) < 2:
            continue
        ks.sort(key=lambda x: x[0])
        label = tables.label("belief_beh")
        # DESPOT-Uniform's runs of the same crowd and seeds, where a candidate has them: the pairs.
        uniform = next(([r for r in kept.rows if r["planner"] == "uniform"] for kept, config in candidates
                        if _crowd_text(config) == crowd and config.get("seed_base") == seed_base[crowd]
                        and any(r["planner"] == "uniform" for r in kept.rows)), [])
        out += [f"{label} at K scenarios per search, on the same trial budget (crowd {crowd}):", "",
                "| K | Candidate | Runs | At-fault collision rate | Minus DESPOT-Uniform, paired | "
                "Collision rate, all | Cumulative reward |",
                "|---|---|---|---|---|---|---|"]
        for k, kept in ks:
            mine = [r for r in kept.rows if r["planner"] == "belief_beh"]
            st = tables.summaries(mine)[tables.ALL, "belief_beh"]
            d = tables.paired(mine + uniform, "belief_beh", "uniform") if uniform else None
            versus = (f"{tables.fmt(d[metric], d[metric + '_2sem'])} ({d['pairs']} pairs)"
                      if d and d["pairs"] and d[metric] is not None else "n/a")
            out.append(f"| {k} | {kept.folder.name} | {st['episodes']} | {tables.fmt(st[metric], st[metric + '_2sem'])} | "
                       f"{versus} | {tables.fmt(st['collisions_per_1000_steps'], st['collisions_per_1000_steps_2sem'])} | "
                       f"{tables.fmt(st['reward'], st['reward_2sem'])} |")
        (k_lo, lo), (k_hi, hi) = ks[0], ks[-1]
        pair_rows = [{**r, "planner": name} for name, kept in (("lo", lo), ("hi", hi)) for r in kept.rows
                     if r["planner"] == "belief_beh"]
        d = tables.paired(pair_rows, "hi", "lo")
        out += ["", f"K = {k_hi} minus K = {k_lo}, run by run over {d['pairs']} pairs: at-fault "
                f"{tables.fmt(d[metric], d[metric + '_2sem'])}, all collisions "
                f"{tables.fmt(d['collisions_per_1000_steps'], d['collisions_per_1000_steps_2sem'])}, reward "
                f"{tables.fmt(d['reward'], d['reward_2sem'])}.", ""]
    notes = [f"- {kept.folder.name}: {kept.about.note} (`{kept.about.command}`)" for kept, _ in candidates]
    return out + ["How each candidate was run:", ""] + notes + [""]


def absent_section(spec: SetSpec) -> list[str]:
    return [f"## {spec.title}", "",
            f"Not run on today's code yet; `{spec.command}` makes its log, then `results/{spec.name}/"
            f"{ABOUT_FILE}` (results/README.md) and `make results` put it here.", ""]


def build_page(results_dir: str | os.PathLike = RESULTS_DIR, findings: str = FINDINGS) -> str:
    """The whole results page, as Markdown, from the kept logs under ``results_dir``.

    Raises:
        ResultsPageError: a set folder that cannot be read (the message names the file).
    """
    sets = read_sets(results_dir)
    kept = [s for s in sets if isinstance(s, KeptSet)]
    lines = ["# Results on today's code", ""]
    for line in verdict(kept):
        lines += [line, ""]
    lines += [f"What was tried before, and what it taught: [{findings}]({findings}).", "",
              "Written by `leader eval --results-page` (`make results`) from the run logs kept in "
              "`results/<set>/` ([results/README.md](../results/README.md) says how to add a set); each set "
              "below gives the command and the commit its figures come from.", ""]
    search, aligned = read_search(results_dir), read_alignment(results_dir)
    for s in sets:
        lines += set_section(s) if isinstance(s, KeptSet) else absent_section(s)
        if (s.spec.name if isinstance(s, KeptSet) else s.name) == "contested":
            lines += search_section(search) if search else []
            lines += alignment_section(*aligned) if aligned else []
    text = "\n".join(line.rstrip() for line in lines).rstrip("\n") + "\n"
    return re.sub(r"\n{3,}", "\n\n", text)


def write_page(results_dir: str | os.PathLike = RESULTS_DIR, page: str | os.PathLike = PAGE) -> Path:
    """Write :func:`build_page` to ``page`` (atomically: a failed build leaves the old page); returns it."""
    text = build_page(results_dir)
    page = Path(page)
    page.parent.mkdir(parents=True, exist_ok=True)
    tmp = page.with_name(page.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, page)
    return page
