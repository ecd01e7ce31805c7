"""Resumable training state: everything the rest of a run depends on, so a resumed run is exact.

A snapshot is a folder ``checkpoint/STEPS/`` holding:

- ``model.zip``: the SB3 model (weights, optimiser, counters, ``_last_obs``, regime attributes);
- ``replay.pkl``: the replay buffer (SB3 leaves it out of the zip);
- ``env.pkl``: the training ``VecEnv`` itself, mid-episode (the simulator's full state and its
  random generator);
- ``rng.pkl``: the global numpy, Python and torch generators, the action space's generator and
  the regime's per-env episode counters;
- ``curve.csv``: the test-while-train curve so far.

It is taken between two rollouts (after a rollout's transitions are stored and its gradient
steps are done), where the next thing SB3 does is choose the next action. A snapshot becomes the
current one only when ``state.json`` names it; that small file is written atomically last, so
an interrupt at any moment leaves the previous snapshot current and whole.
"""

from __future__ import annotations

import copy
import pickle
import random
import shutil
from pathlib import Path
from typing import Any

import cloudpickle
import numpy as np
import torch as th

from intersection_adapt.errors import UsageError
from intersection_adapt.harness.runs import RunDir, save_model

FOLDER = "checkpoint"
STATE = "state.json"


def save_snapshot(model, run: RunDir, state: dict[str, Any], curve_csv: str) -> Path:
    """Write a snapshot of ``model`` and its curve, and make it current with ``state``.

    Returns:
        The snapshot's folder. Older snapshot folders are removed once it is current.
    """
    root = run.file(FOLDER)
    folder = root / str(model.num_timesteps)
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    save_model(model, folder / "model.zip")
    model.save_replay_buffer(folder / "replay.pkl")
    with open(folder / "env.pkl", "wb") as f:
        cloudpickle.dump(model.get_env(), f)
    rng = {
        "numpy": np.random.get_state(),
        "random": random.getstate(),
        "torch": th.get_rng_state(),
        "action_space": model.action_space.np_random.bit_generator.state,
        "episodes_started": np.array(model.episodes_started),
        "training_outcomes": copy.deepcopy(model.training_outcomes),
    }
    with open(folder / "rng.pkl", "wb") as f:
        pickle.dump(rng, f)
    (folder / "curve.csv").write_text(curve_csv)
    run.write_json(
        STATE,
        {**state, "snapshot": f"{FOLDER}/{folder.name}", "num_timesteps": model.num_timesteps},
    )
    for old in root.iterdir():
        if old != folder:
            shutil.rmtree(old) if old.is_dir() else old.unlink()
    return folder


def current(run: RunDir) -> tuple[dict[str, Any], Path]:
    """The current snapshot's ``state.json`` and folder.

    Raises:
        UsageError: there is none to resume (no readable ``state.json``, or its folder is gone).
    """
    try:
        state = run.read_json(STATE)
        folder = run.file(state["snapshot"])
    except (OSError, ValueError, KeyError, TypeError):
        raise UsageError(f"nothing to resume in {run.path} (no readable {STATE})") from None
    if not (folder / "model.zip").is_file():
        raise UsageError(f"nothing to resume in {run.path} ({folder} is missing)")
    return state, folder


def load_snapshot(run: RunDir, cls: type, **overrides: Any):
    """The model of the current snapshot, attached to its env (not reset) and its replay buffer.

    Its generators and the regime's episode counters (``rng``) are put back by ``restore_rng``,
    which must be called after ``set_regime`` (which resets the counters) and before ``learn``.

    Returns:
        (model, state, curve_csv, rng): the model, the ``state.json`` it was saved with, the
        curve up to it, and the saved generators.
    """
    state, folder = current(run)
    model = cls.load(folder / "model.zip", device="cpu", **overrides)
    with open(folder / "env.pkl", "rb") as f:
        venv = pickle.load(f)
    model.set_env(venv, force_reset=False)
    model.load_replay_buffer(folder / "replay.pkl")
    with open(folder / "rng.pkl", "rb") as f:
        rng = pickle.load(f)
    return model, state, (folder / "curve.csv").read_text(), rng


def restore_rng(model, rng: dict[str, Any]) -> None:
    """Put back the generators and counters ``rng`` saved with the snapshot ``model`` came from.

    Call it last, after everything that seeds or draws (loading, ``set_regime``).
    """
    np.random.set_state(rng["numpy"])
    random.setstate(rng["random"])
    th.set_rng_state(rng["torch"])
    model.action_space.np_random.bit_generator.state = rng["action_space"]
    model.episodes_started = np.array(rng["episodes_started"])
    model.training_outcomes = copy.deepcopy(rng["training_outcomes"])


def clear(run: RunDir) -> None:
    """Remove the snapshots and ``state.json`` of a finished run."""
    shutil.rmtree(run.file(FOLDER), ignore_errors=True)
    run.file(STATE).unlink(missing_ok=True)
