"""Planner actors: samples with GRU states; local processes and Ray give what the in-process actor gives."""

import copy
import csv

import numpy as np
import pytest
import torch

from leader.learning import actors as actors_mod
from leader.learning import train as train_mod
from leader.learning.learner import Learner, LearnerConfig
from leader.learning.networks import NetConfig

NET = NetConfig(hidden=16, generator_layers=2, critic_layers=2, noise_dim=4)
SPEC = actors_mod.ActorSpec(maps=("straight",), split="train", trials=5, max_episode_steps=8, net=NET, seed=5)


def weights(seed=0):
    learner = Learner(NET, LearnerConfig(), seed=seed)
    return {f"{name}.{k}": v.numpy().copy() for name, m in (("generator", learner.generator),
                                                           ("critic", learner.critic))
            for k, v in m.state_dict().items()}


def test_actor_samples_carry_the_gru_states():
    w = weights()
    actor = actors_mod.PlannerActor(SPEC, 0)
    res = actor.run(num_steps=20, warmup=False, weights=w, version=3)
    assert res.steps == 8 and res.at_boundary and len(res.episodes) == 1 and res.version == 3
    s = res.samples
    assert s["b"].shape == (8, NET.b_dim) and s["z"].shape == (8, NET.z_dim) and s["q"].shape == (8, 20, 6)
    assert np.all(s["q"][~s["mask"]] == 0.0)
    # each sample holds the state its step started from: zeros first, then the networks' own history
    assert np.all(s["h_gen"][0] == 0) and np.all(s["h_critic"][0] == 0)
    assert np.any(s["h_gen"][1] != 0) and np.any(s["h_critic"][1] != 0)
    gen = actor.generator
    h = gen.initial_state()
    eps = torch.randn(1, NET.noise_dim, generator=torch.Generator().manual_seed(actor.learned._seed))
    _, h = gen(torch.from_numpy(s["b"][:1]), torch.from_numpy(s["z"][:1]), eps, torch.from_numpy(s["mask"][:1]), h)
    np.testing.assert_allclose(s["h_gen"][1], h[0].detach().numpy(), rtol=1e-5, atol=1e-6)
    c = actor.critic
    _, hc = c(torch.from_numpy(s["b"][:1]), torch.from_numpy(s["z"][:1]), torch.from_numpy(s["q"][:1]),
              c.initial_state())
    np.testing.assert_allclose(s["h_critic"][1], hc[0].detach().numpy(), rtol=1e-5, atol=1e-6)
    # warm-up plans with uniform q
    res = actor.run(num_steps=3, warmup=True)
    q, mask = res.samples["q"], res.samples["mask"]
    counts = mask.sum(-1, keepdims=True)
    np.testing.assert_allclose(q, np.where(mask, 1.0 / np.maximum(counts, 1), 0.0), rtol=1e-6)
    assert res.episodes == [] and not res.at_boundary


def run_backend(backend, **kw):
    w = weights()
    for i in range(2):
        backend.submit(i, num_steps=5, warmup=False, weights=w, version=0)
    results = []
    while len(results) < 2:
        results += backend.poll(timeout=5.0)
    backend.close()
    return {r.actor: r for r in results}


@pytest.mark.slow
def test_process_actors_give_what_the_in_process_actors_give():
    local = run_backend(actors_mod.InProcessActors(SPEC, 2, [0, 4]))
    procs = run_backend(actors_mod.ProcessActors(SPEC, 2, [0, 4]))
    for i in range(2):
        assert procs[i].steps == local[i].steps == 5
        for k in local[i].samples:
            np.testing.assert_array_equal(procs[i].samples[k], local[i].samples[k], err_msg=k)
    # actors draw different episodes
    assert not np.array_equal(local[0].samples["z"], local[1].samples["z"])


