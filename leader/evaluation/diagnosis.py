"""One diagnosis of the evaluation's runs, by name: its episodes, its summary rows and the files it writes.

``leader eval --diagnose NAME`` is this module with the command line's
options; each diagnosis itself lives in its own module:

- ``attention``: what each planner's attention looks at (:func:`leader.evaluation.diagnostics.diagnose`);
- ``critic``: whether LEADER's critic knows what q does (:func:`leader.evaluation.diagnostics.critic_check`);
- ``replay``: critics fitted on a training run's replay (:func:`leader.evaluation.diagnostics.replay_fit`);
- ``belief``: the belief against the true intentions (:mod:`leader.evaluation.belief_check`);
- ``belief-fit``: the belief's likelihood fitted on the runs (:mod:`leader.evaluation.belief_fit`);
- ``collisions``: every collision, classified (:mod:`leader.evaluation.collisions`);
- ``alignment``: the hand-made attentions' V-hat at the same decisions against their closed loop
  (:mod:`leader.evaluation.alignment`);
- ``rollouts``: the same attentions scored by the closed-loop signal, short forks of the episode from
  the same decisions, against their closed loop (:func:`leader.evaluation.alignment.rollouts_at_decisions`).

Every diagnosis but ``replay`` runs the protocol's jobs (the same seeds,
routes and crowds as the table's first runs) and writes ``OUT/FILE``
(:data:`DIAGNOSIS_FILES`) with the settings it ran under. The names are
cheap to import (the command line lists them); the diagnoses load when run.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

if TYPE_CHECKING:
    from leader.evaluation import protocol

DIAGNOSES = ("attention", "critic", "replay", "belief", "belief-fit", "collisions", "alignment", "rollouts")
DIAGNOSIS_FILES = {"attention": "diagnostics.json", "critic": "critic_check.json", "replay": "replay_fit.json",
                   "belief": "belief_check.json", "belief-fit": "belief_fit.json", "collisions": "collisions.json",
                   "alignment": "alignment.json", "rollouts": "rollouts.json"}
"""The file each diagnosis writes in its output folder."""


@dataclass(frozen=True)
class Diagnosis:
    """What a diagnosis found and wrote.

    Attributes:
        rows: its summary, one row per planner (or one in all), in their short form where a diagnosis has one.
        files: the files it wrote, the main JSON file last.
    """

    rows: tuple[dict, ...]
    files: tuple[Path, ...]


def replay(run_dir: str | Path, out_dir: str | Path) -> Diagnosis:
    """Critics fitted side by side on the logs of the training run in ``run_dir``; ``OUT/replay_fit.json``."""
    from leader.evaluation import diagnostics

    result = diagnostics.replay_fit(run_dir)
    return Diagnosis((result,), (diagnostics.write_json(Path(out_dir) / DIAGNOSIS_FILES["replay"], result),))


def check_planners(planners: Sequence[str]) -> None:
    """Refuse planners with no attention to look into (the RL policies).

    Raises:
        ValueError: naming them.
    """
    from leader import attention

    policies = [p for p in planners if attention.planner(p).policy]
    if policies:
        raise ValueError(f"--diagnose looks inside the planners' attention; {', '.join(policies)} drive "
                         "without one")


def diagnose(name: str, config: protocol.ProtocolConfig, maps: Sequence[str], out_dir: str | Path, *,
             every: int = 1, progress: bool = True, replans: int = 3, loop: str | Path | None = None,
             horizon: int = 12) -> Diagnosis:
    """Run diagnosis ``name`` (any of :data:`DIAGNOSES` but ``replay``) over the protocol's jobs.

    Args:
        name: the diagnosis.
        config: the protocol whose jobs it replays (planners, runs, steps, trials, seeds, split, crowd).
        maps: the scenes, by project name or scene file.
        out_dir: where it writes :data:`DIAGNOSIS_FILES` ``[name]`` (and, for ``belief``, the reliability
            plot; for ``critic``, the raw values as ``.npz``).
        every: ``critic``, ``alignment`` and ``rollouts``: check every this many decisions.
        progress: show a tqdm bar on stderr.
        replans: ``alignment``: searches per attention and decision.
        loop: ``alignment`` and ``rollouts``: a ``runs.jsonl`` of the same attentions' closed-loop runs
            (same set and split).
        horizon: ``rollouts``: decisions each fork drives.

    Raises:
        ValueError: an unknown diagnosis, ``every`` below 1, or a planner with no attention to look into
            (an RL policy); for ``alignment`` and ``rollouts``, a planner that is not one of its
            hand-made attentions.
    """
    from leader.evaluation import alignment, belief_check, belief_fit, collisions, diagnostics, protocol

    if name not in DIAGNOSES or name == "replay":
        raise ValueError(f"no diagnosis {name!r} of the protocol's runs; there are "
                         f"{', '.join(d for d in DIAGNOSES if d != 'replay')}")
    if every < 1:
        raise ValueError(f"every must be at least 1, not {every}")
    check_planners(config.planners)
    out = Path(out_dir) / DIAGNOSIS_FILES[name]
    compared = tuple(config.planners)
    if name in ("alignment", "rollouts"):
        odd = [p for p in compared if p not in alignment.ALIGNMENT_ATTENTIONS]
        if odd:
            raise ValueError(f"--diagnose {name} compares the hand-made attentions with behaviours "
                             f"({', '.join(alignment.ALIGNMENT_ATTENTIONS)}), not {', '.join(odd)}")
        config = dataclasses.replace(config, planners=(alignment.REFERENCE,))  # the reference drives
    jobs = protocol.make_jobs(config, protocol.project_scenes(maps))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc=f"diagnose {name}")
    tick = (lambda job: bar.update(1)) if bar is not None else None
    try:
        if name == "critic":
            checked = diagnostics.critic_check(jobs, config.checkpoint, every=every, progress=tick)
            result = [checked["summary"]]
        elif name == "belief":
            result = [t.summary() for t in belief_check.belief_check(jobs, tick).values()]
        elif name == "belief-fit":
            result = [belief_fit.fit_report(belief_fit.record_tracks(jobs, tick))]
        elif name == "collisions":
            tallies = collisions.collisions(jobs, tick)
            result = [t.summary() for t in tallies.values()]
        elif name == "alignment":
            vhat, where = alignment.vhat_at_decisions(jobs, compared, every=every, replans=replans, progress=tick)
            # the closed-loop log is read when the replans are done (it may still be growing when they start)
            result = [alignment.summary(vhat, compared, protocol.RunLog(loop).read() if loop else None)]
        elif name == "rollouts":
            from leader.learning.closed_loop_signal import RolloutConfig

            forks, where = alignment.rollouts_at_decisions(jobs, compared, every=every,
                                                           config=RolloutConfig(horizon=horizon), progress=tick)
            result = [alignment.rollout_summary(forks, compared, protocol.RunLog(loop).read() if loop else None)]
        else:
            result = [d.summary() for d in diagnostics.diagnose(jobs, tick).values()]
    finally:
        if bar is not None:
            bar.close()
    short = {"belief": belief_check.short_summary, "belief-fit": belief_fit.short_report,
             "collisions": collisions.short_summary}.get(name)
    rows = tuple(short(row) if short else row for row in result)
    settings = dict(diagnose=name, planners=list(config.planners), runs=config.runs, steps=config.steps,
                    trials=config.trials, maps=",".join(maps), seed_base=config.seed_base,
                    checkpoint=config.checkpoint, every=every, split=config.split, crowd=dict(config.crowd))
    if name == "alignment":
        settings.update(planners=list(compared), reference=alignment.REFERENCE, replans=replans,
                        loop=None if loop is None else str(loop), scenarios=config.scenarios)
    if name == "rollouts":
        settings.update(planners=list(compared), reference=alignment.REFERENCE, horizon=horizon,
                        loop=None if loop is None else str(loop), scenarios=config.scenarios)
    files = []
    if name == "belief":
        files.append(belief_check.plot_reliability(result, out.with_suffix(".png")))
    if name == "critic":
        import numpy as np

        # the raw values beside the summary: decisions x attentions (x replans for the planner)
        out.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(out.with_suffix(".npz"), planner=checked["planner"], critic=checked["critic"])
        files.append(out.with_suffix(".npz"))
    if name == "alignment":
        import numpy as np

        out.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(out.with_suffix(".npz"), vhat=vhat, attentions=np.array(compared),
                            run=np.array([w["run"] for w in where]), t=np.array([w["t"] for w in where]))
        files.append(out.with_suffix(".npz"))
    if name == "rollouts":
        import numpy as np

        out.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(out.with_suffix(".npz"), scores=forks, attentions=np.array(compared),
                            run=np.array([w["run"] for w in where]), t=np.array([w["t"] for w in where]))
        files.append(out.with_suffix(".npz"))
    payload = collisions.payload(tallies, settings) if name == "collisions" else dict(settings=settings,
                                                                                       planners=result)
    files.append(diagnostics.write_json(out, payload))
    return Diagnosis(rows, tuple(files))
