"""The critic's forms and losses side by side, fitted offline on one training run's logged decisions.

    python bench/critic_fit.py runs/leader-tilt1 --updates 6000
    python bench/critic_fit.py runs/leader-tilt1 --variants flat:0,agents:1 --updates 3000

Reads a run folder's ``last.pt`` (its on-policy, counterfactual and held-out
buffers), fits a fresh critic per variant with the learner's own update
(:meth:`leader.learning.learner.Learner.update`, the generator never trained)
and scores it every ``--every`` updates with the training-time critic check on
the run's held-out groups (:func:`leader.learning.critic_check.check`). A
variant is ``FORM:PAIR_WEIGHT`` (``NetConfig.critic``, ``LearnerConfig.pair_weight``).
Runs saved before counterfactual rows carried their real plan get it back
here: a counterfactual row and its real row share b, z and the critic's GRU
state bit for bit.

Prints one JSON line per check and one summary line per variant, with its
best and last correlation, the difference of its last correlation from the
first variant's and its ratio to the ceiling below. This measures how well a
critic learns, not speed.

The first line also says how far any critic could go on this check. A
counterfactual row's q-difference is one search's realisation; a held-out
one is the mean of R (the run's ``holdout_replans``). With V_1 and V_R
their variances over all pairs, the part that depends on the decision is S
= (R V_R - V_1) / (R - 1) and one search's noise N = V_1 - S, so a critic
that knew every expected difference would correlate sqrt(S / (S + N / R))
with the check's targets (``ceiling_corr``; as
:func:`leader.evaluation.diagnostics.difference_ceiling`, from the logs
rather than from replans of the same decisions), and for Gaussian
differences get the sign right 1/2 + asin(ceiling_corr) / pi of the time
(``ceiling_sign``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from leader.learning import critic_check
from leader.learning.checkpoint import load_checkpoint
from leader.learning.learner import Learner, LearnerConfig
from leader.learning.networks import NetConfig
from leader.learning.replay import FIELDS


def buffers(path: Path) -> tuple[dict, dict, dict, dict]:
    """The on-policy, counterfactual and held-out rows of a run's last.pt, and its metadata."""
    tensors, meta = load_checkpoint(path / "last.pt" if path.is_dir() else path)

    def rows(prefix: str) -> dict[str, np.ndarray]:
        return {k.split(".", 1)[1]: v.numpy() for k, v in tensors.items() if k.startswith(prefix + ".")}

    return rows("replay"), rows("cf_replay"), rows("heldout"), meta


def with_real_plans(on: dict, cf: dict) -> dict:
    """The counterfactual rows with ``q_real`` and ``value_real`` from the on-policy row of the same state."""
    if "q_real" in cf and np.abs(cf["q_real"]).sum() > 0:
        return cf

    def keys(rows):
        return [r.tobytes() for r in np.concatenate([rows["b"], rows["z"], rows["h_critic"]], axis=1)]

    index = {k: i for i, k in enumerate(keys(on))}
    at = np.array([index.get(k, -1) for k in keys(cf)])
    found = at >= 0
    out = {k: v[found] for k, v in cf.items() if k in FIELDS}
    out["q_real"], out["value_real"] = on["q"][at[found]], on["value"][at[found]]
    return out


def ceiling(cf: dict, held: dict, replans: int) -> dict:
    """The best critic's correlation and sign share on the check (see the module's docstring)."""
    single = cf["value"].astype(np.float64) - cf["value_real"]
    critic = np.zeros(len(held["value"]))
    _, mean_r, _ = critic_check.group_differences(critic, held["value"], held["group"], held["real"])
    v1, vr = float(single.var()), float(mean_r.var())
    if replans < 2:
        return dict(replans=replans, var_single=v1, var_mean=vr, ceiling_corr=None, ceiling_sign=None)
    signal = max((replans * vr - v1) / (replans - 1), 0.0)
    noise = max(v1 - signal, 0.0)
    corr = float(np.sqrt(signal / (signal + noise / replans))) if signal + noise > 0 else None
    return dict(replans=replans, var_single=v1, var_mean=vr, signal_var=signal, noise_var=noise,
                ceiling_corr=corr, ceiling_sign=None if corr is None else 0.5 + float(np.arcsin(corr)) / np.pi)


def fit(variant: str, on: dict, cf: dict, held: dict, net: NetConfig, updates: int, every: int, seed: int
        ) -> list[dict]:
    form, weight = variant.split(":")
    learner = Learner(NetConfig(**{**net.__dict__, "critic": form}),
                      LearnerConfig(lr_critic=3e-4, pair_weight=float(weight)), seed=seed)
    rng = np.random.default_rng(seed)
    history = []
    for k in range(1, updates + 1):
        batch = {f: v[rng.integers(0, len(on["value"]), 128)] for f, v in on.items() if f in FIELDS}
        i = rng.integers(0, len(cf["value"]), 128)
        learner.update(batch, train_generator=False, critic_extra={f: v[i] for f, v in cf.items()}, warm_up=True)
        if k % every == 0:
            values, val_loss = learner.critic_values(held)
            res = critic_check.check(values, held["value"], held["group"], held["real"])
            history.append(dict(variant=variant, updates=k, corr=res["corr"], sign=res["sign"],
                                groups=res["groups"], val_loss=val_loss))
            print(json.dumps(history[-1]), flush=True)
    return history


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="a training run's folder (or its last.pt)")
    p.add_argument("--variants", default="flat:0,flat:1,agents:0,agents:1",
                   help="comma-separated FORM:PAIR_WEIGHT; the first is the one the others are compared to")
    p.add_argument("--updates", type=int, default=6000)
    p.add_argument("--every", type=int, default=500)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    on, cf, held, meta = buffers(a.run)
    if not len(cf.get("value", ())) or not len(held.get("value", ())):
        print(f"{a.run}: the run has no counterfactual or held-out rows (run it with --counterfactual-every "
              "and --holdout-every)", file=sys.stderr)
        return 2
    cf = with_real_plans(on, cf)
    net = NetConfig(**meta["net"])
    replans = int(meta["config"].get("holdout_replans") or 1)
    print(json.dumps(dict(run=str(a.run), on_policy=len(on["value"]), counterfactual=len(cf["value"]),
                          held_out_groups=int(len(np.unique(held["group"]))), **ceiling(cf, held, replans))),
          flush=True)
    best = ceiling(cf, held, replans)["ceiling_corr"]
    summary, base = [], None
    for variant in a.variants.split(","):
        t0 = time.perf_counter()
        hist = fit(variant, on, cf, held, net, a.updates, a.every, a.seed)
        last = hist[-1]["corr"] or 0.0
        base = last if base is None else base
        summary.append(dict(bench="critic_fit", variant=variant, best_corr=max(h["corr"] or -1 for h in hist),
                            last_corr=last, last_sign=hist[-1]["sign"], minus_first=last - base,
                            share_of_ceiling=last / best if best else None, seconds=round(time.perf_counter() - t0)))
    for row in summary:
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
