"""Resumable training state: everything the rest of a run depends on, so a resumed run is exact.

A snapshot is a folder ``checkpoint/STEPS/`` holding data only (no pickle is ever read from it
on the batched simulator):

- ``model.zip``: the SB3 model (weights, optimiser, counters, regime attributes) with its
  ``:serialized:`` payloads removed (``strip_serialized``), read back as data
  (``agents.checkpoints.load_dqn``);
- ``replay.npz``: the replay buffer's arrays (SB3 leaves the buffer out of the zip);
- ``env.npz`` and ``env.json``: the batched training ``VecEnv`` mid-episode (every scene's
  arrays, its generators' states and the episode tallies); on highway-env, whose scene is a
  graph of Python objects, ``env.pkl`` (cloudpickle) instead;
- ``snapshot.json``: the global numpy, Python and torch generators, the action space's
  generator, the regime's per-env episode counters and outcome tallies, SB3's last
  observations and episode-info buffers, and the buffer's position;
- ``curve.csv``: the test-while-train curve so far.

``state.json`` holds the sha256 of every file of the snapshot (``files``), and a snapshot whose
files differ from it (changed, added or missing) is refused before any of them is read
(``verify``). The one pickle left, highway-env's ``env.pkl``, is read only after that check:
the hash keeps a damaged or swapped file from being unpickled, but a folder from elsewhere
with a matching ``state.json`` is trusted on that backend (``docs/reliability.md``).

It is taken between two rollouts (after a rollout's transitions are stored and its gradient
steps are done), where the next thing SB3 does is choose the next action. A snapshot becomes the
current one only when ``state.json`` names it; that small file is written atomically last, so
an interrupt at any moment leaves the previous snapshot current and whole.
"""

from __future__ import annotations

import copy
import json
import pickle
import random
import shutil
from collections import deque
from pathlib import Path
from typing import Any

import cloudpickle
import numpy as np
import torch as th

from intersection_adapt.agents.checkpoints import load_dqn, strip_serialized
from intersection_adapt.config import Scenario
from intersection_adapt.errors import UsageError
from intersection_adapt.records.summaries import file_sha256
from intersection_adapt.run.folder import RunDir, save_model
from intersection_adapt.run.vecenv import BatchedVecEnv

FOLDER = "checkpoint"
STATE = "state.json"
SNAPSHOT = "snapshot.json"
#: SB3's replay-buffer arrays a snapshot keeps (``ReplayBuffer``; ``next_observations`` unless
#: the buffer saves memory)
BUFFER = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
#: SB3's last-step arrays, None before the first reset
LAST = ("_last_obs", "_last_episode_starts", "_last_original_obs")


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
    strip_serialized(folder / "model.zip")  # no pickled code in a snapshot, not even unread
    buffer = model.replay_buffer
    np.savez(folder / "replay.npz", **{k: getattr(buffer, k) for k in BUFFER if _has(buffer, k)})
    _save_env(model.get_env(), folder)
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    np.savez(
        folder / "last.npz",
        **{k: np.asarray(getattr(model, k)) for k in LAST if getattr(model, k) is not None},
        torch=th.get_rng_state().numpy(),
        numpy_keys=keys,
    )
    version, internal, gauss_next = random.getstate()
    meta = {
        "numpy": [kind, int(pos), int(has_gauss), float(cached)],
        "random": [version, list(internal), gauss_next],
        "action_space": model.action_space.np_random.bit_generator.state,
        "episodes_started": np.asarray(model.episodes_started).tolist(),
        "training_outcomes": model.training_outcomes,
        "ep_info_buffer": list(model.ep_info_buffer or []),
        "ep_success_buffer": [bool(x) for x in (model.ep_success_buffer or [])],
        "buffer": {"pos": int(buffer.pos), "full": bool(buffer.full)},
    }
    (folder / SNAPSHOT).write_text(json.dumps(meta, default=float) + "\n")
    (folder / "curve.csv").write_text(curve_csv)
    files = {p.name: file_sha256(p) for p in sorted(folder.iterdir())}
    run.write_json(
        STATE,
        {
            **state,
            "snapshot": f"{FOLDER}/{folder.name}",
            "num_timesteps": model.num_timesteps,
            "files": files,
        },
    )
    for old in root.iterdir():
        if old != folder:
            shutil.rmtree(old) if old.is_dir() else old.unlink()
    return folder


def _has(buffer, name: str) -> bool:
    return getattr(buffer, name, None) is not None


