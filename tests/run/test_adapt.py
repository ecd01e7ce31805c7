"""The adaptation harness end to end, through the real command line."""

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from stable_baselines3.common.callbacks import BaseCallback

from intersection_adapt import adapt
from intersection_adapt.agents.checkpoints import checkpoint_weights_sha256
from intersection_adapt.cli import run_cli
from intersection_adapt.records.summaries import read_record
from intersection_adapt.run.train import CHECKPOINT_DIR

ROOT = Path(__file__).resolve().parents[2]
DQN_BASE = CHECKPOINT_DIR / "dqn-gap80.zip"
ARTIFACTS = ("curve.csv", "curve.png", "summary.json", "model.zip", "scenario.json", "command.txt")


def _adapt(*args: str, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "intersection_adapt.adapt", *args, "--no-progress"],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _curve_without_wall(path: Path) -> list[list[str]]:
    rows = [line.split(",") for line in path.read_text().splitlines()]
    return [row[:2] + row[3:] for row in rows]


def test_adapt_runs_end_to_end_and_is_reproducible(tmp_path) -> None:
    runs = []
    for name in ("a", "b"):
        out = tmp_path / name
        res = _adapt("--base", "dqn", "--gap", "120", "--scenario", "smoke", "--out", str(out))
        assert res.returncode == 0, res.stderr
        assert str(out) in res.stdout
        for artifact in ARTIFACTS:
            assert (out / artifact).stat().st_size > 0, artifact
        runs.append(out)
    summary = json.loads((runs[0] / "summary.json").read_text())
    assert summary["env_steps"] == 600 and summary["regime"] == "policy+expert"
    assert summary["final_evaluation"]["episodes"] == 20  # smoke's final_episodes
    steps = [int(line.split(",")[0]) for line in (runs[0] / "curve.csv").read_text().split()[1:]]
    assert steps == [0, 300, 600]  # smoke evaluates every 300 steps
    assert summary["command"].startswith("python -m intersection_adapt.adapt --base dqn --gap 120")
    assert summary["curve"]["initial_accuracy"] is not None
    assert "numpy" in summary["versions"] and summary["settings"]["rule"]["gap_px"] == 120.0
    assert _curve_without_wall(runs[0] / "curve.csv") == _curve_without_wall(runs[1] / "curve.csv")


class InterruptAt(BaseCallback):
    """Raises KeyboardInterrupt (what SIGINT raises) once the run reaches env step ``k``."""

    def __init__(self, k: int):
        super().__init__()
        self.k = k

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.k:
            raise KeyboardInterrupt
        return True


def _in_process(argv: list[str], capsys, callbacks=None) -> tuple[int, str]:
    code = run_cli(lambda a: adapt.main(a, callbacks), argv)
    return code, capsys.readouterr().err


def test_interrupt_then_resume_gives_the_uninterrupted_run_exactly(tmp_path, capsys) -> None:
    common = ["--base", "scratch", "--gap", "100", "--scenario", "smoke", "--steps", "1500"]
    common += ["--seed", "3", "--no-progress"]
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert _in_process([*common, "--out", str(whole)], capsys) == (0, "")
    # smoke evaluates every 300 steps: the interrupt at 1000 falls after the 900-step snapshot
    code, err = _in_process([*common, "--out", str(cut)], capsys, [InterruptAt(1000)])
    assert code == 130 and "Traceback" not in err and len(err.splitlines()) == 1
    assert not (cut / "summary.json").exists()
    state = json.loads((cut / "state.json").read_text())
    assert state["num_timesteps"] == 900
    with zipfile.ZipFile(cut / state["snapshot"] / "model.zip") as z:
        assert z.testzip() is None
    assert _in_process([*common, "--out", str(cut), "--resume"], capsys) == (0, "")
    a, b = (json.loads((d / "summary.json").read_text()) for d in (whole, cut))
    assert b["resumed"] is True and a["env_steps"] == b["env_steps"] == 1500
    assert _curve_without_wall(whole / "curve.csv") == _curve_without_wall(cut / "curve.csv")
    assert a["final_evaluation"] == b["final_evaluation"]
    assert a["curve"] == b["curve"]
    with zipfile.ZipFile(whole / "model.zip") as za, zipfile.ZipFile(cut / "model.zip") as zb:
        assert za.read("policy.pth") == zb.read("policy.pth")  # the same weights, bit for bit
    assert not (cut / "state.json").exists() and not (cut / "checkpoint").exists()
    assert not list(cut.rglob(".*.tmp*"))


