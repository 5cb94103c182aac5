"""The critic check on held-out counterfactual groups, and the gate it sets for the generator."""

import json

import numpy as np
import pytest

from leader.learning import critic_check
from leader.learning import train as train_mod

from test_train import TINY_COUNTERFACTUAL


def fixture_groups():
    """Four groups, each a real row and alternatives, with the planner's and a critic's values.

    Differences (alternative minus real), planner / critic: group 0: +2 / +1, -1 / -2; group 1: +1 / -1;
    group 2: +4 / +3, 0 / +5 (no sign to get right); group 3: -2 / -1. Group 4 lost its real row (the ring
    overwrote it) and is skipped.
    """
    rows = [  # (group, real, planner, critic)
        (0, True, 10.0, 5.0), (0, False, 12.0, 6.0), (0, False, 9.0, 3.0),
        (1, False, 4.0, 0.0), (1, True, 3.0, 1.0),
        (2, True, -5.0, 2.0), (2, False, -1.0, 5.0), (2, False, -5.0, 7.0),
        (3, True, 0.0, 0.0), (3, False, -2.0, -1.0),
        (4, False, 1.0, 1.0),
    ]
    group, real, planner, critic = (np.array(c) for c in zip(*rows))
    return critic, planner, group, real


def test_the_check_on_hand_made_groups():
    critic, planner, group, real = fixture_groups()
    dc, dp, groups = critic_check.group_differences(critic, planner, group, real)
    assert groups == 4
    np.testing.assert_array_equal(dp, [2, -1, 1, 4, 0, -2])
    np.testing.assert_array_equal(dc, [1, -2, -1, 3, 5, -1])
    result = critic_check.check(critic, planner, group, real)
    assert result["groups"] == 4 and result["pairs"] == 6
    assert result["sign"] == pytest.approx(4 / 5)
    assert result["corr"] == pytest.approx(np.corrcoef([1, -2, -1, 3, 5, -1], [2, -1, 1, 4, 0, -2])[0, 1])
    gate = critic_check.GateConfig(min_correlation=0.5, min_sign=0.75, min_groups=4)
    assert result["corr"] < 0.5 and not critic_check.passes(result, gate)
    assert critic_check.passes(result, critic_check.GateConfig(min_correlation=0.2, min_sign=0.75, min_groups=4))
    assert not critic_check.passes(result, critic_check.GateConfig(min_correlation=0.2, min_sign=0.75, min_groups=5))
    # a critic that follows the planner exactly passes the gate
    exact = critic_check.check(planner * 0.5 + 1.0, planner, group, real)
    assert exact["corr"] == pytest.approx(1.0) and exact["sign"] == 1.0
    assert critic_check.passes(exact, critic_check.GateConfig(min_groups=4))


def test_the_check_refuses_bad_groups():
    critic, planner, group, real = fixture_groups()
    with pytest.raises(ValueError, match="more than one real row"):
        critic_check.check(critic, planner, group, np.ones_like(real))
    with pytest.raises(ValueError, match="one length"):
        critic_check.check(critic[:-1], planner, group, real)
    with pytest.raises(ValueError, match="min_sign"):
        critic_check.GateConfig(min_sign=1.5)
    empty = critic_check.check(critic[:0], planner[:0], group[:0], real[:0])
    assert empty == dict(groups=0, pairs=0, corr=None, sign=None, signed_pairs=0, ceiling=None, noise_se=None)
    assert not critic_check.passes(empty, critic_check.GateConfig())


def noisy_groups(signal_sd: float, noise_sd: float, replans: int, groups: int = 400, seed: int = 0):
    """Held-out groups of one real row and one alternative whose expected difference is known.

    Each group's true difference d ~ N(0, signal_sd); each of ``replans`` searches sees d plus
    N(0, noise_sd); the planner's value is the mean. Returns the rows (group, real, planner),
    ``diff_var`` (each row's variance of one search's difference over the replans) and d.
    """
    rng = np.random.default_rng(seed)
    d = rng.normal(0.0, signal_sd, groups)
    searches = d[:, None] + rng.normal(0.0, noise_sd, (groups, replans))
    group = np.repeat(np.arange(groups), 2)
    real = np.tile([True, False], groups)
    planner = np.zeros(2 * groups)
    planner[~real] = searches.mean(axis=1)
    diff_var = np.zeros(2 * groups)
    diff_var[~real] = searches.var(axis=1, ddof=1)
    return group, real, planner, diff_var, d


