"""Where every random stream of the crossing comes from: disjoint integer env seeds by layout.

Every episode's traffic is drawn by ``env.reset(seed=n)`` for one integer ``n``. Each kind of use
owns its own interval of integers, and inside an interval a (run seed, index) pair owns exactly
one integer, so no two uses ever share an episode, for any seed the commands accept:

============  ===============================================  ===========================
stream        env seed                                         range
============  ===============================================  ===========================
evaluation    ``seed_offset + 10_000 * block + i``             ``[1e6, 1e6 + 1e4 * 2**20)``
dqn_train     ``1 * 2**48 + seed * 2**24 + i``                 ``[2**48, 2 * 2**48)``
adapt         ``2 * 2**48 + seed * 2**24 + i``                 ``[2 * 2**48, 3 * 2**48)``
bc_rollout    ``3 * 2**48 + seed * 2**24 + i``                 ``[3 * 2**48, 4 * 2**48)``
monte_carlo   ``4 * 2**48 + seed * 2**24 + i``                 ``[4 * 2**48, 5 * 2**48)``
intervention  ``5 * 2**48 + seed * 2**24 + i``                 ``[5 * 2**48, 6 * 2**48)``
ceiling       ``6 * 2**48 + seed * 2**24 + i``                 ``[6 * 2**48, 7 * 2**48)``
============  ===============================================  ===========================

with ``0 <= seed < MAX_SEED`` (2**20) and ``0 <= i < 2**24`` (``i < 10_000`` for evaluation,
whose block is the run seed). DQN training and adaptation seed their env once, with ``i = 0``;
later episodes continue that generator. The evaluation layout is the one every shipped number
was measured with; ``EvalConfig`` keeps ``seed_offset`` inside ``[0, 2**48 - 1e4 * 2**20)``.
``tests/test_seeds.py`` proves the intervals disjoint over the whole accepted range.

An ensemble member (``agents/ensemble.py``) also draws its exploration and replay indices from
two generators of its own, ``np.random.default_rng([STREAMS[stream], seed, tag])`` with
``tag`` 1 or 2: seed sequences of three words, which no env seed (one integer below
``7 * 2**48``, at most two 32-bit words) can equal.
"""

from __future__ import annotations

MAX_SEED = 2**20  # run seeds (and evaluation blocks) are 0 <= seed < MAX_SEED
STREAM_BITS = 48  # each stream owns [k * 2**48, (k + 1) * 2**48)
INDEX_BITS = 24  # episodes (or roll-outs) per run seed and stream
SEEDS_PER_BLOCK = 10_000  # evaluation episodes per block
STREAMS = {
    "dqn_train": 1,
    "adapt": 2,
    "bc_rollout": 3,
    "monte_carlo": 4,
    "intervention": 5,
    "ceiling": 6,  # the supervised ceiling's labelled roll-outs (studies/ceiling.py)
}


def check_seed(seed: int, what: str = "seed") -> int:
    """``seed`` if ``0 <= seed < MAX_SEED``.

    Raises:
        ValueError: outside the accepted range.
    """
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < MAX_SEED:
        raise ValueError(f"{what} must be a whole number in [0, {MAX_SEED - 1}], not {seed!r}")
    return seed


def stream_seed(stream: str, seed: int, index: int = 0) -> int:
    """The env seed of episode ``index`` of run ``seed`` in ``stream`` (see the module table)."""
    check_seed(seed)
    if not 0 <= index < 2**INDEX_BITS:
        raise ValueError(f"index must be in [0, 2**{INDEX_BITS}), not {index}")
    return (STREAMS[stream] << STREAM_BITS) + (seed << INDEX_BITS) + index


def stream_seeds(stream: str, seed: int, n: int) -> list[int]:
    """The first ``n`` env seeds of run ``seed`` in ``stream``."""
    return [stream_seed(stream, seed, i) for i in range(n)]


def eval_seeds(offset: int, block: int, episodes: int) -> list[int]:
    """The env seeds of evaluation block ``block``: ``offset + 10_000 * block + i``, ``i < n``.

    Raises:
        ValueError: a block outside ``[0, MAX_SEED)`` or more than 10,000 episodes.
    """
    check_seed(block, "the evaluation block")
    if not 0 < episodes <= SEEDS_PER_BLOCK:
        raise ValueError(f"evaluation episodes must be in [1, {SEEDS_PER_BLOCK}], not {episodes}")
    return [offset + SEEDS_PER_BLOCK * block + i for i in range(episodes)]


def eval_interval(offset: int) -> tuple[int, int]:
    """``[low, high)`` of every evaluation seed for a scenario's ``seed_offset``."""
    return offset, offset + SEEDS_PER_BLOCK * MAX_SEED


def stream_interval(stream: str) -> tuple[int, int]:
    """``[low, high)`` of every seed of ``stream`` over the accepted run seeds and indices."""
    low = STREAMS[stream] << STREAM_BITS
    return low, low + (MAX_SEED << INDEX_BITS)