def test_a_resume_must_match_its_snapshot_or_is_refused(tmp_path, capsys) -> None:
    """A changed base (by sha256), ``--gap`` or ``--regime`` is refused with one line before any
    work; the snapshot stays and the unchanged resume then finishes."""
    base = tmp_path / "base.zip"
    base.write_bytes(DQN_BASE.read_bytes())
    out = tmp_path / "run"
    common = ["--base", "dqn", "--base-checkpoint", str(base), "--scenario", "smoke"]
    common += ["--steps", "1500", "--no-progress", "--out", str(out)]
    code, _ = _in_process([*common, "--gap", "120"], capsys, [InterruptAt(1000)])
    assert code == 130
    state = (out / "state.json").read_text()
    cases = [
        (["--gap", "100"], "adapts to gap 120 px, not 100"),
        (["--gap", "120", "--regime", "policy"], "regime policy+expert, not policy"),
    ]
    for extra, message in cases:
        code, err = _in_process([*common, *extra, "--resume"], capsys)
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    import torch as th

    from intersection_adapt.agents.checkpoints import load_dqn

    other = load_dqn(DQN_BASE)
    with th.no_grad():
        next(other.q_net.parameters())[0, 0] += 1.0  # another network
    other.save(base)
    code, err = _in_process([*common, "--gap", "120", "--resume"], capsys)
    assert code == 2 and "sha256 differs" in err, err
    assert (out / "state.json").read_text() == state and not (out / "summary.json").exists()
    base.write_bytes(DQN_BASE.read_bytes() + b"\0")  # the same network in another file resumes
    assert _in_process([*common, "--gap", "120", "--resume"], capsys) == (0, "")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resumed"] and summary["base_sha256"] == checkpoint_weights_sha256(DQN_BASE)