def test_the_gate_asks_for_a_share_of_its_own_ceiling():
    replans = 6
    group, real, planner, diff_var, d = noisy_groups(signal_sd=1.0, noise_sd=3.0, replans=replans)
    # the best possible critic knows every expected difference; its correlation is the ceiling, not 1
    best = np.zeros_like(planner)
    best[~real] = d
    result = critic_check.check(best, planner, group, real, diff_var, replans)
    expected = np.sqrt(1.0 / (1.0 + 9.0 / replans))
    assert result["ceiling"] == pytest.approx(expected, abs=0.06)
    assert result["corr"] == pytest.approx(expected, abs=0.08) and result["corr"] < 0.75
    assert result["noise_se"] == pytest.approx(3.0 / np.sqrt(replans), rel=0.1)
    fixed = critic_check.GateConfig(min_correlation=0.8, min_sign=0.6, min_groups=20)
    relative = critic_check.GateConfig(min_correlation=0.8, min_sign=0.6, min_groups=20, ceiling_share=0.6)
    assert not critic_check.passes(result, fixed)  # the fixed gate cannot open, even for the best critic
    assert critic_check.passes(result, relative)
    assert critic_check.needed_correlation(result, relative) == pytest.approx(0.6 * result["ceiling"])
    # a critic of half the signal and as much noise of its own falls under 60 % of the ceiling
    rng = np.random.default_rng(1)
    poor = np.zeros_like(planner)
    poor[~real] = 0.2 * d + rng.normal(0.0, 1.0, len(d))
    worse = critic_check.check(poor, planner, group, real, diff_var, replans)
    assert worse["corr"] < 0.6 * worse["ceiling"] and not critic_check.passes(worse, relative)
    # where the held-out differences are all noise, the ceiling is under min_ceiling: no pass
    group, real, planner, diff_var, d = noisy_groups(signal_sd=0.0, noise_sd=3.0, replans=replans, groups=4000)
    flat = critic_check.check(np.where(real, 0.0, planner), planner, group, real, diff_var, replans)
    assert flat["ceiling"] < 0.2 and critic_check.needed_correlation(flat, relative) is None
    assert not critic_check.passes(flat, relative)
    # a share of a low ceiling that the pairs cannot tell from no correlation: no pass with min_z
    weak = dict(groups=61, pairs=120, corr=0.15, sign=0.8, ceiling=0.2)
    lenient = critic_check.GateConfig(min_sign=0.6, ceiling_share=0.6)
    assert critic_check.passes(weak, lenient)
    assert not critic_check.passes(weak, critic_check.GateConfig(min_sign=0.6, ceiling_share=0.6, min_z=2.0))
    assert critic_check.passes(dict(weak, pairs=400), critic_check.GateConfig(min_sign=0.6, ceiling_share=0.6,
                                                                              min_z=2.0))
    # one search per q: no ceiling, the fixed correlation applies
    one = critic_check.check(planner, planner, group, real, diff_var, replans=1)
    assert one["ceiling"] is None and critic_check.needed_correlation(one, relative) == 0.8


def test_the_dead_band_leaves_the_noise_signs_out():
    replans = 4
    group, real, planner, diff_var, d = noisy_groups(signal_sd=1.0, noise_sd=2.0, replans=replans, seed=2)
    best = np.zeros_like(planner)
    best[~real] = d
    loose = critic_check.check(best, planner, group, real, diff_var, replans)
    banded = critic_check.check(best, planner, group, real, diff_var, replans, dead_band=1.0)
    assert banded["signed_pairs"] < loose["signed_pairs"] == 400
    assert banded["sign"] > loose["sign"] + 0.05
    with pytest.raises(ValueError, match="dead_band"):
        critic_check.GateConfig(dead_band=-1.0)


def gated_run(tmp_path, passes: bool, monkeypatch, warm_start_gated: bool = False):
    """A tiny run past warm-up whose critic check is a stub that always passes or always fails."""
    calls = []

    def stub(self):
        calls.append(self.counters["updates"])
        return dict(groups=99, pairs=99, corr=0.9 if passes else 0.0, sign=0.9 if passes else 0.5, val_loss=0.1,
                    updates=self.counters["updates"], passes=passes)

    monkeypatch.setattr(train_mod.Trainer, "check_critic", stub)
    config = train_mod.TrainConfig(**{**TINY_COUNTERFACTUAL, "warmup_steps": 0, "total_steps": 40,
                                      "warm_start": "belief", "warm_start_gated": warm_start_gated,
                                      "out": str(tmp_path / f"run-{passes}-{warm_start_gated}")})
    trainer = train_mod.Trainer(config)
    gen0 = {k: v.clone() for k, v in trainer.learner.generator.state_dict().items()}
    critic0 = {k: v.clone() for k, v in trainer.learner.critic.state_dict().items()}
    trainer.run()
    log = [json.loads(line) for line in
           (tmp_path / f"run-{passes}-{warm_start_gated}" / "log.jsonl").read_text().splitlines()]
    moved = {name: any(not (v == ref[k]).all() for k, v in module.state_dict().items())
             for name, module, ref in (("generator", trainer.learner.generator, gen0),
                                       ("critic", trainer.learner.critic, critic0))}
    return calls, log, moved


