"""Fitting the belief: a fork it cannot see yet, widths recovered from known noise, the natural prior, mixing,
and the fit command."""

import json
import math

import numpy as np
import pytest

from leader.belief import BeliefConfig, IntentionBelief, start_distribution
from leader.evaluation.belief_fit import Step, fit_belief, replay, residuals
from leader.observation import CAR

DT = 1.0 / 3.0


def _fork_pose(s: float, branch: int, split: float = 20.0, angle: float = math.radians(30)) -> np.ndarray:
    """Pose at arc length s on a fork: both branches run along +x up to ``split``, then branch 1 turns left."""
    if s <= split or branch == 0:
        return np.array([s, 0.0, 0.0])
    d = s - split
    return np.array([split + d * math.cos(angle), d * math.sin(angle), angle])


def test_a_fork_keeps_the_prior_until_the_split_then_converges():
    rng = np.random.default_rng(4)
    prior = np.array([0.7, 0.3, 0.0])
    valid = np.array([[True, True, False]])
    belief = IntentionBelief(3, BeliefConfig(natural_prior=True, mix=0.02))
    v, s, truth = 5.0, 0.0, 1
    history = []
    for _ in range(24):
        observed = _fork_pose(s, truth)
        observed[:2] += rng.normal(0.0, 0.02, 2)
        b = belief.update([3], [0], valid, observed[None], prior=prior[None])
        history.append((s, b[0].copy()))
        # Each intention's prediction of the next pose: one step on its own branch.
        pred = np.array([[_fork_pose(s + v * DT, 0), _fork_pose(s + v * DT, 1), observed]])
        belief.predict([3], pred)
        s += v * DT
    before = [h for s_, h in history if s_ + v * DT <= 20.0]
    after = [h for s_, h in history if s_ > 26.0]
    assert len(before) >= 10 and len(after) >= 3
    for h in before:  # the two predictions coincide: nothing to learn, the prior stays
        np.testing.assert_allclose(h, [0.7, 0.3, 0.0], atol=1e-9)
    assert after[-1][1] > 0.95
    assert history[-1][1][1] > 0.95


def _synthetic_tracks(rng, sigma_position, sigma_heading, episodes=6, steps=40, agents=6):
    """Agents with two intentions whose one-step predictions differ by about the noise; truth + Gaussian noise."""
    tracks = []
    for _ in range(episodes):
        truth_k = rng.integers(0, 2, agents)
        pose = np.zeros((agents, 3))
        pose[:, 1] = np.arange(agents) * 10.0
        out = []
        for _ in range(steps):
            pred = np.repeat(pose[:, None, :], 2, axis=1).copy()
            pred[:, 0, 0] += 1.5  # intention 0: straight on
            pred[:, 1, 0] += 1.5 * math.cos(0.1)
            pred[:, 1, 1] += 1.5 * math.sin(0.1)
            pred[:, 1, 2] += math.radians(6.0)
            truth = np.zeros((agents, 2))
            truth[np.arange(agents), truth_k] = 1.0
            out.append(Step(ids=np.arange(agents), versions=np.zeros(agents, np.int64),
                            valid=np.ones((agents, 2), bool), pose=pose.copy(), prediction=pred,
                            prior=np.full((agents, 2), 0.5), kind=np.full(agents, CAR), truth=truth))
            nxt = pred[np.arange(agents), truth_k].copy()
            nxt[:, :2] += rng.normal(0.0, sigma_position, (agents, 2))
            nxt[:, 2] += rng.normal(0.0, sigma_heading, agents)
            pose = nxt
        tracks.append(out)
    return tracks


def test_the_fit_recovers_known_noise_widths():
    rng = np.random.default_rng(11)
    sp, sh = 0.2, math.radians(8.0)
    tracks = _synthetic_tracks(rng, sp, sh)
    r = residuals(tracks)["car"]
    # The truth's errors are the noise: 2-D Gaussian distance has RMS sqrt(2) sigma.
    assert r["position_rms"] == pytest.approx(math.sqrt(2) * sp, rel=0.08)
    assert r["heading_rms"] == pytest.approx(math.degrees(sh), rel=0.08)
    base = BeliefConfig(floor=1e-9, min_prob=0.0)
    best, table = fit_belief(tracks, base, dict(sigma_position=[0.1, 0.2, 0.4],
                                                sigma_heading=[math.radians(d) for d in (4.0, 8.0, 16.0)]))
    assert best.sigma_position == 0.2 and best.sigma_heading == pytest.approx(sh)
    assert len(table) == 9 and min(r["log_loss"] for r in table) == pytest.approx(replay(tracks, best).summary()["log_loss"])


