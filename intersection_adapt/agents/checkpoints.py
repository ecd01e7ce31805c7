"""Loading SB3 checkpoints as data: nothing in a file the user passes is ever unpickled.

An SB3 zip holds ``data`` (JSON, with cloudpickled entries under ``:serialized:`` keys that
SB3's own ``load`` executes), ``policy.pth`` and ``policy.optimizer.pth`` (torch state dicts).
``load_dqn`` reads ``data`` as plain JSON and never decodes a serialized entry: the plain
entries (numbers, strings, lists: the hyperparameters, counters, the regime attributes) are
restored as SB3 restores them; what the serialized ones described is rebuilt instead:

- the spaces from their readable fields (``_shape``, ``dtype``, ``low``, ``high``; ``n``), and
  checked against the env's spaces when an env is given;
- the policy class is SB3's ``DQNPolicy`` (an MLP; the file must say so);
- the learning-rate and exploration schedules from the plain ``learning_rate`` and
  ``exploration_*`` entries (SB3's ``_setup_model`` builds them so); ``train_freq`` (a
  serialized tuple) from the caller's overrides, else SB3's default;
- ``_last_obs`` and the episode-info buffers are not restored: an env given to ``load_dqn`` is
  reset before training, as SB3's ``load(env=...)`` does.

The ``.pth`` entries are read by torch with ``weights_only=True`` (tensors and plain
containers only) and every tensor's shape is checked against the network the plain entries
describe before it is copied in. A base is identified by ``weights_sha256``: the sha256 of its
Q-network's tensors in a canonical order, which is the same for the same weights whatever the
zip's timestamps or the rest of its ``data``.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

from intersection_adapt.atomic import atomic_path
from intersection_adapt.errors import UsageError

SERIALIZED = ":serialized:"
#: the readable mark SB3 writes for the policy class of an MLP DQN (``DQNPolicy``/``MlpPolicy``)
DQN_POLICY_MODULE = "stable_baselines3.dqn.policies"


def check_checkpoint_file(path: Path) -> None:
    """Raise ``UsageError`` unless ``path`` is a readable SB3 zip."""
    if not path.is_file():
        raise UsageError(f"checkpoint {path} does not exist")
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            bad = archive.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as err:
        raise UsageError(f"checkpoint {path} is not a readable zip ({err})") from None
    if bad is not None:
        raise UsageError(f"checkpoint {path} is corrupt (bad member {bad})")
    if not {"data", "policy.pth"} <= names:
        raise UsageError(f"checkpoint {path} is not a stable-baselines3 model (no data/policy.pth)")


def _unreadable(path: Path, err: Exception | str) -> UsageError:
    text = str(err)
    message = text.splitlines()[0] if text else type(err).__name__
    return UsageError(f"checkpoint {path} could not be loaded as a DQN ({message})")


def read_data(path: Path) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """The zip's ``data`` entry as plain JSON, split in two: the plain entries, and the
    readable fields of each serialized entry (its ``:serialized:`` payload dropped, never
    decoded)."""
    try:
        with zipfile.ZipFile(path) as archive:
            raw = json.loads(archive.read("data").decode())
    except (zipfile.BadZipFile, OSError, ValueError, KeyError) as err:
        raise _unreadable(path, err) from None
    if not isinstance(raw, dict):
        raise _unreadable(path, "data is not a JSON object")
    plain = {k: v for k, v in raw.items() if not _serialized(v)}
    described = {
        k: {f: x for f, x in v.items() if f != SERIALIZED} for k, v in raw.items() if _serialized(v)
    }
    return plain, described


def _serialized(value: Any) -> bool:
    """An entry SB3 serialized (its payload and readable fields; or, stripped, the fields
    alone under its ``:type:`` mark)."""
    return isinstance(value, dict) and (SERIALIZED in value or ":type:" in value)


def _vector(text: Any, size: int) -> np.ndarray:
    """A 1-D array from numpy's printed form, e.g. ``"[-1. -1.  1.]"`` (``float``)."""
    if not isinstance(text, str):
        raise ValueError("a bound is not printed as text")
    values = np.array([float(x) for x in text.replace("[", " ").replace("]", " ").split()])
    if values.shape != (size,):
        raise ValueError(f"a bound has {values.size} values, not {size}")
    return values


