"""EnsembleDQN: the same update as RegimeDQN.train, a clip per member, members independent of
their ensemble, and members that save as SB3 checkpoints."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import configure
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from intersection_adapt.agents.checkpoints import load_dqn
from intersection_adapt.agents.dqn import RegimeDQN, new_dqn
from intersection_adapt.agents.ensemble import (
    Batch,
    EnsembleDQN,
    StackedQ,
    StackedReplay,
)
from intersection_adapt.config import load_scenario
from intersection_adapt.run.vecenv import make_vec_env

SMOKE = load_scenario("smoke")


def _member(seed: int, regime: str = "random+expert", **overrides) -> RegimeDQN:
    model = new_dqn(make_vec_env(SMOKE), SMOKE, seed, stream="dqn_train", **overrides)
    model.set_regime(regime, SMOKE.rule.gap_px, SMOKE)
    return model


def _batches(n: int, k: int, seed: int = 0, reward_scale: float = 1.0) -> list[Batch]:
    """``n`` random replay batches for ``k`` members (64 transitions each)."""
    g = th.Generator().manual_seed(seed)
    d = 16
    out = []
    for _ in range(n):
        out.append(
            Batch(
                obs=th.rand(k, 64, d, generator=g) * 2 - 1,
                actions=th.randint(0, 2, (k, 64, 1), generator=g),
                next_obs=th.rand(k, 64, d, generator=g) * 2 - 1,
                rewards=(th.rand(k, 64, 1, generator=g) - 0.5) * reward_scale,
                dones=(th.rand(k, 64, 1, generator=g) < 0.1).float(),
            )
        )
    return out


def _weights(model: RegimeDQN) -> list[np.ndarray]:
    return [p.detach().numpy().copy() for p in model.q_net.parameters()]


def _stacked(ens: EnsembleDQN, k: int) -> list[np.ndarray]:
    """Member ``k``'s parameters in SB3's layout (weight ``(out, in)``, bias ``(out,)``)."""
    out = []
    for w, b in zip(ens.q.weights, ens.q.biases, strict=True):
        out += [w[k].numpy().copy(), b[k, :, 0].numpy().copy()]
    return out


def _double(scenario):
    import dataclasses

    return dataclasses.replace(scenario, dqn=dataclasses.replace(scenario.dqn, double=True))


@pytest.mark.parametrize(("fused", "double"), [(True, False), (False, False), (True, True)])
def test_one_member_takes_regime_dqns_update_step_for_step(fused, double, monkeypatch) -> None:
    """The same start weights and the same 10 batches: SB3's update (``RegimeDQN.train``) and
    member 1 of a 3-member ensemble end within 1e-5, with SB3's target or double DQN's."""
    if double:
        monkeypatch.setitem(globals(), "SMOKE", _double(SMOKE))
    models = [_member(s) for s in (0, 1, 2)]
    reference = _member(1)
    reference.fused_adam = fused
    assert reference.double is double and all(m.double is double for m in models)
    ens = EnsembleDQN(models, SMOKE, [0, 1, 2], "dqn_train")
    batches = _batches(10, 3)
    queue = [
        ReplayBufferSamples(b.obs[1], b.actions[1], b.next_obs[1], b.dones[1], b.rewards[1])
        for b in batches
    ]
    reference.replay_buffer.sample = lambda *a, **kw: queue.pop(0)
    reference.set_logger(configure(None, [""]))  # train() logs; learn() would set this up
    start = _weights(reference)
    for got, want in zip(_stacked(ens, 1), start, strict=True):
        np.testing.assert_array_equal(got, want)  # the stack holds the member's own weights
    reference.train(gradient_steps=10, batch_size=64)
    for b in batches:
        ens.update(b)
    after = _weights(reference)
    assert max(np.abs(a - s).max() for a, s in zip(after, start, strict=True)) > 1e-4  # it moved
    for got, want in zip(_stacked(ens, 1), after, strict=True):
        np.testing.assert_allclose(got, want, atol=1e-5, rtol=0)


def _autograd_gradient(model: RegimeDQN, batch: Batch, k: int) -> list[th.Tensor]:
    """Member ``k``'s SB3 loss gradient by autograd (Huber, the target network's max)."""
    net, target = model.q_net, model.q_net_target
    net.zero_grad()
    with th.no_grad():
        next_q = target(batch.next_obs[k]).max(dim=1, keepdim=True).values
        y = batch.rewards[k] + (1 - batch.dones[k]) * model.gamma * next_q
    q = net(batch.obs[k]).gather(1, batch.actions[k])
    th.nn.functional.smooth_l1_loss(q, y).backward()
    return [p.grad.clone() for p in net.parameters()]


def test_the_gradient_clip_is_per_member() -> None:
    """Member 2 sees observations a million times larger (the Huber loss bounds the gradient
    in the targets, not in the inputs): its gradient is autograd's, clipped to the norm
    (``torch.nn.utils.clip_grad_norm_``), and members 0 and 1 move exactly as they do beside
    an ordinary member 2."""
    plain = EnsembleDQN([_member(s) for s in (0, 1, 2)], SMOKE, [0, 1, 2], "dqn_train")
    models = [_member(s) for s in (0, 1, 2)]
    huge = EnsembleDQN(models, SMOKE, [0, 1, 2], "dqn_train")
    (batch,) = _batches(1, 3)
    loud = Batch(batch.obs.clone(), batch.actions, batch.next_obs, batch.rewards, batch.dones)
    loud.obs[2] *= 1e6
    max_norm = SMOKE.dqn.max_grad_norm
    _autograd_gradient(models[2], loud, 2)  # before the update moves the weights
    th.nn.utils.clip_grad_norm_(models[2].q_net.parameters(), max_norm)
    want = [p.grad for p in models[2].q_net.parameters()]
    plain.update(batch)
    huge.update(loud)
    assert huge.grad_norms[2] > 1e4 * max_norm  # the loud member's gradient was huge
    grads = zip(huge.kernel.grads, want, strict=True)
    got = [th.from_numpy(g).reshape(w.shape) for g, w in grads]
    norm = float(th.sqrt(sum(g.square().sum() for g in got)))
    assert norm == pytest.approx(max_norm, rel=1e-4)
    for g, w in zip(got, want, strict=True):  # the last member's gradients stay in the scratch
        th.testing.assert_close(g, w, rtol=1e-4, atol=1e-7)
    np.testing.assert_array_equal(huge.grad_norms[:2], plain.grad_norms[:2])
    for k in (0, 1):
        for a, b in zip(_stacked(plain, k), _stacked(huge, k), strict=True):
            np.testing.assert_array_equal(a, b)  # the others' updates are unchanged


def test_a_member_learns_the_same_alone_and_in_an_ensemble() -> None:
    """Member seed 1 trained alone and as the second of three: its scenes, its draws and its
    updates are its own, so its weights, counters and outcomes agree."""
    steps = 600
    alone = EnsembleDQN([_member(1)], SMOKE, [1], "dqn_train")
    alone.learn(steps)
    three = EnsembleDQN([_member(s) for s in (0, 1, 2)], SMOKE, [0, 1, 2], "dqn_train")
    three.learn(steps)
    assert alone.n_updates[0] == three.n_updates[1] > 0
    assert alone.outcomes[0] == three.outcomes[1]
    np.testing.assert_array_equal(alone.episodes[0], three.episodes[1])
    for a, b in zip(_stacked(alone, 0), _stacked(three, 1), strict=True):
        np.testing.assert_array_equal(a, b)
    assert any(
        not np.allclose(a, b) for a, b in zip(_stacked(three, 0), _stacked(three, 1), strict=True)
    )  # and the members differ


def test_learning_follows_sb3s_schedule() -> None:
    """Counters after 600 transitions per member of 20 scenes: 30 VecEnv steps; updates from
    the first step past learning_starts (100), 5 per step; the target copied every 10 steps;
    epsilon on SB3's linear schedule."""
    member = _member(0, regime="policy")
    ens = EnsembleDQN([member], SMOKE, [0], "dqn_train")
    copies = []
    original = ens.target.copy_from
    ens.target.copy_from = lambda other, tau=1.0: (copies.append(ens.n_calls), original(other, tau))
    ens.learn(600)
    n, per_step = SMOKE.sim.n_envs, SMOKE.sim.n_envs // SMOKE.dqn.train_freq
    assert ens.num_timesteps == 600 and ens.n_calls == 600 // n
    first_training_step = SMOKE.dqn.learning_starts // n + 1  # num_timesteps > learning_starts
    assert ens.n_updates[0] == per_step * (600 // n - first_training_step + 1)
    assert copies == list(range(10, 31, 10))  # target_update_interval 200 // 20 scenes
    assert ens.exploration_rate[0] == SMOKE.dqn.exploration_final_eps  # past the fraction
    assert sum(sum(c.values()) for c in ens.outcomes[0].values()) == ens.episodes.sum() > 0


def test_members_differ_in_what_they_must_share_is_refused() -> None:
    with pytest.raises(ValueError, match="members differ in batch_size"):
        EnsembleDQN([_member(0), _member(1, batch_size=32)], SMOKE, [0, 1], "dqn_train")
    with pytest.raises(ValueError, match="one seed per member"):
        EnsembleDQN([_member(0)], SMOKE, [0, 1], "dqn_train")


def test_the_replay_is_uniform_over_each_members_own_transitions() -> None:
    replay = StackedReplay(k=2, capacity=5, obs_size=1)
    for t in range(3):  # 6 transitions of 2 scenes into 5 slots: the oldest is overwritten
        obs = np.array([[[t * 2], [t * 2 + 1]], [[100 + t * 2], [101 + t * 2]]], np.float32)
        z = np.zeros((2, 2))
        replay.add(obs, obs, z.astype(np.int64), z, z)
    assert replay.size == 5 and replay.pos == 1
    rngs = [np.random.default_rng(0), np.random.default_rng(1)]
    batch = replay.sample(400, rngs)
    assert set(batch.obs[0, :, 0].tolist()) == {1, 2, 3, 4, 5}
    assert set(batch.obs[1, :, 0].tolist()) == {101, 102, 103, 104, 105}


def test_a_synced_member_saves_and_loads_as_its_ensemble_member(tmp_path) -> None:
    ens = EnsembleDQN([_member(s) for s in (0, 1)], SMOKE, [0, 1], "dqn_train")
    ens.learn(400)
    models = ens.sync()
    path = tmp_path / "member1.zip"
    models[1].save(path)
    loaded = load_dqn(path, make_vec_env(SMOKE), cls=RegimeDQN)
    obs = ens.sim.observe().reshape(2, SMOKE.sim.n_envs, -1)
    with th.no_grad():
        q_stack = ens.q(th.from_numpy(obs))[1].numpy()
        q_loaded = loaded.q_net(th.from_numpy(obs[1])).numpy()
    np.testing.assert_allclose(q_loaded, q_stack, atol=1e-5, rtol=1e-5)
    assert loaded.num_timesteps == 400 and loaded._n_updates == int(ens.n_updates[1])
    state = loaded.policy.optimizer.state_dict()["state"]
    assert float(state[0]["step"]) == ens.n_updates[1]  # Adam's moments came along
    # and the stack rebuilt from the loaded member is the member
    for a, b in zip(StackedQ.of([loaded.q_net]).parameters(), ens.q.parameters(), strict=True):
        th.testing.assert_close(a[0], b[1].detach())


def test_epsilon_follows_sb3s_linear_schedule_after_each_step() -> None:
    """The rate the callback sees at a step is the schedule at the step before (SB3 updates it
    in ``_on_step``, after the callback); a fresh model starts at 0, as SB3's does."""
    cfg, n = SMOKE.dqn, SMOKE.sim.n_envs
    ens = EnsembleDQN([_member(0, regime="policy")], SMOKE, [0], "dqn_train")
    seen = []
    ens.learn(2000, callback=lambda e: seen.append(float(e.exploration_rate[0])))
    assert seen[0] == 0.0
    for step, rate in enumerate(seen[1:6], start=1):
        done = step * n / 2000  # the share of the budget behind the previous step
        want = (
            cfg.exploration_initial_eps
            + done
            * (cfg.exploration_final_eps - cfg.exploration_initial_eps)
            / cfg.exploration_fraction
        )
        assert rate == pytest.approx(want, abs=1e-12)


def test_loaded_bases_bring_their_adam_moments_and_close_step_counts_are_accepted() -> None:
    from intersection_adapt.agents.ensemble import EnsembleMismatch
    from intersection_adapt.run.adapt import load_base
    from intersection_adapt.run.train import CHECKPOINT_DIR

    path = CHECKPOINT_DIR / "dqn-gap80.zip"

    def loaded(seed, step=None):
        m = load_base("dqn", path, make_vec_env(SMOKE), SMOKE, seed)
        m.set_regime("policy", 120.0, SMOKE)
        if step is not None:
            for state in m.policy.optimizer.state.values():
                state["step"] = th.tensor(float(step))
        return m

    a, b = loaded(0), loaded(1, step=30_000)  # 14,750 and 30,000 updates: 0.999^t < 1e-6
    ens = EnsembleDQN([a, b], SMOKE, [0, 1], "adapt")
    first = ens.q.parameters()[0]
    want = a.policy.optimizer.state[next(iter(a.q_net.parameters()))]["exp_avg"]
    th.testing.assert_close(ens.adam.state[first]["exp_avg"][0], want)
    assert float(ens.adam.state[first]["step"]) == 14_750
    with pytest.raises(EnsembleMismatch, match="different numbers of Adam steps"):
        EnsembleDQN([loaded(0), loaded(1, step=2_000)], SMOKE, [0, 1], "adapt")
    with pytest.raises(EnsembleMismatch, match="Adam state or none"):
        EnsembleDQN([loaded(0), _member(1)], SMOKE, [0, 1], "adapt")
    other = loaded(1)
    other.policy.optimizer.param_groups[0]["lr"] = 1e-3
    with pytest.raises(EnsembleMismatch, match="optimisers differ in lr"):
        EnsembleDQN([loaded(0), other], SMOKE, [0, 1], "adapt")


def test_double_dqn_changes_the_target_and_polyak_moves_it_by_tau() -> None:
    """Double DQN's target is not SB3's (the update differs from the same start), and with
    ``tau`` 0.25 each target copy moves the target a quarter of the way to the online net."""
    import dataclasses

    batches = _batches(3, 1, reward_scale=50.0)
    plain = EnsembleDQN([_member(0)], SMOKE, [0], "dqn_train")
    double = _double(SMOKE)
    member = new_dqn(make_vec_env(double), double, 0, stream="dqn_train")
    member.set_regime("random+expert", double.rule.gap_px, double)
    twin = EnsembleDQN([member], double, [0], "dqn_train")
    assert twin.double and not plain.double
    for ens in (plain, twin):  # a target that ranks the actions the other way round
        ens.target.weights[-1].neg_()
        ens.target.biases[-1].neg_()
    for b in batches:
        plain.update(b), twin.update(b)
    assert any(
        not np.array_equal(a, b) for a, b in zip(_stacked(plain, 0), _stacked(twin, 0), strict=True)
    )
    soft = dataclasses.replace(SMOKE, dqn=dataclasses.replace(SMOKE.dqn, tau=0.25))
    m = new_dqn(make_vec_env(soft), soft, 0, stream="dqn_train")
    m.set_regime("random+expert", soft.rule.gap_px, soft)
    ens = EnsembleDQN([m], soft, [0], "dqn_train")
    ens.target.weights[0].zero_()
    before_q = ens.q.weights[0].clone()
    ens.target.copy_from(ens.q, ens.tau)
    th.testing.assert_close(ens.target.weights[0], 0.25 * before_q, atol=1e-7, rtol=0)
    assert m.tau == 0.25 and ens.tau == 0.25


def _with_dqn(scenario, **changes):
    import dataclasses

    return dataclasses.replace(scenario, dqn=dataclasses.replace(scenario.dqn, **changes))


def test_n_step_returns_are_sb3s_n_step_buffer_row_for_row() -> None:
    """The same transitions (3 scenes, episode ends, a buffer that has wrapped) stored in SB3's
    ``NStepReplayBuffer`` and in a ``StackedReplay``: every row's n-step reward, discount,
    next observation and done flag agree, the newest step bootstrapping as SB3's does."""
    from gymnasium import spaces
    from stable_baselines3.common.buffers import NStepReplayBuffer

    n, steps, cap_steps, d = 3, 23, 8, 4
    g = np.random.default_rng(0)
    sb3 = NStepReplayBuffer(
        cap_steps * n,
        spaces.Box(-1, 1, (d,), np.float32),
        spaces.Discrete(2),
        n_envs=n,
        n_steps=3,
        gamma=0.9,
    )
    ours = StackedReplay(1, cap_steps * n, d)
    for _ in range(steps):
        obs, nxt = g.random((n, d), np.float32), g.random((n, d), np.float32)
        act, rew = g.integers(0, 2, n), g.normal(size=n).astype(np.float32)
        done = (g.random(n) < 0.25).astype(np.float32)
        sb3.add(obs, nxt, act[:, None], rew, done, [{} for _ in range(n)])
        ours.add(obs[None], nxt[None], act[None], rew[None], done[None])
    assert sb3.full and ours.size == ours.capacity
    step_rows, scenes = np.meshgrid(np.arange(cap_steps), np.arange(n), indexing="ij")
    step_rows, scenes = step_rows.ravel(), scenes.ravel()
    np.random.seed(0)  # SB3 draws the scene of each sampled step with numpy's global generator
    drawn = np.random.randint(0, n, size=step_rows.shape)
    np.random.seed(0)
    want = sb3._get_samples(step_rows)
    got = ours.gather((step_rows * n + drawn)[None], n_steps=3, gamma=0.9)
    np.testing.assert_allclose(got.rewards[0].numpy(), want.rewards.numpy(), rtol=1e-6)
    np.testing.assert_array_equal(got.discounts[0].numpy(), want.discounts.numpy())
    np.testing.assert_array_equal(got.next_obs[0].numpy(), want.next_observations.numpy())
    np.testing.assert_array_equal(got.dones[0].numpy(), want.dones.numpy())
    assert len(np.unique(want.discounts.numpy())) == 3  # cut after 1, 2 and 3 steps all occur
    one = ours.gather((step_rows * n + drawn)[None])
    assert one.discounts is None and not np.array_equal(one.rewards.numpy(), got.rewards.numpy())


def test_n_step_targets_take_regime_dqns_update_with_its_discounts() -> None:
    """Batches with per-transition discounts (n-step returns): SB3's update (``RegimeDQN``
    reads ``data.discounts``) and the ensemble's end within 1e-5."""
    models = [_member(s) for s in (0, 1)]
    reference = _member(1)
    ens = EnsembleDQN(models, SMOKE, [0, 1], "dqn_train")
    batches = _batches(6, 2, reward_scale=20.0)
    g = th.Generator().manual_seed(3)
    for b in batches:
        b.discounts = 0.99 ** th.randint(1, 4, (2, 64, 1), generator=g).float()
    queue = [
        ReplayBufferSamples(
            b.obs[1], b.actions[1], b.next_obs[1], b.dones[1], b.rewards[1], b.discounts[1]
        )
        for b in batches
    ]
    reference.replay_buffer.sample = lambda *a, **kw: queue.pop(0)
    reference.set_logger(configure(None, [""]))
    reference.train(gradient_steps=6, batch_size=64)
    for b in batches:
        ens.update(b)
    for got, want in zip(_stacked(ens, 1), _weights(reference), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-5, rtol=0)


def test_a_dueling_head_is_autograds_dueling_network_and_saves_as_a_plain_layer(tmp_path) -> None:
    """A dueling head starts as the member's last layer; one update's gradients equal
    autograd's through ``V + A - mean A``; the saved member is a plain SB3 network giving
    the ensemble's Q-values."""
    duel = _with_dqn(SMOKE, dueling=True)
    m = new_dqn(make_vec_env(duel), duel, 0, stream="dqn_train")
    m.set_regime("random+expert", duel.rule.gap_px, duel)
    x = th.rand(1, 64, 16) * 2 - 1
    with th.no_grad():
        start = m.q_net(x[0])
    ens = EnsembleDQN([m], duel, [0], "dqn_train")
    th.testing.assert_close(ens.q(x)[0], start, atol=1e-6, rtol=1e-6)
    params = [p.detach().clone().requires_grad_() for p in ens.q.parameters()]
    (batch,) = _batches(1, 1, reward_scale=0.2)
    ens.update(batch)  # the kernel keeps the (last) member's clipped gradients

    def dueling(p, obs):
        w0, b0, wv, bv, wa, ba = p
        h = th.relu(th.bmm(obs, w0.transpose(1, 2)) + b0.transpose(1, 2))
        a = th.bmm(h, wa.transpose(1, 2)) + ba.transpose(1, 2)
        return th.bmm(h, wv.transpose(1, 2)) + bv.transpose(1, 2) + a - a.mean(2, keepdim=True)

    with th.no_grad():
        target = (
            batch.rewards
            + (1 - batch.dones)
            * 0.99
            * dueling([p.detach() for p in ens.target.parameters()], batch.next_obs)
            .max(2, keepdim=True)
            .values
        )
    loss = th.nn.functional.smooth_l1_loss(
        dueling(params, batch.obs).gather(2, batch.actions), target
    )
    loss.backward()
    th.nn.utils.clip_grad_norm_(params, SMOKE.dqn.max_grad_norm)
    for mine, theirs in zip(ens.kernel.heads, params, strict=True):
        th.testing.assert_close(th.from_numpy(mine)[None], theirs.grad, atol=1e-6, rtol=1e-5)
    assert params[3].grad.abs().sum() > 0 and params[5].grad.abs().sum() > 0
    moved = [not th.equal(a, b) for a, b in zip(ens.q.parameters(), params, strict=True)]
    assert all(moved)  # Adam moved every part; then it saves as a plain network
    path = tmp_path / "duel.zip"
    ens.sync()[0].save(path)
    loaded = load_dqn(path, make_vec_env(SMOKE), cls=RegimeDQN)
    assert [type(layer) for layer in loaded.q_net.q_net] == [type(layer) for layer in m.q_net.q_net]
    with th.no_grad():
        np.testing.assert_allclose(loaded.q_net(x[0]).numpy(), ens.q(x)[0].numpy(), atol=1e-5)


def test_evaluate_target_saves_the_averaged_network_and_the_sb3_loop_refuses_it() -> None:
    """With ``evaluate_target`` a member saves its target (the Polyak average) as its
    Q-network; the SB3 loop refuses the ensemble-only settings in one line."""
    from intersection_adapt.errors import UsageError

    soft = _with_dqn(SMOKE, tau=0.05, evaluate_target=True)
    m = new_dqn(make_vec_env(soft), soft, 0, stream="dqn_train")
    m.set_regime("random+expert", soft.rule.gap_px, soft)
    ens = EnsembleDQN([m], soft, [0], "dqn_train")
    assert ens.evaluated is ens.target
    ens.learn(800)
    (synced,) = ens.sync()
    online = StackedQ.of([synced.q_net])
    for a, b, c in zip(
        online.parameters(), ens.target.parameters(), ens.q.parameters(), strict=True
    ):
        th.testing.assert_close(a, b)
        assert not th.equal(b, c)  # the average is not the online network
    for changes in ({"dueling": True}, {"evaluate_target": True}):
        sc = _with_dqn(SMOKE, **changes)
        single = new_dqn(make_vec_env(sc), sc, 0, stream="dqn_train")
        single.set_regime("policy", sc.rule.gap_px, sc)
        with pytest.raises(UsageError, match="ensemble path only"):
            single.learn(100)


def test_the_demonstration_margin_is_autograds_dqfd_loss_on_expert_transitions_only() -> None:
    """One update's gradients with ``margin_weight`` 0.5 equal autograd's of the TD loss plus
    0.5 * mean over the batch of ``demo * (max_a [Q + 0.8 (a != a_E)] - Q(s, a_E))``; without
    demonstrations in the batch the update is the plain one, and the replay remembers which
    transitions expert episodes collected."""
    import copy

    sc = _with_dqn(SMOKE, margin_weight=0.5)
    m = new_dqn(make_vec_env(sc), sc, 0, stream="dqn_train")
    m.set_regime("random+expert", sc.rule.gap_px, sc)
    ens = EnsembleDQN([m], sc, [0], "dqn_train")
    (batch,) = _batches(1, 1, reward_scale=0.2)
    batch.demo = (th.arange(64) % 3 == 0).float().reshape(1, 64, 1)
    plain = copy.deepcopy(ens)
    params = [p.detach().clone().requires_grad_() for p in ens.q.parameters()]
    ens.update(batch)  # the kernel keeps the (last) member's clipped gradients

    def q_of(p, obs):
        w0, b0, w1, b1 = p
        h = th.relu(th.bmm(obs, w0.transpose(1, 2)) + b0.transpose(1, 2))
        return th.bmm(h, w1.transpose(1, 2)) + b1.transpose(1, 2)

    with th.no_grad():
        nxt = q_of([p.detach() for p in ens.target.parameters()], batch.next_obs)
        target = batch.rewards + (1 - batch.dones) * 0.99 * nxt.max(2, keepdim=True).values
    q = q_of(params, batch.obs)
    chosen = q.gather(2, batch.actions)
    raised = q + 0.8 * (1 - th.nn.functional.one_hot(batch.actions[..., 0], 2).float())
    margin = (raised.max(2, keepdim=True).values - chosen) * batch.demo
    loss = th.nn.functional.smooth_l1_loss(chosen, target) + 0.5 * margin.mean()
    loss.backward()
    th.nn.utils.clip_grad_norm_(params, SMOKE.dqn.max_grad_norm)
    for mine, theirs in zip(ens.kernel.grads, params, strict=True):
        th.testing.assert_close(th.from_numpy(mine)[None], theirs.grad, atol=1e-6, rtol=1e-5)
    plain.margin_weight = 0.0
    plain.update(batch)
    assert not np.allclose(plain.kernel.grads[0], ens.kernel.grads[0])
    batch.demo = th.zeros_like(batch.demo)
    again = copy.deepcopy(plain)
    again.margin_weight = 0.5
    again.update(batch), plain.update(batch)
    for a, b in zip(again.kernel.grads, plain.kernel.grads, strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(again.q.parameters(), plain.q.parameters(), strict=True):
        th.testing.assert_close(a, b, rtol=0, atol=0)  # the copy trained its own networks
    ens.learn(600)  # random+expert: every other episode is the expert's
    stored = ens.replay.demo[0, : ens.replay.size]
    assert 0 < stored.mean() < 1 and set(np.unique(stored)) == {0.0, 1.0}