def test_a_failing_actor_process_is_reported():
    bad = actors_mod.ActorSpec(maps=("no-such-map",), split="train", trials=5, max_episode_steps=8, net=NET,
                               seed=5)
    backend = actors_mod.ProcessActors(bad, 1, [0])
    backend.submit(0, num_steps=1, warmup=True)
    with pytest.raises(actors_mod.ActorError, match="actor 0 failed"):
        for _ in range(60):
            backend.poll(timeout=2.0)
    backend.close()


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one local Ray cluster at a time
def test_ray_backend_trains_with_two_actors(tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        config = train_mod.TrainConfig(backend="ray", actors=2, maps="straight", max_episode_steps=8, trials=5,
                                       hidden=16, generator_layers=2, critic_layers=2, noise_dim=4,
                                       warmup_steps=8, batch=4, buffer_size=100, chunk_steps=4, weights_every=2,
                                       total_steps=32, quiet=True, out=str(tmp_path / "run"))
        counters = train_mod.train(config)
    finally:
        ray.shutdown()
    assert counters["env_steps"] >= 32 and counters["updates"] > 0
    with open(tmp_path / "run" / "curves.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["actor"] for r in rows} == {"0", "1"}


CF_SPEC = actors_mod.ActorSpec(maps=("straight",), split="train", trials=5, max_episode_steps=12, net=NET, seed=5,
                               counterfactual_every=3, alternatives=("uniform", "generator", "ttc", "resample", "mix"),
                               holdout_every=2)


def test_counterfactual_replanning_is_reproducible_bit_for_bit():
    """From the planner's stream as it was before the real plan, the real q gives the real V-hat and action
    exactly, and any q gives the same answer twice."""
    from leader.attention import TTCAttention

    actor = actors_mod.PlannerActor(CF_SPEC, 0)
    actor.set_weights(weights(), 0)
    actor._start_episode(warmup=False)
    ep = actor.episode
    for _ in range(4):
        stream = copy.deepcopy(ep.plan_rng)
        before = copy.deepcopy(stream.bit_generator.state)
        rec = ep.step()
        again = actors_mod.replan(ep.planner, stream, rec, rec.q)
        assert again.value == rec.value and again.action == rec.action
        q = TTCAttention()(rec.belief, rec.obs)
        one, two = (actors_mod.replan(ep.planner, stream, rec, q) for _ in range(2))
        assert one.value == two.value and one.action == two.action
        assert stream.bit_generator.state == before  # each replan draws from a copy of its own


def test_counterfactual_samples_share_the_real_state_and_leave_the_episode_alone():
    w = weights()
    res = actors_mod.PlannerActor(CF_SPEC, 0).run(num_steps=12, warmup=False, weights=w, version=0)
    again = actors_mod.PlannerActor(CF_SPEC, 0).run(num_steps=12, warmup=False, weights=w, version=0)
    for part in ("samples", "counterfactual", "heldout"):
        for k, v in getattr(res, part).items():
            np.testing.assert_array_equal(v, getattr(again, part)[k], err_msg=f"{part}.{k}")
    cf, held = res.counterfactual, res.heldout
    assert res.steps == 12 and len(res.samples["value"]) + held["real"].sum() == 12
    assert res.plans == 12 + len(cf["value"]) + (~held["real"]).sum() and res.counterfactual_seconds > 0
    # decisions 0, 3, 6, 9 planned again; one of every two such groups held out (an offset per episode)
    assert held["real"].sum() == 2 and len(cf["value"]) > 0
    # every alternative is the state of a real row with another q
    real_rows = {r.tobytes(): i for i, r in enumerate(res.samples["z"])}
    for j in range(len(cf["value"])):
        i = real_rows[cf["z"][j].tobytes()]
        for k in ("b", "mask", "h_gen", "h_critic"):
            np.testing.assert_array_equal(cf[k][j], res.samples[k][i])
        assert not np.array_equal(cf["q"][j], res.samples["q"][i])
        assert np.all(cf["q"][j][~cf["mask"][j]] == 0.0)
        # and carries that real row's plan, for the critic's paired loss
        np.testing.assert_array_equal(cf["q_real"][j], res.samples["q"][i])
        assert cf["value_real"][j] == res.samples["value"][i]
    # the decisions taken are those of an actor without counterfactuals
    plain = actors_mod.PlannerActor(SPEC_12, 0).run(num_steps=12, warmup=False, weights=w, version=0)
    taken = {z.tobytes(): (q.tobytes(), v) for part in (res.samples, {k: v[held["real"]] for k, v in held.items()})
             for z, q, v in zip(part["z"], part["q"], part["value"])}
    assert taken == {z.tobytes(): (q.tobytes(), v) for z, q, v in
                     zip(plain.samples["z"], plain.samples["q"], plain.samples["value"])}


SPEC_12 = actors_mod.ActorSpec(maps=("straight",), split="train", trials=5, max_episode_steps=12, net=NET, seed=5)


@pytest.mark.slow
def test_held_out_groups_planned_several_times_read_the_mean_and_leave_the_rest_alone():
    import dataclasses

    w = weights()
    one = actors_mod.PlannerActor(CF_SPEC, 0).run(num_steps=12, warmup=False, weights=w, version=0)
    spec3 = dataclasses.replace(CF_SPEC, holdout_replans=3)
    actor = actors_mod.PlannerActor(spec3, 0)
    three = actor.run(num_steps=12, warmup=False, weights=w, version=0)
    again = actors_mod.PlannerActor(spec3, 0).run(num_steps=12, warmup=False, weights=w, version=0)
    for k, v in three.heldout.items():
        np.testing.assert_array_equal(v, again.heldout[k], err_msg=k)   # reproducible
    for part in ("samples", "counterfactual"):                          # the rest as with one search
        for k, v in getattr(one, part).items():
            np.testing.assert_array_equal(v, getattr(three, part)[k], err_msg=f"{part}.{k}")
    h1, h3 = one.heldout, three.heldout
    for k in ("b", "z", "q", "group", "real"):
        np.testing.assert_array_equal(h1[k], h3[k], err_msg=k)
    assert not np.array_equal(h1["value"], h3["value"])
    assert three.plans == one.plans + 2 * len(h3["value"])
    # each value is the mean of the row's own search and two searches from the documented streams,
    # the same two for every q of a decision: rebuild the first group's from its decision
    ep = actors_mod.PlannerActor(spec3, 0)
    ep.set_weights(w, 0)
    ep._start_episode(warmup=False)
    rows = {z.tobytes(): i for i, z in enumerate(h3["z"])}
    for t in range(12):
        rec = ep.episode.step()
        z = actors_mod.encode_obs(rec.obs).tobytes()
        if z in rows:
            group = h3["group"][rows[z]]
            searches = {}
            for i in np.flatnonzero(h3["group"] == group):
                q = h3["q"][i].astype(np.float64) if not h3["real"][i] else rec.q
                extra = [ep.episode.planner.plan(rec.obs, rec.belief, q, np.random.default_rng(
                    np.random.SeedSequence([ep._replan_seed, t, r]))).value for r in (1, 2)]
                assert h3["value"][i] == pytest.approx((h1["value"][i] + sum(extra)) / 3, rel=1e-5)
                searches[i] = np.array([h1["value"][i], *extra])
            # the critic check's ceiling: each row's spread of its difference from the real row, search by search
            real_row = next(i for i in searches if h3["real"][i])
            for i, v in searches.items():
                assert h3["diff_var"][i] == pytest.approx(np.var(v - searches[real_row], ddof=1), rel=1e-4, abs=1e-6)
            assert np.isnan(h1["diff_var"]).all()
            break
    else:
        raise AssertionError("no held-out decision in 12 steps")
    with pytest.raises(ValueError, match="holdout_replans"):
        dataclasses.replace(CF_SPEC, holdout_replans=0)


def test_actors_drive_the_crowd_settings_merged_onto_the_routes():
    """--crowd reaches every actor's world: the settings given on top of the route's own table, the rest
    as the route has them."""
    import dataclasses

    actor = actors_mod.PlannerActor(dataclasses.replace(SPEC, crowd=(("p_inattentive", 1.0), ("num_bikes", 3))), 0)
    actor.run(num_steps=1, warmup=True, weights=weights(), version=0)
    crowd = actor.episode.sim.crowd
    plain = actors_mod.PlannerActor(SPEC, 0)
    plain.run(num_steps=1, warmup=True, weights=weights(), version=0)
    assert (crowd.p_inattentive, crowd.num_bikes) == (1.0, 3)
    assert plain.episode.sim.crowd.p_inattentive != 1.0
    assert dataclasses.replace(crowd, p_inattentive=plain.episode.sim.crowd.p_inattentive,
                               num_bikes=plain.episode.sim.crowd.num_bikes) == plain.episode.sim.crowd


def test_train_config_reads_its_crowd_option():
    assert train_mod.TrainConfig().crowd_overrides == ()
    stress = train_mod.TrainConfig(crowd="stress").crowd_overrides
    assert dict(stress) == {"p_inattentive": 0.3, "p_cut_in": 0.3, "p_nonyielding": 0.3, "p_cross": 0.3}
    assert train_mod.TrainConfig(crowd="p_cross=0.5, num_cars=40").crowd_overrides == (("num_cars", 40),
                                                                                        ("p_cross", 0.5))
    for bad, words in (("p_crossing=0.5", "unknown crowd setting 'p_crossing'"), ("p_cross", "not NAME=VALUE"),
                       ("p_cross=lots", "not a number"), ("p_cross=1.5", "p_cross must be in [0, 1]")):
        with pytest.raises(ValueError, match="--crowd") as err:
            train_mod.TrainConfig(crowd=bad)
        assert words in str(err.value)


def test_actors_plan_with_the_light_rollouts_when_asked():
    import dataclasses

    for light in (False, True):
        actor = actors_mod.PlannerActor(dataclasses.replace(SPEC, light_rollouts=light), 0)
        actor.run(num_steps=1, warmup=True, weights=weights(), version=0)
        assert actor.episode.planner.light_rollouts is light
    assert train_mod.LEGACY["light_rollouts"] is False  # runs saved before it planned with the full model