def _space(fields: Any, name: str) -> gym.Space:
    """A ``Box`` (1-D) or ``Discrete`` space rebuilt from the readable fields SB3 writes."""
    if not isinstance(fields, dict):
        raise ValueError(f"no readable {name}")
    kind = str(fields.get(":type:", ""))
    if kind.endswith(".Box'>"):
        shape = json.loads(str(fields["_shape"]))
        if not (isinstance(shape, list) and len(shape) == 1 and isinstance(shape[0], int)):
            raise ValueError(f"{name} is not a 1-D box")
        dtype = np.dtype(str(fields["dtype"]))
        low, high = _vector(fields["low"], shape[0]), _vector(fields["high"], shape[0])
        return gym.spaces.Box(low=low.astype(dtype), high=high.astype(dtype), dtype=dtype)
    if kind.endswith(".Discrete'>"):
        return gym.spaces.Discrete(int(fields["n"]), start=int(fields.get("start", 0)))
    raise ValueError(f"{name} is a {kind or 'space of no type'}, not a box or discrete space")


def saved_spaces(path: str | Path) -> tuple[gym.Space, gym.Space]:
    """The observation and action spaces a checkpoint describes, rebuilt from its readable
    fields without building a model or decoding anything.

    Raises:
        UsageError: the file is missing, corrupt, not an SB3 model, or has no readable spaces.
    """
    path = Path(path)
    check_checkpoint_file(path)
    return _spaces(path, read_data(path)[1])


def _spaces(path: Path, described: dict[str, dict[str, Any]]) -> tuple[gym.Space, gym.Space]:
    """The two spaces rebuilt from a zip's serialized entries' readable fields."""
    try:
        return (
            _space(described.get("observation_space"), "observation space"),
            _space(described.get("action_space"), "action space"),
        )
    except (ValueError, KeyError, TypeError) as err:
        raise _unreadable(path, err) from None


def check_spaces(path: str | Path, observation_space, action_space) -> None:
    """Raise ``UsageError`` unless the checkpoint at ``path`` has these spaces."""
    _same_spaces(path, saved_spaces(path), observation_space, action_space)


def _same_spaces(path, saved: tuple[gym.Space, gym.Space], observation_space, action_space):
    saved_obs, saved_act = saved
    if saved_obs != observation_space:
        raise UsageError(
            f"checkpoint {path} observes {saved_obs}, the scenario {observation_space}"
        )
    if saved_act != action_space:
        raise UsageError(f"checkpoint {path} acts in {saved_act}, the scenario {action_space}")


def _params(path: Path) -> dict[str, Any]:
    """The zip's state dicts, read by torch with ``weights_only=True`` (SB3's reader, with
    ``data`` left unread)."""
    from stable_baselines3.common.save_util import load_from_zip_file

    try:
        _, params, _ = load_from_zip_file(path, load_data=False, device="cpu")
    except Exception as err:  # torch's weights-only unpickler refuses anything but tensors
        raise _unreadable(path, err) from None
    if not isinstance(params.get("policy"), dict):
        raise _unreadable(path, "policy.pth holds no state dict")
    return params


def _check_shapes(path: Path, saved: dict[str, Any], model_state: dict[str, th.Tensor]) -> None:
    if set(saved) != set(model_state):
        extra, missing = set(saved) - set(model_state), set(model_state) - set(saved)
        raise _unreadable(
            path, f"policy.pth tensors differ: extra {sorted(extra)}, missing {sorted(missing)}"
        )
    for name, tensor in model_state.items():
        got = saved[name]
        if not isinstance(got, th.Tensor) or got.shape != tensor.shape or got.dtype != tensor.dtype:
            shape = tuple(got.shape) if isinstance(got, th.Tensor) else type(got).__name__
            raise _unreadable(path, f"{name} is {shape}, the network needs {tuple(tensor.shape)}")


