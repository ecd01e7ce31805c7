"""StackedReplay's draws: each member's rows come from its own generator in blocks, uniform
over the transitions stored when drawn, and gathered as the rows they name."""

import numpy as np

from intersection_adapt.agents.replay import DRAWS_AHEAD, StackedReplay


def test_a_members_rows_are_its_generators_uniforms_drawn_a_block_at_a_time() -> None:
    """Draws of batch 8 consume each generator ``8 * DRAWS_AHEAD`` uniforms at a time; the
    rows are ``floor(u * size)`` at the size of the moment, whatever the other members do."""
    replay = StackedReplay(2, 1000, 3)
    rngs = [np.random.default_rng(s) for s in (5, 6)]
    twins = [np.random.default_rng(s) for s in (5, 6)]
    got = []
    for step in range(DRAWS_AHEAD + 3):  # into the second block
        replay.size = 10 + step  # the buffer grows between draws
        got.append(replay.draw(8, rngs))
    blocks = [np.concatenate([t.random(8 * DRAWS_AHEAD) for _ in range(2)]) for t in twins]
    for step, rows in enumerate(got):
        for k in (0, 1):
            want = np.floor(blocks[k][step * 8 : (step + 1) * 8] * (10 + step)).astype(np.int64)
            np.testing.assert_array_equal(rows[k], want)
    alone = StackedReplay(1, 1000, 3)
    alone.size = 10
    np.testing.assert_array_equal(alone.draw(8, [np.random.default_rng(6)])[0], got[0][1])


def test_draws_cover_the_stored_rows_uniformly_and_never_past_them() -> None:
    replay = StackedReplay(1, 100, 3)
    replay.size = 7
    rng = [np.random.default_rng(2)]
    rows = np.concatenate([replay.draw(64, rng)[0] for _ in range(200)])
    assert rows.min() == 0 and rows.max() == 6
    counts = np.bincount(rows, minlength=7) / rows.size
    np.testing.assert_allclose(counts, 1 / 7, atol=0.01)


def test_a_batch_gathers_the_rows_it_names() -> None:
    replay = StackedReplay(2, 50, 3)
    obs = np.arange(2 * 5 * 3, dtype=np.float32).reshape(2, 5, 3)
    actions = np.arange(10).reshape(2, 5) % 2
    rewards = np.arange(10, dtype=np.float32).reshape(2, 5)
    replay.add(obs, obs + 100, actions, rewards, np.zeros((2, 5), np.float32))
    idx = np.array([[4, 0, 2], [1, 1, 3]])
    batch = replay.gather(idx)
    for k in (0, 1):
        np.testing.assert_array_equal(batch.obs[k].numpy(), obs[k, idx[k]])
        np.testing.assert_array_equal(batch.next_obs[k].numpy(), obs[k, idx[k]] + 100)
        np.testing.assert_array_equal(batch.actions[k, :, 0].numpy(), actions[k, idx[k]])
        np.testing.assert_array_equal(batch.rewards[k, :, 0].numpy(), rewards[k, idx[k]])
    assert batch.actions.dtype.is_floating_point is False and batch.obs.shape == (2, 3, 3)
