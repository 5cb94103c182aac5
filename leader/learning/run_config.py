"""What every training run takes beside its method: budget, seed, log and checkpoint cadence, resume.

:class:`leader.learning.train.TrainConfig` (``leader train``) and
:class:`leader.rl.train.RLConfig` (``leader train-rl``) both extend
:class:`RunConfig`, so these options have one definition, one meaning and one
check. Every field becomes a command-line option (:mod:`leader_cli.flags`);
``runtime`` fields may change when a run is resumed
(:func:`leader.learning.train.resolve_config`).
"""

from __future__ import annotations

from dataclasses import dataclass, field


def config_field(default, help: str, runtime: bool = False, **kw):
    """A config field with its command-line help; ``runtime`` fields may change on --resume."""
    return field(default=default, metadata={"help": help, "runtime": runtime, **kw})


def out_field(default: str):
    """The run folder option (``--out``), with the command's own default folder."""
    return config_field(default, "run folder: checkpoints, curves, TensorBoard logs", runtime=True)


@dataclass(frozen=True)
class RunConfig:
    """The options a training run shares with every other kind of run.

    A step is one decision of one episode: a planner decision of an actor in
    ``leader train``, one environment's step in ``leader train-rl``; counts are
    over the whole run, a resumed one included.

    Attributes:
        hours: wall-clock budget of this invocation [h].
        total_steps: stop once the run has this many steps in all [steps] (0: no limit).
        seed: the root seed of the networks, the replay sampling and every episode.
        checkpoint_minutes: time between checkpoints [min]; one is also written at the end.
        checkpoint_steps: also checkpoint every this many steps [steps] (0: off).
        log_seconds: time between progress lines, log.jsonl rows and TensorBoard losses [s]
            (0: at every chance).
        resume: continue the run in the run folder from its last checkpoint.
        quiet: no progress lines.
    """

    hours: float = config_field(2.0, "wall-clock budget of this invocation [h] (fractions allowed)", runtime=True)
    total_steps: int = config_field(0, "stop once the run has this many decisions in all, over every actor or "
                                       "environment (0: no limit)", runtime=True)
    seed: int = config_field(1, "root seed of the networks, the replay sampling and every episode")
    checkpoint_minutes: float = config_field(5.0, "minutes between checkpoints (and one at the end)", runtime=True)
    checkpoint_steps: int = config_field(0, "also checkpoint every this many decisions (0: off)", runtime=True)
    log_seconds: float = config_field(10.0, "seconds between progress lines, log.jsonl rows and TensorBoard losses",
                                      runtime=True)
    resume: bool = config_field(False, "continue the run in --out from its last checkpoint", runtime=True)
    quiet: bool = config_field(False, "no progress lines", runtime=True)

    def __post_init__(self):
        if not (self.hours > 0 and self.checkpoint_minutes > 0):
            raise ValueError(f"hours and checkpoint_minutes must be positive, not {self.hours!r} and "
                             f"{self.checkpoint_minutes!r}")
        for name in ("total_steps", "checkpoint_steps", "log_seconds"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be non-negative, not {getattr(self, name)!r}")
