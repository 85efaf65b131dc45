"""Recurrent SAC: gradient routing (embedder trained by Q1 only), masking, replay, determinism."""

import math

import numpy as np
import pytest
import torch

from gymnasium import spaces

from endoarch.rl import SAC, Episode, EpisodeReplay, TrainConfig
from endoarch.rl.networks import SquashedGaussianPolicy

EMBEDDERS = ["lstm", "ff", "none"]
OBS_SPACE = spaces.Box(-1.0, 1.0, shape=(16,), dtype=np.float32)
ACT_SPACE = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


def _sac(embedder, **kw):
    return SAC(TrainConfig(embedder=embedder, embed_dim=12, hidden=[16, 16], **kw), OBS_SPACE, ACT_SPACE)


def _replay(seed=0, n=12, T=(5, 30)):
    rng = np.random.default_rng(seed)
    rep = EpisodeReplay(100, 16, 2)
    for i in range(n):
        t = int(rng.integers(*T))
        rep.add(Episode(rng.uniform(-1, 1, (t + 1, 16)), rng.uniform(-1, 1, (t, 2)),
                        rng.normal(size=t), terminated=bool(i % 3 == 0)))
    return rep


def _params(module):
    return [p.detach().clone() for p in module.parameters()]


def _same(a, b):
    return all(torch.equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("embedder", ["lstm", "ff"])
def test_embedder_parameters_belong_to_the_q1_optimizer_alone(embedder):
    torch.manual_seed(0)
    sac = _sac(embedder)
    emb = {id(p) for p in sac.embedder.parameters()}
    assert emb
    owned = {name: {id(p) for g in opt.param_groups for p in g["params"]} for name, opt in sac.optimizers.items()}
    assert emb <= owned["q1"]
    for name in ("q2", "policy", "alpha"):
        assert not emb & owned[name], f"embedder parameters found in the {name} optimizer"


@pytest.mark.parametrize("embedder", ["lstm", "ff"])
@pytest.mark.parametrize("losses", [("q2",), ("policy",), ("alpha",), ("q2", "policy", "alpha")])
def test_updates_without_q1_leave_the_embedder_bit_identical(embedder, losses):
    torch.manual_seed(0)
    sac = _sac(embedder)
    batch = _replay().sample(np.random.default_rng(1), 8, "episodes")
    before_emb, before_pol, before_q2 = _params(sac.embedder), _params(sac.policy), _params(sac.q2)
    for _ in range(3):
        sac.update(batch, losses=losses)
    assert _same(before_emb, _params(sac.embedder))
    # ... while the losses that did run really changed their own networks
    if "q2" in losses:
        assert not _same(before_q2, _params(sac.q2))
    if "policy" in losses:
        assert not _same(before_pol, _params(sac.policy))


@pytest.mark.parametrize("embedder", ["lstm", "ff"])
def test_q1_update_trains_the_embedder(embedder):
    torch.manual_seed(0)
    sac = _sac(embedder)
    batch = _replay().sample(np.random.default_rng(1), 8, "episodes")
    before = _params(sac.embedder)
    sac.update(batch, losses=("q1",))
    assert not _same(before, _params(sac.embedder))


def test_replay_masks_padding_and_terminal_flags():
    rep = EpisodeReplay(10, 16, 2)
    rng = np.random.default_rng(0)
    rep.add(Episode(rng.uniform(-1, 1, (4, 16)), np.ones((3, 2)), np.ones(3), terminated=True))
    rep.add(Episode(rng.uniform(-1, 1, (8, 16)), np.ones((7, 2)), np.ones(7), terminated=False))
    b = rep.sample(np.random.default_rng(0), 16, "episodes")
    assert b["obs"].shape[1] == b["actions"].shape[1] + 1 == 8
    for k in range(16):
        n = int(b["mask"][k].sum())
        assert n in (3, 7)
        assert np.all(b["mask"][k, :n] == 1) and np.all(b["mask"][k, n:] == 0)
        assert np.all(b["rewards"][k, n:] == 0)
        # terminal only at the last step of the terminated episode; truncation bootstraps
        assert b["done"][k].sum() == (1.0 if n == 3 else 0.0)
        if n == 3:
            assert b["done"][k, 2] == 1.0


def test_replay_windows_burn_in_gets_no_loss():
    rep = EpisodeReplay(10, 16, 2)
    T = 50
    obs = np.zeros((T + 1, 16), np.float32)
    obs[:, 0] = np.arange(T + 1)  # step index, to locate each window
    rep.add(Episode(obs, np.zeros((T, 2)), np.zeros(T), terminated=True))
    b = rep.sample(np.random.default_rng(3), 64, "windows", window=8, burn_in=5)
    for k in range(64):
        begin = int(b["obs"][k, 0, 0])
        loss_steps = np.flatnonzero(b["mask"][k])
        start = begin + int(loss_steps[0])
        assert start - begin == min(5, start)            # burn-in prefix of up to 5 steps
        assert len(loss_steps) == min(8, T - start)      # window of 8 loss steps (or to the end)
        assert np.all(np.diff(loss_steps) == 1)
        ends_episode = start + len(loss_steps) == T
        assert b["done"][k].sum() == float(ends_episode)
    assert rep.steps == T


def test_replay_fifo_capacity_and_state_round_trip():
    rep = _replay(n=12)
    small = EpisodeReplay(5, 16, 2)
    for ep in rep.episodes:
        small.add(ep)
    assert len(small) == 5 and small.steps == sum(len(e) for e in list(rep.episodes)[-5:])
    copy = EpisodeReplay(5, 16, 2)
    copy.load_state(small.state())
    for a, b in zip(small.episodes, copy.episodes):
        assert np.array_equal(a.obs, b.obs) and np.array_equal(a.actions, b.actions)
        assert a.terminated == b.terminated
    last2 = EpisodeReplay(5, 16, 2)
    last2.load_state(small.state(last=2))
    assert len(last2) == 2 and np.array_equal(last2.episodes[-1].obs, small.episodes[-1].obs)


def test_replay_rejects_bad_episodes():
    with pytest.raises(ValueError, match="T \\+ 1 observations"):
        Episode(np.zeros((3, 16)), np.zeros((3, 2)), np.zeros(3), False)
    rep = EpisodeReplay(3, 16, 2)
    with pytest.raises(ValueError, match="dims"):
        rep.add(Episode(np.zeros((3, 15)), np.zeros((2, 2)), np.zeros(2), False))
    with pytest.raises(RuntimeError, match="empty"):
        rep.sample(np.random.default_rng(0), 2)


@pytest.mark.parametrize("embedder", EMBEDDERS)
def test_padded_steps_contribute_nothing(embedder):
    """Garbage in the padded part of a batch changes neither the losses nor the new weights."""
    batch = _replay().sample(np.random.default_rng(2), 8, "episodes")
    dirty = {k: v.copy() for k, v in batch.items()}
    pad = dirty["mask"] == 0
    assert pad.any()
    rng = np.random.default_rng(5)
    dirty["actions"][pad] = rng.uniform(-1, 1, (pad.sum(), 2))
    dirty["rewards"][pad] = rng.normal(size=pad.sum()) * 100
    # padded observations after each sequence's end (the obs at index n is the real final one)
    for k in range(8):
        n = int(batch["mask"][k].sum())
        dirty["obs"][k, n + 1:] = rng.uniform(-1, 1, dirty["obs"][k, n + 1:].shape)
    results = []
    for b in (batch, dirty):
        torch.manual_seed(0)
        sac = _sac(embedder)
        torch.manual_seed(1)
        out = sac.update(b)
        results.append((out, [p.detach().clone() for p in sac.actor.parameters()] + _params(sac.q1)))
    for k in ("q1_loss", "q2_loss", "policy_loss"):
        assert results[0][0][k] == pytest.approx(results[1][0][k], rel=1e-5, abs=1e-7)
    for a, b in zip(results[0][1], results[1][1]):
        assert torch.allclose(a, b, atol=1e-6)


@pytest.mark.parametrize("embedder", EMBEDDERS)
def test_seeded_update_is_deterministic(embedder):
    outs = []
    for _ in range(2):
        torch.manual_seed(7)
        sac = _sac(embedder)
        rng = np.random.default_rng(3)
        rep = _replay(seed=4)
        for _ in range(3):
            losses = sac.update(rep.sample(rng, 8, "windows", window=6, burn_in=3))
        outs.append((losses, [p.detach().clone() for p in sac.actor.parameters()]))
    assert outs[0][0] == outs[1][0]
    assert _same(outs[0][1], outs[1][1])


def test_squashed_gaussian_log_prob_matches_change_of_variables():
    """log pi(a) of the tanh-squashed Gaussian against torch.distributions' own transform."""
    torch.manual_seed(0)
    pol = SquashedGaussianPolicy(5, 2, [8])
    z = torch.randn(64, 5)
    torch.manual_seed(1)
    a, logp = pol(z)
    h = pol.body(z)
    mean, log_std = pol.mean(h), pol.log_std(h).clamp(-20, 2)
    dist = torch.distributions.TransformedDistribution(
        torch.distributions.Normal(mean, log_std.exp()), [torch.distributions.TanhTransform(cache_size=1)])
    u = torch.atanh(a.clamp(-1 + 1e-6, 1 - 1e-6))
    ref = torch.distributions.Normal(mean, log_std.exp()).log_prob(u).sum(-1) - \
        torch.log1p(-torch.tanh(u) ** 2 + 1e-12).sum(-1)
    ok = a.abs().max(-1).values < 0.999  # away from saturation, where atanh is ill-conditioned
    assert ok.sum() > 30
    assert torch.allclose(logp[ok], ref[ok], atol=1e-3)
    assert torch.allclose(logp[ok], dist.log_prob(a).sum(-1)[ok], atol=1e-3)
    det, _ = pol(z, deterministic=True)
    assert torch.allclose(det, torch.tanh(mean))


def test_log_std_is_clamped():
    pol = SquashedGaussianPolicy(3, 2, [4])
    with torch.no_grad():
        pol.log_std.bias.fill_(50.0)
    _, logp = pol(torch.zeros(10, 3))
    assert torch.all(torch.isfinite(logp))
    # with std = e^2 the log-density of u is bounded below by the clamp: no -inf/NaN
    assert math.isfinite(logp.detach().mean().item())


def test_temperature_moves_towards_target_entropy():
    """Entropy far above the target (-2): the temperature must fall."""
    torch.manual_seed(0)
    sac = _sac("none", init_temperature=1.0, lr=1e-2)
    batch = _replay().sample(np.random.default_rng(0), 8, "episodes")
    a0 = sac.alpha
    for _ in range(20):
        out = sac.update(batch, losses=("alpha",))
    assert out["entropy"] > -2.0
    assert sac.alpha < a0


@pytest.mark.parametrize("embedder", EMBEDDERS)
def test_networks_take_their_sizes_from_the_spaces(embedder):
    """Spaces of 5-vector observations and 3 actions: the embedder reads 5 inputs, the policy
    gives 3 actions, the critics read the embedding and 3 actions, and an update runs."""
    obs_space, act_space = spaces.Box(-1, 1, (5,), np.float32), spaces.Box(-1, 1, (3,), np.float32)
    torch.manual_seed(0)
    sac = SAC(TrainConfig(embedder=embedder, embed_dim=6, hidden=[8]), obs_space, act_space)
    emb = sac.embedder
    inputs = {"lstm": lambda: emb.lstm.input_size, "ff": lambda: emb.net[0].in_features,
              "none": lambda: emb.out_dim}[embedder]()
    assert inputs == 5
    assert sac.policy.mean.out_features == 3
    assert sac.q1.net[0].in_features == sac.q2.net[0].in_features == emb.out_dim + 3
    a, _ = sac.actor.act(np.zeros(5, np.float32), None, deterministic=False)
    assert a.shape == (3,)
    rng = np.random.default_rng(0)
    rep = EpisodeReplay(10, 5, 3)
    for t in (4, 7):
        rep.add(Episode(rng.uniform(-1, 1, (t + 1, 5)), rng.uniform(-1, 1, (t, 3)), rng.normal(size=t), False))
    out = sac.update(rep.sample(rng, 2, "episodes"))
    assert all(math.isfinite(v) for v in out.values())


def test_spaces_that_are_not_flat_vectors_are_refused():
    cfg = TrainConfig(embedder="ff", embed_dim=6, hidden=[8])
    with pytest.raises(ValueError, match="observation_space must be a 1-D space"):
        SAC(cfg, spaces.Box(-1, 1, (4, 4), np.float32), ACT_SPACE)
    with pytest.raises(ValueError, match="action_space must be a 1-D space.*Discrete"):
        SAC(cfg, OBS_SPACE, spaces.Discrete(3))


@pytest.mark.parametrize("reward, bound", [(50.0, 2.0), (-50.0, -1.0)])
def test_q_target_range_bounds_every_td_target(reward, bound):
    # Rewards far beyond the bounds put every unbounded target near the reward itself; bounded,
    # each target is the bound, so their mean is the bound exactly.
    rep = EpisodeReplay(100, 16, 2)
    rng = np.random.default_rng(0)
    for _ in range(6):
        rep.add(Episode(rng.uniform(-1, 1, (9, 16)), rng.uniform(-1, 1, (8, 2)), np.full(8, reward), terminated=False))
    for q_range, expect in ((None, None), ([-1.0, 2.0], bound)):
        torch.manual_seed(0)
        out = _sac("ff", q_target_range=q_range).update(rep.sample(np.random.default_rng(1), 4, "episodes"))
        if expect is None:
            assert abs(out["q_mean"] - reward) < 0.3 * abs(reward) and "q_target_clipped" not in out
        else:
            assert out["q_mean"] == expect and out["q_target_clipped"] == 1.0
    # bounds wide of every target: nothing clipped, the targets as without bounds
    torch.manual_seed(0)
    wide = _sac("ff", q_target_range=[-1e3, 1e3]).update(rep.sample(np.random.default_rng(1), 4, "episodes"))
    torch.manual_seed(0)
    free = _sac("ff").update(rep.sample(np.random.default_rng(1), 4, "episodes"))
    assert wide["q_target_clipped"] == 0.0 and wide["q_mean"] == free["q_mean"]


@pytest.mark.parametrize("bad", [[1.0, 0.0], [2.0, 2.0], [0.0], [0.0, 1.0, 2.0], ["a", 1.0], [0.0, math.inf]])
def test_q_target_range_must_be_two_increasing_numbers(bad):
    with pytest.raises(ValueError, match="q_target_range"):
        TrainConfig(q_target_range=bad).validate()
