"""Loading SB3 checkpoints with clear errors: missing, truncated, not SB3, wrong spaces."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym

from intersection_adapt.errors import UsageError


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


def _unreadable(path: Path, err: Exception) -> UsageError:
    message = str(err).splitlines()[0] if str(err) else type(err).__name__
    return UsageError(f"checkpoint {path} could not be loaded as a DQN ({message})")


def saved_spaces(path: str | Path) -> tuple[gym.Space, gym.Space]:
    """The observation and action spaces stored in a checkpoint, read without building a model.

    Raises:
        UsageError: the file is missing, corrupt, not an SB3 model, or has no spaces.
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    path = Path(path)
    check_checkpoint_file(path)
    try:
        data, _, _ = load_from_zip_file(path, device="cpu")
        return data["observation_space"], data["action_space"]
    except Exception as err:  # SB3 raises many kinds for a bad archive
        raise _unreadable(path, err) from None


def check_spaces(path: str | Path, observation_space, action_space) -> None:
    """Raise ``UsageError`` unless the checkpoint at ``path`` has these spaces."""
    saved_obs, saved_act = saved_spaces(path)
    if saved_obs != observation_space:
        raise UsageError(
            f"checkpoint {path} observes {saved_obs}, the scenario {observation_space}"
        )
    if saved_act != action_space:
        raise UsageError(f"checkpoint {path} acts in {saved_act}, the scenario {action_space}")


def load_dqn(path: str | Path, env: gym.Env | None = None, cls: type | None = None, **kwargs: Any):
    """Load an SB3 DQN checkpoint, checking it against ``env``'s spaces.

    Args:
        path: the ``.zip`` file.
        env: if given (a gym env or a VecEnv of any number of scenes), the observation and
            action spaces must match it, and the model is loaded with it, so that SB3 sizes
            the model (and its replay buffer) for the env's number of scenes.
        cls: the class to load as (default ``stable_baselines3.DQN``).
        kwargs: attribute overrides passed to ``load`` (applied before the model is set up,
            so exploration settings given here replace the saved schedule).

    Raises:
        UsageError: the file is missing, corrupt, not an SB3 model, or its spaces differ.
    """
    from stable_baselines3 import DQN

    path = Path(path)
    check_checkpoint_file(path)
    if env is not None:
        check_spaces(path, env.observation_space, env.action_space)
    try:
        return (cls or DQN).load(path, env=env, device="cpu", **kwargs)
    except Exception as err:  # SB3 raises many kinds for a bad archive
        raise _unreadable(path, err) from None