def load_dqn(path: str | Path, env: gym.Env | None = None, cls: type | None = None, **kwargs: Any):
    """Load an SB3 DQN checkpoint as data, checking it against ``env``'s spaces.

    Args:
        path: the ``.zip`` file.
        env: if given (a gym env or a VecEnv of any number of scenes), the observation and
            action spaces must match it, and the model is built on it, so that SB3 sizes the
            model (and its replay buffer) for the env's number of scenes.
        cls: the class to load as (default ``stable_baselines3.DQN``).
        kwargs: attribute overrides (applied before the model is set up, so exploration
            settings given here replace the saved schedule), as SB3's ``load`` takes them.

    Raises:
        UsageError: the file is missing, corrupt, not an MLP DQN, its spaces differ from
            ``env``'s, or a tensor's shape differs from the network it describes.
    """
    from stable_baselines3 import DQN
    from stable_baselines3.dqn.policies import DQNPolicy

    path = Path(path)
    check_checkpoint_file(path)
    data, described = read_data(path)
    observation_space, action_space = _spaces(path, described)
    if env is not None:
        _same_spaces(
            path, (observation_space, action_space), env.observation_space, env.action_space
        )
    policy = described.get("policy_class")
    if not (isinstance(policy, dict) and policy.get("__module__") == DQN_POLICY_MODULE):
        raise _unreadable(path, "its policy is not stable-baselines3's DQN MLP policy")
    policy_kwargs = data.get("policy_kwargs", {})
    if not isinstance(policy_kwargs, dict) or "policy_kwargs" in described:
        raise _unreadable(path, "its policy_kwargs are not plain data (only net_arch is read)")
    params = _params(path)
    state = data | {
        "observation_space": observation_space,
        "action_space": action_space,
        "policy_kwargs": {k: v for k, v in policy_kwargs.items() if k != "device"},
    }
    if env is not None:
        state["n_envs"] = getattr(env, "num_envs", 1)
    try:
        model = (cls or DQN)(policy=DQNPolicy, env=env, device="cpu", _init_setup_model=False)
        model.__dict__.update(state)
        model.__dict__.update(kwargs)
        model._setup_model()
        _check_shapes(path, params["policy"], model.policy.state_dict())
        model.set_parameters(params, exact_match=True, device="cpu")
    except UsageError:
        raise
    except Exception as err:  # a plain entry of the wrong type, an optimiser state that differs
        raise _unreadable(path, err) from None
    return model


def _digest(tensors: dict[str, th.Tensor]) -> str:
    digest = hashlib.sha256()
    for name in sorted(tensors):
        array = np.ascontiguousarray(tensors[name].detach().cpu().numpy())
        digest.update(f"{name}|{array.dtype.str}|{array.shape}|".encode())
        digest.update(array.astype(array.dtype.newbyteorder("<"), copy=False).tobytes())
    return digest.hexdigest()


def weights_sha256(q_net: th.nn.Module) -> str:
    """The sha256 (hex) of a Q-network's tensors: each tensor's name, dtype, shape and
    little-endian bytes, by name. The same weights give the same hash whatever zip holds them."""
    return _digest(q_net.state_dict())


def checkpoint_weights_sha256(path: str | Path) -> str:
    """``weights_sha256`` of the Q-network stored in a checkpoint (``policy.pth``'s ``q_net.*``
    tensors), read as data."""
    path = Path(path)
    check_checkpoint_file(path)
    policy = _params(path)["policy"]
    q_net = {k.removeprefix("q_net."): v for k, v in policy.items() if k.startswith("q_net.")}
    return _digest(q_net)


def strip_serialized(path: str | Path) -> None:
    """Rewrite the SB3 zip at ``path`` without its ``:serialized:`` payloads (their readable
    fields stay, which is all ``load_dqn`` reads): a zip that holds no pickled code. Plain SB3
    can no longer load it; ``load_dqn`` loads it as before."""
    path = Path(path)
    with zipfile.ZipFile(path) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"].decode())
    for value in data.values():
        if isinstance(value, dict):
            value.pop(SERIALIZED, None)
    entries["data"] = json.dumps(data, indent=4).encode()
    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as out:
        for name, raw in entries.items():
            out.writestr(name, raw)