def test_the_natural_prior_starts_and_restarts_a_belief():
    valid = np.array([True, True, True, False])
    np.testing.assert_allclose(start_distribution(valid, None), [1 / 3, 1 / 3, 1 / 3, 0])
    np.testing.assert_allclose(start_distribution(valid, np.array([2.0, 1.0, 1.0, 5.0])), [0.5, 0.25, 0.25, 0])
    # No mass on the valid ones: uniform.
    np.testing.assert_allclose(start_distribution(valid, np.array([0.0, 0.0, 0.0, 1.0])), [1 / 3, 1 / 3, 1 / 3, 0])
    prior = np.array([[0.8, 0.2, 0.0]])
    ok = np.array([[True, True, False]])
    on = IntentionBelief(3, BeliefConfig(natural_prior=True))
    np.testing.assert_allclose(on.update([1], [0], ok, np.zeros((1, 3)), prior=prior)[0], [0.8, 0.2, 0])
    # A new candidate set (version 5) restarts at its own prior.
    np.testing.assert_allclose(on.update([1], [5], ok, np.zeros((1, 3)), prior=np.array([[0.3, 0.7, 0.0]]))[0],
                               [0.3, 0.7, 0])
    off = IntentionBelief(3, BeliefConfig(natural_prior=False))
    np.testing.assert_allclose(off.update([1], [0], ok, np.zeros((1, 3)), prior=prior)[0], [0.5, 0.5, 0])


def test_mixing_bounds_the_belief_and_lets_it_recover():
    valid = np.array([[True, True]])
    pred = np.array([[[1.0, 0.0, 0.0], [0.0, 1.0, math.pi / 2]]])
    def run(mix, truths):
        b = IntentionBelief(2, BeliefConfig(mix=mix, floor=0.1))
        pose = np.zeros((1, 3))
        out = []
        for k in truths:
            out.append(b.update([1], [0], valid, pose)[0].copy())
            b.predict([1], pred + pose[:, None, :] * [1, 1, 0])
            pose = (pred + pose[:, None, :] * [1, 1, 0])[:, k]
        out.append(b.update([1], [0], valid, pose)[0].copy())
        return out
    # Twenty steps of intention 0, then the agent turns to intention 1 (a wrong turn of the model).
    plain, mixed = run(0.0, [0] * 20 + [1]), run(0.1, [0] * 20 + [1])
    # Without mixing the doubt shrinks to the floor; with it, it settles at a level set by the mix.
    assert plain[20][1] < 2e-4 and mixed[20][1] == pytest.approx(mixed[10][1], rel=1e-6) and mixed[20][1] > 2e-4
    # One step of the other intention: the mixed belief has turned, the plain one is still torn.
    assert mixed[-1][1] > 0.8 and plain[-1][1] < 0.05


def test_the_fit_command_writes_the_grid_and_picks_its_best(tmp_path, capsys, monkeypatch):
    from leader.evaluation import belief_fit
    from leader_cli.commands import eval as eval_cmd

    grid = dict(floor=(0.001, 0.2), mix=(0.0, 0.02))
    monkeypatch.setattr(belief_fit, "FIT_GRID", grid)
    rc = eval_cmd.main(["--diagnose", "belief-fit", "--split", "train", "--runs", "1", "--steps", "6", "--trials", "5",
                        "--maps", "magic", "--no-progress", "--out", str(tmp_path)])
    assert rc == 0
    saved = json.loads((tmp_path / "belief_fit.json").read_text())
    (report,) = saved["planners"]
    assert report["episodes"] == 1 and report["steps"] == 6 and len(report["grid"]) == 4
    best = min(report["grid"], key=lambda r: r["log_loss"])
    assert (report["best"]["floor"], report["best"]["mix"]) == (best["floor"], best["mix"])
    assert report["best_scores"]["log_loss"] == pytest.approx(best["log_loss"])
    assert report["base"] == dict(vars(BeliefConfig()))
    assert set(report["residuals"]) <= {"car", "bike", "pedestrian"}
    assert '"best_scores"' in capsys.readouterr().out
