"""Checkpoints are data: a crafted SB3 zip never runs code, the shipped zips load in plain SB3
and through the safe path alike, and a base is named by its weights."""

from __future__ import annotations

import base64
import builtins
import io
import json
import pickle
import zipfile
from pathlib import Path

import pytest
import torch as th
from stable_baselines3 import DQN

from intersection_adapt.agents.checkpoints import (
    checkpoint_weights_sha256,
    load_dqn,
    saved_spaces,
    weights_sha256,
)
from intersection_adapt.config import load_scenario
from intersection_adapt.errors import UsageError
from intersection_adapt.run.vecenv import BatchedVecEnv, make_vec_env

REPO = Path(__file__).resolve().parents[2]
SHIPPED = REPO / "checkpoints" / "dqn-gap80.zip"


class _Payload:
    """Unpickling this creates ``marker``: proof that a file's pickle ran."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return builtins.open, (str(self.marker), "w")


def _rewrite(source: Path, out: Path, edit) -> Path:
    """A copy of the zip ``source`` whose entries pass through ``edit(name, bytes)``."""
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(out, "w") as dst:
        for name in src.namelist():
            dst.writestr(name, edit(name, src.read(name)))
    return out


def crafted_zip(tmp_path: Path, marker: Path) -> Path:
    """The shipped base with a cloudpickle payload under ``:serialized:`` in its spaces, its
    policy class and a new entry (what a shared model from elsewhere may carry)."""
    payload = base64.b64encode(pickle.dumps(_Payload(marker))).decode()

    def edit(name: str, raw: bytes) -> bytes:
        if name != "data":
            return raw
        data = json.loads(raw)
        for key in ("observation_space", "policy_class", "lr_schedule"):
            data[key][":serialized:"] = payload
        data["extra"] = {":type:": "<class 'object'>", ":serialized:": payload}
        return json.dumps(data).encode()

    return _rewrite(SHIPPED, tmp_path / "evil.zip", edit)


def test_the_crafted_zip_runs_code_in_plain_sb3(tmp_path):
    """The test's payload is real: SB3's own load executes it."""
    marker = tmp_path / "ran"
    with pytest.raises(Exception):  # noqa: B017 - the payload's open() is not a space
        DQN.load(crafted_zip(tmp_path, marker), device="cpu")
    assert marker.exists()


def test_the_crafted_zip_loads_inertly(tmp_path):
    marker = tmp_path / "ran"
    model = load_dqn(crafted_zip(tmp_path, marker))
    assert not marker.exists()
    shipped = DQN.load(SHIPPED, device="cpu")
    for a, b in zip(model.q_net.parameters(), shipped.q_net.parameters(), strict=True):
        assert th.equal(a, b)


def test_evaluate_on_the_crafted_zip_never_runs_the_payload(tmp_path, capsys):
    from intersection_adapt.cli import run_cli
    from intersection_adapt.evaluate import main

    marker = tmp_path / "ran"
    evil = crafted_zip(tmp_path, marker)
    args = ["--policy", str(evil), "--gap", "80", "--episodes", "2", "--json"]
    assert run_cli(main, args) == 0
    assert not marker.exists()
    assert json.loads(capsys.readouterr().out)["episodes"] == 2


def test_a_pickle_in_the_weights_is_refused_in_one_line(tmp_path):
    marker = tmp_path / "ran"
    buffer = io.BytesIO()
    th.save({"q_net.q_net.0.weight": _Payload(marker)}, buffer)

    def edit(name: str, raw: bytes) -> bytes:
        return buffer.getvalue() if name == "policy.pth" else raw

    evil = _rewrite(SHIPPED, tmp_path / "evil-weights.zip", edit)
    with pytest.raises(UsageError, match="could not be loaded as a DQN") as err:
        load_dqn(evil)
    assert "\n" not in str(err.value)
    assert not marker.exists()


def test_the_shipped_zips_load_in_plain_sb3_and_through_the_safe_path_alike():
    for zip_ in sorted((REPO / "checkpoints").glob("*.zip")):
        plain, safe = DQN.load(zip_, device="cpu"), load_dqn(zip_)
        for name, tensor in plain.policy.state_dict().items():
            assert th.equal(tensor, safe.policy.state_dict()[name]), (zip_, name)
        assert plain.policy.optimizer.state_dict()["state"].keys() == (
            safe.policy.optimizer.state_dict()["state"].keys()
        )
        for key in ("learning_rate", "gamma", "exploration_rate", "num_timesteps", "regime"):
            assert getattr(plain, key) == getattr(safe, key), (zip_, key)


def test_a_zip_written_by_plain_sb3_loads_without_unpickling(tmp_path, monkeypatch):
    smoke = load_scenario("smoke")
    model = DQN("MlpPolicy", make_vec_env(smoke), policy_kwargs={"net_arch": [8]}, device="cpu")
    model.save(tmp_path / "plain.zip")

    def refuse(*_args, **_kwargs):
        raise AssertionError("something was unpickled")

    import cloudpickle

    monkeypatch.setattr(cloudpickle, "loads", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    loaded = load_dqn(tmp_path / "plain.zip", make_vec_env(smoke))
    assert weights_sha256(loaded.q_net) == weights_sha256(model.q_net)
    assert loaded.exploration_schedule(0.5) == model.exploration_schedule(0.5)
    assert loaded.lr_schedule(0.5) == model.lr_schedule(0.5)


def test_spaces_are_rebuilt_from_the_readable_fields():
    obs, act = saved_spaces(SHIPPED)
    assert (obs, act) == BatchedVecEnv.spaces_of(load_scenario("gap80"))


def test_a_network_of_other_shapes_is_refused_in_one_line(tmp_path):
    def edit(name: str, raw: bytes) -> bytes:
        if name != "policy.pth":
            return raw
        state = th.load(io.BytesIO(raw), weights_only=True)
        state["q_net.q_net.0.weight"] = state["q_net.q_net.0.weight"][:512]
        buffer = io.BytesIO()
        th.save(state, buffer)
        return buffer.getvalue()

    bad = _rewrite(SHIPPED, tmp_path / "narrow.zip", edit)
    with pytest.raises(UsageError, match=r"q_net.q_net.0.weight is \(512, 16\), the network"):
        load_dqn(bad)


def test_a_policy_that_is_not_an_mlp_dqn_is_refused(tmp_path):
    def edit(name: str, raw: bytes) -> bytes:
        if name != "data":
            return raw
        data = json.loads(raw)
        data["policy_class"]["__module__"] = "somewhere.else"
        return json.dumps(data).encode()

    with pytest.raises(UsageError, match="not stable-baselines3's DQN MLP policy"):
        load_dqn(_rewrite(SHIPPED, tmp_path / "other.zip", edit))


def test_the_weights_hash_names_the_weights_not_the_zip(tmp_path):
    model = load_dqn(SHIPPED)
    model.save(tmp_path / "a.zip")
    model.num_timesteps += 1  # another data entry, other timestamps: another zip
    model.save(tmp_path / "b.zip")
    a, b = (tmp_path / "a.zip").read_bytes(), (tmp_path / "b.zip").read_bytes()
    assert a != b
    same = checkpoint_weights_sha256(tmp_path / "a.zip")
    assert same == checkpoint_weights_sha256(tmp_path / "b.zip") == weights_sha256(model.q_net)
    with th.no_grad():
        next(model.q_net.parameters())[0, 0] += 1e-6
    assert weights_sha256(model.q_net) != same


def test_a_stripped_zip_holds_no_pickle_and_loads_the_same(tmp_path):
    from intersection_adapt.agents.checkpoints import strip_serialized

    copy = tmp_path / "stripped.zip"
    copy.write_bytes(SHIPPED.read_bytes())
    strip_serialized(copy)
    with zipfile.ZipFile(copy) as archive:
        assert ":serialized:" not in archive.read("data").decode()
    a, b = load_dqn(copy), load_dqn(SHIPPED)
    assert weights_sha256(a.q_net) == weights_sha256(b.q_net)
    assert saved_spaces(copy) == saved_spaces(SHIPPED)
    assert a.exploration_rate == b.exploration_rate and a.num_timesteps == b.num_timesteps
