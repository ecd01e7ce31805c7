"""Ensemble runs: batched member evaluations equal single ones, and every member's run folder,
model and record are a single run's."""

import json
from dataclasses import asdict

import pytest

from intersection_adapt import adapt
from intersection_adapt.agents.checkpoints import load_dqn
from intersection_adapt.agents.dqn import RegimeDQN, new_dqn
from intersection_adapt.agents.ensemble import EnsembleDQN
from intersection_adapt.cli import run_cli
from intersection_adapt.config import load_scenario
from intersection_adapt.run.adapt import AdaptRequest, prepare
from intersection_adapt.run.evaluate import evaluate_batched, greedy_batch
from intersection_adapt.run.folder import RunDir
from intersection_adapt.run.together import adapt_together, evaluate_members, train_together
from intersection_adapt.run.train import TrainRun, final_evaluation
from intersection_adapt.run.vecenv import make_vec_env
from intersection_adapt.seeds import eval_seeds

SMOKE = load_scenario("smoke")
ARTIFACTS = ("model.zip", "curve.csv", "summary.json", "scenario.json")


def _members(seeds) -> list[RegimeDQN]:
    out = []
    for s in seeds:
        m = new_dqn(make_vec_env(SMOKE), SMOKE, s, stream="dqn_train")
        m.set_regime("random+expert", 80.0, SMOKE)
        out.append(m)
    return out


def test_batched_member_evaluations_equal_each_networks_own() -> None:
    ens = EnsembleDQN(_members([0, 1, 2]), SMOKE, [0, 1, 2], "dqn_train")
    ens.learn(400)  # the members have moved apart
    seeds = eval_seeds(SMOKE.evaluation.seed_offset, 3, 30)
    together = evaluate_members(ens.q, SMOKE, seeds)
    alone = [evaluate_batched(greedy_batch(m), SMOKE, seeds) for m in ens.sync()]
    assert together == alone
    assert len({asdict(r)["mean_return"] for r in alone}) > 1  # the members do differ


@pytest.fixture(scope="module")
def bases(tmp_path_factory):
    """Two DQN bases of the smoke scenario trained as one ensemble (400 env steps each)."""
    root = tmp_path_factory.mktemp("bases")
    runs = []
    for seed in (3, 5):
        out = RunDir(root / f"seed{seed}")
        out.prepare()
        runs.append(TrainRun("dqn", SMOKE, seed, 400, out, command=f"test seed {seed}"))
    return runs, train_together(runs)


def test_each_trained_member_writes_a_single_runs_folder_and_record(bases) -> None:
    runs, records = bases
    for k, (run, record) in enumerate(zip(runs, records, strict=True)):
        for name in ARTIFACTS:
            assert run.out.file(name).stat().st_size > 0, name
        assert not run.out.file("curve.png").exists()  # figures are drawn on demand
        assert run.out.file("summary.json").read_text() == record.to_json()
        assert record.ensemble == {"members": 2, "index": k, "seeds": [3, 5]}
        assert (record.seed, record.env_steps, record.command) == (run.seed, 400, run.command)
        steps = [line.split(",")[0] for line in run.out.file("curve.csv").read_text().split()]
        assert steps == ["steps", "0", "400"]  # at the start and at the end
        model = load_dqn(run.out.file("model.zip"), make_vec_env(SMOKE), cls=RegimeDQN)
        assert final_evaluation(model, SMOKE) == record.final_evaluation  # it scores its record
        assert model.num_timesteps == 400


def test_a_members_first_curve_point_is_its_fresh_networks_evaluation(bases) -> None:
    runs, _ = bases
    ev = SMOKE.evaluation
    seeds = eval_seeds(ev.seed_offset, ev.curve_block, ev.curve_episodes)
    fresh = new_dqn(make_vec_env(SMOKE), SMOKE, runs[1].seed, stream="dqn_train")
    first = runs[1].out.file("curve.csv").read_text().splitlines()[1].split(",")
    want = evaluate_batched(greedy_batch(fresh), SMOKE, seeds)
    assert float(first[3]) == want.accuracy and float(first[7]) == want.mean_return


def test_adaptations_retrain_together_and_an_exported_member_retrains_alone(
    bases, tmp_path, capsys
) -> None:
    runs, _ = bases
    member = runs[0].out.file("model.zip")
    requests = [
        AdaptRequest(
            base="dqn",
            gap=120.0,
            seed=s,
            base_checkpoint=member,
            scenario="smoke",
            out=tmp_path / f"adapt{s}",
            no_progress=True,
        )
        for s in (0, 1)
    ]
    adapt_runs = [prepare(r, f"test adapt {r.seed}") for r in requests]
    records = adapt_together(adapt_runs)
    for k, (run, record) in enumerate(zip(adapt_runs, records, strict=True)):
        assert run.out.file("summary.json").read_text() == record.to_json()
        assert record.ensemble == {"members": 2, "index": k, "seeds": [0, 1]}
        assert record.env_steps == 600 and record.regime == "policy+expert"
        assert record.transfer.adapt_env_steps == 600
        assert record.transfer.base_env_steps == 400  # from the member's record beside it
        assert (run.out.file("command.txt").read_text(), record.gap_px) == (run.command + "\n", 120)
    # the exported base member through the command line, alone
    out = tmp_path / "alone"
    argv = ["--base", "dqn", "--gap", "120", "--scenario", "smoke", "--seed", "0"]
    argv += ["--base-checkpoint", str(member), "--out", str(out), "--no-progress"]
    assert run_cli(adapt.main, argv) == 0, capsys.readouterr().err
    alone = json.loads((out / "summary.json").read_text())
    assert alone["ensemble"] is None and alone["base_sha256"] == records[0].base_sha256