def test_a_finished_run_is_refused_unless_forced_and_cannot_be_resumed(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    common = ["--base", "scratch", "--gap", "100", "--scenario", "smoke", "--steps", "300"]
    common += ["--no-progress", "--out", str(out)]
    assert _in_process(common, capsys) == (0, "")
    first = (out / "summary.json").read_text()
    code, err = _in_process(common, capsys)
    assert code == 2 and "--force" in err and (out / "summary.json").read_text() == first
    code, err = _in_process([*common, "--resume"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert (out / "summary.json").read_text() == first
    assert _in_process([*common, "--force"], capsys) == (0, "")
    again = json.loads((out / "summary.json").read_text())
    assert again["final_evaluation"] == json.loads(first)["final_evaluation"]  # same seed


def test_a_resume_whose_snapshot_is_gone_is_refused(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    common = ["--base", "scratch", "--gap", "100", "--scenario", "smoke", "--steps", "1500"]
    common += ["--no-progress", "--out", str(out)]
    assert _in_process(common, capsys, [InterruptAt(1000)])[0] == 130
    state = json.loads((out / "state.json").read_text())
    shutil.rmtree(out / state["snapshot"])
    code, err = _in_process([*common, "--resume"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize("damage", ["change", "add", "remove"])
def test_a_tampered_snapshot_is_refused_before_it_is_read(damage, tmp_path, capsys, monkeypatch):
    """A snapshot file changed, added or removed after ``state.json`` hashed it is refused in
    one line, before anything in it is unpickled; the untouched snapshot still resumes."""
    import pickle

    import numpy as np

    out = tmp_path / "run"
    common = ["--base", "scratch", "--gap", "100", "--scenario", "smoke", "--steps", "1500"]
    common += ["--no-progress", "--out", str(out)]
    assert _in_process(common, capsys, [InterruptAt(1000)])[0] == 130
    folder = out / json.loads((out / "state.json").read_text())["snapshot"]
    kept = (folder / "replay.npz").read_bytes()
    if damage == "change":
        (folder / "replay.npz").write_bytes(kept[:-1] + bytes([kept[-1] ^ 1]))
    elif damage == "add":
        (folder / "extra.pkl").write_bytes(b"")
    else:
        (folder / "replay.npz").unlink()

    def refuse(*_args, **_kwargs):
        raise AssertionError("the snapshot was read")

    with monkeypatch.context() as m:
        m.setattr(pickle, "load", refuse)
        m.setattr(np, "load", refuse)
        code, err = _in_process([*common, "--resume"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "is not the file the snapshot hashed" in err
    (folder / "replay.npz").write_bytes(kept)
    (folder / "extra.pkl").unlink(missing_ok=True)
    assert _in_process([*common, "--resume"], capsys) == (0, "")


def test_bad_input_through_python_m_is_one_line_exit_2_and_overwrites_nothing(tmp_path) -> None:
    """The ``python -m`` wiring of both error paths (argparse's and ``run_cli``'s); every other
    bad input is in tests/test_cli_inputs.py, in this process."""
    finished = tmp_path / "finished"
    finished.mkdir()
    (finished / "summary.json").write_text('{"kept": true}\n')
    cases = [
        ["--base", "dqn", "--gap", "wide", "--out", str(tmp_path / "unused")],
        ["--base", "dqn", "--gap", "120", "--out", str(finished)],
    ]
    for case in cases:
        res = _adapt(*case, "--scenario", "smoke")
        assert res.returncode == 2, (case, res.stderr)
        assert "Traceback" not in res.stderr, case
        assert len([x for x in res.stderr.splitlines() if x.strip()]) == 1, (case, res.stderr)
    assert (finished / "summary.json").read_text() == '{"kept": true}\n'
    assert not (tmp_path / "unused").exists()


@pytest.mark.parametrize("base", ["dqn", "bc"])
def test_shipped_base_still_meets_its_recorded_accuracy(base) -> None:
    """A regression guard on the checkpoint and the env: the recorded evaluation, exactly."""
    from intersection_adapt.agents.checkpoints import load_dqn
    from intersection_adapt.config import load_scenario
    from intersection_adapt.run.train import final_evaluation

    record = json.loads((CHECKPOINT_DIR / f"{base}-gap80.json").read_text())
    scenario = load_scenario("gap80")
    model = load_dqn(CHECKPOINT_DIR / f"{base}-gap80.zip")
    now, recorded = final_evaluation(model, scenario), record["final_evaluation"]
    assert {key: now[key] for key in recorded} == recorded  # the keys it was recorded with
    assert now["rejected_gaps_mean"] >= 0 and now["median_delay_s"] is not None  # issue 21's
    assert record["final_evaluation"]["accuracy"] >= (0.9 if base == "dqn" else 0.97)


def test_shipped_checkpoints_are_in_the_repository() -> None:
    for base in ("dqn", "bc"):
        assert (CHECKPOINT_DIR / f"{base}-gap80.zip").is_file()
        assert (CHECKPOINT_DIR / f"{base}-gap80.json").is_file()


def test_tensorboard_logs_the_training(tmp_path, capsys) -> None:
    pytest.importorskip("tensorboard")
    logs = tmp_path / "tb"
    argv = [
        "--base",
        "scratch",
        "--gap",
        "120",
        "--scenario",
        "smoke",
        "--steps",
        "400",
        "--out",
        str(tmp_path / "run"),
        "--no-progress",
        "--tensorboard",
        str(logs),
    ]
    assert _in_process(argv, capsys) == (0, "")
    events = list(logs.rglob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 0


TRANSFER_KEYS = {
    "jumpstart",
    "steps_to_reach",
    "steps_to_settle",
    "auc",
    "final_accuracy",
    "final_accuracy_ci",
    "transfer_ratio",
    "total_env_steps",
    "training_outcomes",
    "forgetting",
    "source_accuracy_after",
}


def test_every_run_writes_its_transfer_metrics_and_pairs_with_scratch(tmp_path, capsys) -> None:
    smoke = ["--gap", "120", "--scenario", "smoke", "--no-progress"]
    scratch, dqn = tmp_path / "scratch", tmp_path / "dqn"
    assert _in_process(["--base", "scratch", *smoke, "--out", str(scratch)], capsys) == (0, "")
    argv = ["--base", "dqn", *smoke, "--out", str(dqn), "--scratch-reference", str(scratch)]
    assert _in_process(argv, capsys) == (0, "")
    s = json.loads((scratch / "summary.json").read_text())["transfer"]
    d = json.loads((dqn / "summary.json").read_text())["transfer"]
    assert set(s) >= TRANSFER_KEYS and set(d) >= TRANSFER_KEYS
    assert s["jumpstart"] == 0.0 and s["transfer_ratio"] == 1.0 and s["forgetting"] is None
    assert d["scratch_auc"] == s["auc"] and d["transfer_ratio"] == pytest.approx(
        d["auc"] / s["auc"]
    )
    # jumpstart is against the same seed's fresh network on the same episodes
    assert d["scratch_initial_accuracy"] == s["initial_accuracy"]
    base_steps = json.loads(DQN_BASE.with_suffix(".json").read_text())["env_steps"]
    assert d["base_env_steps"] == base_steps and d["adapt_env_steps"] == 600
    assert d["total_env_steps"] == base_steps + 600  # the shipped base's record + this budget
    episodes = json.loads((dqn / "summary.json").read_text())["episodes"]
    assert sum(d["training_outcomes"].values()) <= episodes
    assert set(d["training_outcomes_by_behaviour"]) == {"policy", "expert"}
    assert d["training_outcomes_by_behaviour"]["expert"]["collision"] == 0  # the expert is safe
    assert d["forgetting"] == pytest.approx(
        d["source_accuracy_before"] - d["source_accuracy_after"]
    )


def test_a_scratch_reference_of_another_run_is_refused(tmp_path, capsys) -> None:
    other = tmp_path / "other"
    other.mkdir()
    shipped = ROOT / "results/family-v1/paper/gap120/policy+expert/seed1/scratch/summary.json"
    record = read_record(shipped)  # shipped records are packed: their scenario is shared
    assert (record["base"], record["seed"]) == ("scratch", 1)
    (other / "summary.json").write_text(json.dumps({**record, "gap_px": 120.0}))
    out = tmp_path / "dqn"
    argv = ["--base", "dqn", "--gap", "120", "--scenario", "smoke", "--out", str(out)]
    code, err = _in_process([*argv, "--scratch-reference", str(other)], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "is base scratch, seed 1, gap 120" in err and "need scratch, seed 0" in err
    code, err = _in_process([*argv, "--scratch-reference", str(tmp_path)], capsys)
    assert code == 2 and "no finished adaptation run" in err
    assert not out.exists() or not any(out.iterdir())


FAMILY_BASES = CHECKPOINT_DIR / "family"


def test_the_family_ships_a_dqn_and_a_bc_base_per_mode() -> None:
    for base in ("dqn", "bc"):
        for mode in ("paper", "none"):
            record = json.loads((FAMILY_BASES / f"{base}-gap80-{mode}.json").read_text())
            assert (FAMILY_BASES / f"{base}-gap80-{mode}.zip").is_file()
            assert record["settings"]["observation"]["flags"] == mode
            assert record["settings"]["name"] == "family" and record["dirty"] is False
            assert record["final_evaluation"]["accuracy"] >= 0.9


def test_the_family_paper_dqn_base_still_meets_its_recorded_accuracy() -> None:
    from intersection_adapt.agents.checkpoints import load_dqn
    from intersection_adapt.config import load_scenario
    from intersection_adapt.run.train import final_evaluation

    record = json.loads((FAMILY_BASES / "dqn-gap80-paper.json").read_text())
    model = load_dqn(FAMILY_BASES / "dqn-gap80-paper.zip")
    now, recorded = final_evaluation(model, load_scenario("family-v1")), record["final_evaluation"]
    assert {key: now[key] for key in recorded} == recorded  # the keys it was recorded with


@pytest.mark.parametrize(("mode", "gap"), [("paper", "160"), ("none", "140"), ("paper", "100")])
def test_adapt_picks_the_family_base_of_its_mode(mode, gap, tmp_path, capsys) -> None:
    family = Path(__file__).resolve().parents[2] / "scenarios" / "family-v1.toml"
    small = tmp_path / "family_small.toml"
    small.write_text(
        f'extends = "{family}"\n[evaluation]\ncurve_episodes = 10\nfinal_episodes = 20\n'
        "[adapt]\nsteps = 400\nlearning_starts = 100\neval_every_steps = 200\n"
    )
    out = tmp_path / "run"
    argv = ["--base", "dqn", "--gap", gap, "--flags", mode, "--scenario", str(small)]
    assert _in_process([*argv, "--out", str(out), "--no-progress"], capsys) == (0, "")
    summary = json.loads((out / "summary.json").read_text())
    zip_ = FAMILY_BASES / f"dqn-gap80-{mode}.zip"
    assert summary["base_checkpoint"] == f"checkpoints/family/dqn-gap80-{mode}.zip"
    assert summary["base_sha256"] == checkpoint_weights_sha256(zip_)
    assert summary["schema"] == 3
    assert set(summary["transfer"]) >= TRANSFER_KEYS
    base_steps = json.loads(zip_.with_suffix(".json").read_text())["env_steps"]
    assert summary["transfer"]["total_env_steps"] == base_steps + 400


def test_the_source_rule_is_where_forgetting_is_measured(tmp_path, capsys) -> None:
    """``--source-gap G``: the transfer block names G, and the accuracies back on the source
    are the base's and the adapted model's under G (here 120, with the 80-px paper base)."""
    from intersection_adapt.agents.checkpoints import load_dqn
    from intersection_adapt.config import load_scenario
    from intersection_adapt.run.train import final_evaluation

    family = Path(__file__).resolve().parents[2] / "scenarios" / "family-v1.toml"
    small = tmp_path / "family_small.toml"
    small.write_text(
        f'extends = "{family}"\n[evaluation]\ncurve_episodes = 10\nfinal_episodes = 40\n'
        "[adapt]\nsteps = 200\nlearning_starts = 100\neval_every_steps = 200\n"
    )
    zip_ = FAMILY_BASES / "dqn-gap80-paper.zip"
    out = tmp_path / "run"
    argv = ["--base", "dqn", "--gap", "160", "--source-gap", "120", "--flags", "paper"]
    argv += ["--scenario", str(small), "--base-checkpoint", str(zip_), "--out", str(out)]
    assert _in_process([*argv, "--no-progress"], capsys) == (0, "")
    transfer = json.loads((out / "summary.json").read_text())["transfer"]
    source = load_scenario(small).with_flags("paper").with_gap(120.0)
    before = final_evaluation(load_dqn(zip_), source)["accuracy"]
    assert transfer["source_gap_px"] == 120.0
    assert transfer["source_accuracy_before"] == before
    assert before != final_evaluation(load_dqn(zip_), source.with_gap(80.0))["accuracy"]
    assert {"rejected_gaps_mean", "frozen_share", "median_delay_s"} <= set(transfer)


PATIENT_BASES = CHECKPOINT_DIR / "family-v2"


def test_the_patient_family_keeps_every_base_and_ships_only_learnt_ones() -> None:
    import csv

    rows = list(csv.DictReader((PATIENT_BASES / "bases" / "bases.csv").open()))

    def key(r: dict) -> tuple:
        return r["base"], r["flags"], r["source_gap_px"]

    assert len(rows) == 2 * 2 * 2 * 5  # modes x sources x kinds x seeds
    for r in rows:
        folder = PATIENT_BASES / "bases" / r["flags"] / f"gap{r['source_gap_px']}" / r["base"]
        record = json.loads((folder / f"seed{r['seed']}" / "summary.json").read_text())
        assert record["final_evaluation"]["accuracy"] == float(r["accuracy"])
        assert (r["learnt"] == "True") == (float(r["accuracy"]) >= 0.9)
        shipped = PATIENT_BASES / f"{r['base']}-gap{r['source_gap_px']}-{r['flags']}.zip"
        if r["shipped"] == "True":
            kept = (folder / f"seed{r['seed']}" / "model.zip").read_bytes()
            assert shipped.read_bytes() == kept and r["learnt"] == "True"
        cell = [o for o in rows if (o["base"], o["flags"], o["source_gap_px"]) == key(r)]
        assert shipped.exists() == any(o["learnt"] == "True" for o in cell)


def test_the_patient_paper_bc_base_still_meets_its_recorded_accuracy() -> None:
    from intersection_adapt.agents.checkpoints import load_dqn
    from intersection_adapt.config import load_scenario
    from intersection_adapt.run.train import final_evaluation

    record = json.loads((PATIENT_BASES / "bc-gap80-paper.json").read_text())
    model = load_dqn(PATIENT_BASES / "bc-gap80-paper.zip")
    scenario = load_scenario("family-v2").with_flags("paper")
    now, recorded = final_evaluation(model, scenario), record["final_evaluation"]
    assert {key: now[key] for key in recorded} == recorded
    assert recorded["accuracy"] >= 0.9 and scenario.rule.patience_gaps == 2