def _save_env(venv, folder: Path) -> None:
    if isinstance(venv, BatchedVecEnv):
        arrays, meta = venv.state()
        np.savez(folder / "env.npz", **arrays)
        (folder / "env.json").write_text(json.dumps(meta) + "\n")
    else:  # highway-env's scene: Python objects, kept behind the snapshot's hashes
        with open(folder / "env.pkl", "wb") as f:
            cloudpickle.dump(venv, f)


def _load_env(folder: Path, scenario: Scenario):
    if (folder / "env.npz").is_file():
        with np.load(folder / "env.npz", allow_pickle=False) as arrays:
            return BatchedVecEnv.from_state(
                scenario, dict(arrays), json.loads((folder / "env.json").read_text())
            )
    with open(folder / "env.pkl", "rb") as f:  # highway-env only, after ``verify``
        return pickle.load(f)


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


def verify(state: dict[str, Any], folder: Path) -> None:
    """Refuse a snapshot whose files are not the ones ``state.json`` hashed.

    Raises:
        UsageError: a file missing, added or changed (a snapshot from before the hashes is
            refused too: it cannot be checked).
    """
    files = state.get("files")
    if not isinstance(files, dict):
        raise UsageError(f"{folder}: the snapshot has no file hashes to check; start again")
    found = {p.name for p in folder.iterdir()}
    for name in sorted(found | set(files)):
        if name not in files or name not in found or file_sha256(folder / name) != files[name]:
            raise UsageError(
                f"{folder}: {name} is not the file the snapshot hashed (sha256 differs, or "
                "missing); refusing to read it: start again with --force"
            )


def load_snapshot(run: RunDir, scenario: Scenario, cls: type, **overrides: Any):
    """The model of the current snapshot, attached to its env (not reset) and its replay buffer.

    Its generators and the regime's episode counters (``rng``) are put back by ``restore_rng``,
    which must be called after ``set_regime`` (which resets the counters) and before ``learn``.

    Raises:
        UsageError: no snapshot, or one whose files are not the ones it hashed (``verify``).

    Returns:
        (model, state, curve_csv, rng): the model, the ``state.json`` it was saved with, the
        curve up to it, and the saved generators.
    """
    state, folder = current(run)
    verify(state, folder)
    venv = _load_env(folder, scenario)
    model = load_dqn(folder / "model.zip", None, cls, **overrides)
    model.set_env(venv, force_reset=False)  # after set-up, whose seeding would re-seed the env
    meta = json.loads((folder / SNAPSHOT).read_text())
    with np.load(folder / "last.npz", allow_pickle=False) as last:
        for name in LAST:
            setattr(model, name, last[name].copy() if name in last else None)
        meta["torch"], meta["numpy_keys"] = last["torch"].copy(), last["numpy_keys"].copy()
    window = model._stats_window_size
    model.ep_info_buffer = deque(meta["ep_info_buffer"], maxlen=window)
    model.ep_success_buffer = deque(meta["ep_success_buffer"], maxlen=window)
    buffer = model.replay_buffer
    with np.load(folder / "replay.npz", allow_pickle=False) as replay:
        for name in replay.files:
            target = getattr(buffer, name)
            if target.shape != replay[name].shape:
                raise UsageError(
                    f"{folder}: replay {name} is {replay[name].shape}, not {target.shape}"
                )
            target[...] = replay[name]
    buffer.pos, buffer.full = int(meta["buffer"]["pos"]), bool(meta["buffer"]["full"])
    return model, state, (folder / "curve.csv").read_text(), meta


def restore_rng(model, rng: dict[str, Any]) -> None:
    """Put back the generators and counters ``rng`` saved with the snapshot ``model`` came from.

    Call it last, after everything that seeds or draws (loading, ``set_regime``).
    """
    kind, pos, has_gauss, cached = rng["numpy"]
    np.random.set_state((kind, rng["numpy_keys"], pos, has_gauss, cached))
    version, internal, gauss_next = rng["random"]
    random.setstate((version, tuple(internal), gauss_next))
    th.set_rng_state(th.from_numpy(rng["torch"]))
    model.action_space.np_random.bit_generator.state = rng["action_space"]
    model.episodes_started = np.array(rng["episodes_started"], dtype=np.int64)
    model.training_outcomes = copy.deepcopy(rng["training_outcomes"])


def clear(run: RunDir) -> None:
    """Remove the snapshots and ``state.json`` of a finished run."""
    shutil.rmtree(run.file(FOLDER), ignore_errors=True)
    run.file(STATE).unlink(missing_ok=True)