def test_runs_that_differ_in_what_an_ensemble_shares_are_refused(bases, tmp_path) -> None:
    runs, _ = bases
    other = TrainRun("dqn", SMOKE, 9, 800, runs[0].out)
    with pytest.raises(ValueError, match="must share steps"):
        train_together([runs[0], other])
    with pytest.raises(ValueError, match="DQN bases"):
        train_together([TrainRun("bc", SMOKE, 0, 400, runs[0].out)])


def _keep_best() -> object:
    import dataclasses

    train = dataclasses.replace(SMOKE.train, keep_best=True, eval_every_steps=200)
    return dataclasses.replace(SMOKE, train=train)


def _latest_best(points) -> int:
    best = max(p.accuracy for p in points)
    return [p.steps for p in points if p.accuracy == best][-1]


def test_kept_best_members_are_their_best_curve_points_networks(tmp_path) -> None:
    """With ``keep_best`` each member's saved model re-scores, on the curve's episodes, the
    point it was selected at (the latest of the highest accuracy), and its record says which;
    at least one member's best is not its last point, so a model left at the end fails."""
    from intersection_adapt.records.curves import from_csv

    scenario = _keep_best()
    runs = []
    for seed in (0, 1, 2):
        out = RunDir(tmp_path / f"seed{seed}")
        out.prepare()
        runs.append(TrainRun("dqn", scenario, seed, 800, out))
    records = train_together(runs)
    ev = scenario.evaluation
    seeds = eval_seeds(ev.seed_offset, ev.curve_block, ev.curve_episodes)
    not_last = 0
    for run, record in zip(runs, records, strict=True):
        points = from_csv(run.out.file("curve.csv").read_text())
        assert record.selected_steps == _latest_best(points)
        chosen = next(p for p in points if p.steps == record.selected_steps)
        model = load_dqn(run.out.file("model.zip"), make_vec_env(scenario), cls=RegimeDQN)
        got = evaluate_batched(greedy_batch(model), scenario, seeds)
        assert (got.accuracy, got.mean_return) == (chosen.accuracy, chosen.mean_return)
        assert record.env_steps == 800 and model.num_timesteps == 800
        not_last += record.selected_steps != points[-1].steps
    assert not_last >= 1


def _weights(path) -> list:
    model = load_dqn(path)
    return [p.detach().numpy() for p in model.policy.parameters()]


def test_a_run_is_bit_identical_alone_and_in_ensembles_of_3_and_8(tmp_path) -> None:
    """Base seed 4 trained alone (K = 1), third of 3 and sixth of 8, then adapted alone and
    second of 3: its curves, records (every measured key) and weights are equal, bit for
    bit; the other members differ from it, so a shared stream would fail."""
    import numpy as np

    from intersection_adapt.analysis.compare import identical

    placements = {"alone": [4], "three": [0, 1, 4], "eight": [0, 1, 2, 3, 5, 4, 6, 7]}
    folders = {}
    for name, seeds in placements.items():
        runs = []
        for s in seeds:
            out = RunDir(tmp_path / name / "bases" / f"seed{s}")
            out.prepare()
            runs.append(TrainRun("dqn", SMOKE, s, 400, out, command="test"))
        train_together(runs)
        folders[name] = tmp_path / name / "bases" / "seed4"
    for name, seeds in (("alone", [0]), ("three", [2, 0, 1])):
        base = folders[name] / "model.zip"
        requests = [
            AdaptRequest(
                base="dqn",
                gap=120.0,
                seed=s,
                base_checkpoint=base,
                scenario="smoke",
                out=tmp_path / name / "adapt" / f"seed{s}",
                no_progress=True,
            )
            for s in seeds
        ]
        adapt_together([prepare(r, "test") for r in requests])
    for other in ("three", "eight"):
        compared, problems = identical(tmp_path / "alone" / "bases", tmp_path / other / "bases")
        assert compared == 2 and problems == [], (other, problems)  # seed4's record and curve
        for a, b in zip(
            _weights(folders["alone"] / "model.zip"),
            _weights(folders[other] / "model.zip"),
            strict=True,
        ):
            np.testing.assert_array_equal(a, b)
    compared, problems = identical(tmp_path / "alone" / "adapt", tmp_path / "three" / "adapt")
    # the bases are the same weights in two folders: only the path differs, not base_sha256
    assert compared == 2 and problems == ["seed0/summary.json: base_checkpoint differ"]
    for a, b in zip(
        _weights(tmp_path / "alone" / "adapt" / "seed0" / "model.zip"),
        _weights(tmp_path / "three" / "adapt" / "seed0" / "model.zip"),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)
    _, differ = identical(
        tmp_path / "eight" / "bases" / "seed4", tmp_path / "eight" / "bases" / "seed5"
    )
    assert differ, "members of one ensemble must differ"