@pytest.mark.slow
def test_the_gate_holds_the_generator_until_the_check_passes(tmp_path, monkeypatch):
    calls, log, moved = gated_run(tmp_path, False, monkeypatch)
    assert calls and all(c % TINY_COUNTERFACTUAL["check_every"] == 0 for c in calls)
    assert moved == dict(generator=False, critic=True)
    assert all(r["generator_loss"] is None for r in log) and log[-1]["generator_gated"]
    assert all(r["warm_start_loss"] is None for r in log)
    calls, log, moved = gated_run(tmp_path, True, monkeypatch)
    assert moved == dict(generator=True, critic=True)
    assert any(r["generator_loss"] is not None for r in log) and not log[-1]["generator_gated"]
    assert log[-1]["critic_check"]["passes"]


@pytest.mark.slow
def test_a_gated_generator_goes_on_with_its_warm_start_where_asked(tmp_path, monkeypatch):
    # Past warm-up with the gate shut: the generator moves, by the warm start's steps alone.
    calls, log, moved = gated_run(tmp_path, False, monkeypatch, warm_start_gated=True)
    assert moved == dict(generator=True, critic=True)
    assert all(r["generator_loss"] is None for r in log) and log[-1]["generator_gated"]
    assert any(r["warm_start_loss"] is not None for r in log)
    # Once the gate opens (at the first check), the game's steps.
    calls, log, moved = gated_run(tmp_path, True, monkeypatch, warm_start_gated=True)
    assert any(r["generator_loss"] is not None for r in log) and not log[-1]["generator_gated"]


@pytest.mark.slow
def test_a_counterfactual_run_checks_its_critic_and_repeats_per_seed(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from leader.learning.checkpoint import load_checkpoint

    runs = []
    for name in ("a", "b"):
        config = train_mod.TrainConfig(**{**TINY_COUNTERFACTUAL, "total_steps": 60, "out": str(tmp_path / name)})
        runs.append(train_mod.train(config))
    assert runs[0] == {**runs[1], "train_seconds": runs[0]["train_seconds"]}
    counters = runs[0]
    assert counters["env_steps"] == 60 and counters["plans"] > 60 and counters["heldout_groups"] > 2
    check = counters["critic_check"]
    assert check["groups"] >= 2 and check["val_loss"] >= 0 and -1 <= check["corr"] <= 1
    (ta, ma), (tb, mb) = (load_checkpoint(tmp_path / n / "last.pt") for n in ("a", "b"))
    assert ma["replay"]["replay.size"] + ma["counters"]["heldout_groups"] == 60
    assert ma["cf_replay"]["cf_replay.size"] > 0 and ma["heldout"]["heldout.size"] > 0
    for key in ta:
        assert (ta[key] == tb[key]).all(), key
    log = [json.loads(line) for line in (tmp_path / "a" / "log.jsonl").read_text().splitlines()]
    assert log[-1]["critic_check"] == check
    assert any(r["plans_per_decision"] is not None and r["plans_per_decision"] > 1 for r in log)
    events = EventAccumulator(str(tmp_path / "a" / "tb")).Reload()
    assert {"critic_check/corr", "critic_check/sign", "critic_check/groups", "critic_check/val_loss"} <= \
        set(events.Tags()["scalars"])


def test_options_of_counterfactual_runs(tmp_path):
    with pytest.raises(ValueError, match="gate_generator needs"):
        train_mod.TrainConfig(counterfactual_every=0)
    with pytest.raises(ValueError, match="counterfactual_q"):
        train_mod.TrainConfig(counterfactual_q="uniform,oracle")
    assert train_mod.TrainConfig(counterfactual_every=0, gate_generator=False).counterfactual_every == 0
    # a run saved before these options resumes without them
    run = tmp_path / "old"
    run.mkdir()
    old = {k: v for k, v in train_mod.TrainConfig().__dict__.items()
           if k not in train_mod.BEFORE_COUNTERFACTUALS and not k.startswith(("counterfactual", "holdout", "check",
                                                                              "gate"))}
    (run / "config.json").write_text(json.dumps(old))
    resumed = train_mod.resolve_config({"resume": True, "out": str(run)})
    assert resumed.counterfactual_every == 0 and not resumed.gate_generator
