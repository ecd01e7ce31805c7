"""The sweep runner: its plan, and the same summaries through the local pool and through Ray."""

import json
from pathlib import Path

import pytest

from intersection_adapt import provenance
from intersection_adapt.cli import UsageError
from intersection_adapt.studies import StudyRun, plan, run_task
from intersection_adapt.studies.executors import groups
from intersection_adapt.study import main

CLEAN = {"commit": "a" * 40, "dirty": False}
SMOKE_STUDY = ["--seeds", "2", "--scenario", "smoke", "--target-scenario", "smoke", "--allow-mixed"]


def test_plan_has_two_phases_per_seed(tmp_path) -> None:
    first, second = plan(StudyRun([0, 1], tmp_path, "smoke", "gap120"))
    assert sorted(t.name for t in first) == [
        "mc-q",
        "seed0/train-bc",
        "seed0/train-dqn",
        "seed1/train-bc",
        "seed1/train-dqn",
    ]
    assert len(second) == 2 * 3 + 2 * 2
    assert {t.base for t in second if t.kind == "adapt"} == {"dqn", "bc", "scratch"}


def test_a_failed_task_is_reported_not_raised(tmp_path) -> None:
    (task,) = [
        t for t in plan(StudyRun([0], tmp_path, "smoke", "smoke"))[1] if t.name == "seed0/adapt-dqn"
    ]
    result = run_task(task)  # its base was never trained
    assert result["status"].startswith("failed (UsageError: checkpoint")
    assert "does not exist" in result["status"]
    assert "Traceback" in (Path(task.out) / "error.txt").read_text()
    assert not (Path(task.out) / "summary.json").exists()


def _summaries(root: Path) -> dict[str, object]:
    out = {}
    for path in sorted(root.rglob("summary.json")):
        data = json.loads(path.read_text())
        keep = {
            k: data[k]
            for k in ("final_evaluation", "episodes", "env_steps", "mse_both", "states")
            if k in data
        }
        if "curve" in data:
            keep["curve"] = data["curve"]
        out[str(path.relative_to(root))] = keep
    return out


@pytest.fixture(scope="module")
def local_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local")
    assert main([*SMOKE_STUDY, "--out", str(out)]) == 0
    return out


def test_sweep_is_resumable(local_run) -> None:
    before = (local_run / "seed0" / "train-dqn" / "summary.json").read_text()
    assert main([*SMOKE_STUDY, "--out", str(local_run)]) == 0
    record = json.loads((local_run / "study.json").read_text())
    assert {t["status"] for t in record["tasks"]} == {"skipped"}
    assert (local_run / "seed0" / "train-dqn" / "summary.json").read_text() == before


def test_runs_of_one_configuration_train_as_ensembles(local_run) -> None:
    """The smoke study's DQN bases, and each base kind's adaptations, trained as ensembles of
    its 2 seeds ([sim] ensemble_size 8); BC bases alone (their records say so)."""
    for seed in (0, 1):
        for name in ("train-dqn", "adapt-dqn", "adapt-bc", "adapt-scratch", "train-bc"):
            path = local_run / f"seed{seed}" / name / "summary.json"
            membership = json.loads(path.read_text())["ensemble"]
            want = None if name == "train-bc" else {"members": 2, "index": seed, "seeds": [0, 1]}
            assert membership == want, (seed, name)
        summary = json.loads((local_run / f"seed{seed}" / "adapt-dqn" / "summary.json").read_text())
        assert summary["base_checkpoint"].endswith(f"seed{seed}/train-dqn/model.zip")


def test_groups_fill_ensembles_of_one_key_and_leave_the_rest_alone(tmp_path) -> None:
    tasks = plan(StudyRun([0, 1, 2], tmp_path, "smoke", "smoke"))[0]
    units = groups(tasks, 2)
    dqn = [[t.name for t in u] for u in units if u[0].name.endswith("train-dqn")]
    assert dqn == [["seed0/train-dqn", "seed1/train-dqn"], ["seed2/train-dqn"]]
    assert all(len(u) == 1 for u in units if not u[0].name.endswith("train-dqn"))
    assert [len(u) for u in groups(tasks, 1)] == [1] * len(tasks)  # --ensemble 1: one by one
    done = Path(tasks[0].out)  # seed0/train-dqn finished: it never joins a group
    done.mkdir(parents=True)
    (done / "summary.json").write_text("{}")
    dqn = [[t.name for t in u] for u in groups(tasks, 8) if u[0].name.endswith("train-dqn")]
    assert dqn == [["seed0/train-dqn"], ["seed1/train-dqn", "seed2/train-dqn"]]


def test_a_resumed_study_reruns_only_the_unfinished_member(local_run, tmp_path) -> None:
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(local_run, out)
    (out / "seed1" / "train-dqn" / "summary.json").unlink()
    assert main([*SMOKE_STUDY, "--out", str(out)]) == 0
    record = json.loads((out / "study.json").read_text())
    statuses = {t["task"]: t["status"] for t in record["tasks"]}
    assert statuses.pop("seed1/train-dqn") == "done"
    assert set(statuses.values()) == {"skipped"}
    again = json.loads((out / "seed1" / "train-dqn" / "summary.json").read_text())
    assert again["ensemble"] == {"members": 1, "index": 0, "seeds": [1]}  # partner finished
    # an ensemble of one gives the numbers it gave beside its partner, bit for bit
    from intersection_adapt.analysis.compare import identical

    compared, problems = identical(local_run / "seed1" / "train-dqn", out / "seed1" / "train-dqn")
    assert compared == 2 and problems == []


def test_ray_executor_gives_the_same_summaries(local_run, tmp_path) -> None:
    """The local run's copy with three records removed (an ensemble unit of two DQN
    adaptations and a BC base, trained alone) is resumed through Ray: it reruns exactly those,
    and their summaries equal the local pool's."""
    import os
    import shutil

    ray = pytest.importorskip("ray")
    out = tmp_path / "ray"
    shutil.copytree(local_run, out)
    rerun = ["seed0/adapt-dqn", "seed1/adapt-dqn", "seed1/train-bc"]
    for name in rerun:
        (out / name / "summary.json").unlink()
    assert main([*SMOKE_STUDY, "--out", str(out), "--executor", "ray"]) == 0
    statuses = {
        t["task"]: t["status"] for t in json.loads((out / "study.json").read_text())["tasks"]
    }
    assert sorted(t for t, status in statuses.items() if status == "done") == rerun
    local, remote = _summaries(local_run), _summaries(out)
    assert len(local) == 2 * 5 + 2 * 2 + 1
    assert local == remote
    niceness = ray.get(ray.remote(num_cpus=1)(lambda: os.nice(0)).remote())
    assert niceness == os.nice(0)  # the cluster's workers run at this process's priority


@pytest.mark.parametrize(
    ("here", "earlier", "refused"),
    [
        (CLEAN, None, False),  # a clean tree, nothing earlier
        ({"commit": "a" * 40, "dirty": True}, None, True),  # a dirty tree
        (CLEAN, {"commit": "b" * 40, "dirty": False}, True),  # results from another commit
        (CLEAN, {"commit": "a" * 40 + "-dirty"}, True),  # an old-style dirty record
        (CLEAN, {"settings": {}}, True),  # a record with no commit
        (CLEAN, CLEAN, False),  # the same clean commit: resuming is fine
    ],
)
def test_study_refuses_mixed_provenance(tmp_path, monkeypatch, here, earlier, refused) -> None:
    monkeypatch.setattr(provenance, "provenance", lambda: dict(here))
    if earlier is not None:
        done = tmp_path / "seed0" / "train-dqn"
        done.mkdir(parents=True)
        (done / "summary.json").write_text(json.dumps(earlier))
    argv = [
        "--seeds",
        "1",
        "--out",
        str(tmp_path),
        "--scenario",
        "smoke",
        "--target-scenario",
        "smoke",
    ]
    if refused:
        with pytest.raises(UsageError, match="refusing to mix"):
            main(argv)
        with pytest.raises(UsageError, match="refusing to mix"):
            main([*argv, "--executor", "local"])
    else:
        monkeypatch.setattr("intersection_adapt.studies.executors.execute", lambda *a, **k: [])
        assert main(argv) == 0
        record = json.loads((tmp_path / "study.json").read_text())
        assert record["commit"] == here["commit"] and record["command"].startswith("python -m")


def test_the_transfer_plan_runs_scratch_first_and_pairs_every_base_with_it(tmp_path) -> None:
    first, second = plan(StudyRun([0, 1, 2, 3, 4, 5], tmp_path, "family-v1", design="transfer"))
    # headline: 2 modes x 2 targets x 6 seeds; scratch first, then dqn and bc
    assert len(first) == 2 * 2 * 6 and {t.base for t in first} == {"scratch"}
    headline = [t for t in second if t.regime == "policy+expert"]
    ablation = [t for t in second if t.regime != "policy+expert"]
    assert len(headline) == 2 * 2 * 6 * 2
    # ablation: dqn and bc, paper flags, target 120, two regimes, the first 5 seeds only
    assert len(ablation) == 2 * 2 * 5 and {t.seed for t in ablation} == set(range(5))
    assert {(t.flags, t.gap) for t in ablation} == {("paper", 120.0)}
    scratch_dirs = {t.out for t in first}
    for t in second:
        assert t.scratch in scratch_dirs
        ref = next(s for s in first if s.out == t.scratch)
        assert (ref.seed, ref.flags, ref.gap) == (t.seed, t.flags, t.gap)
    names = [t.name for phase in (first, second) for t in phase]
    assert len(set(names)) == len(names)
    assert "none/gap160/policy+expert/seed3/bc" in names


def test_the_bases_plan_trains_every_mode_source_and_kind_per_seed(tmp_path) -> None:
    """The patience family's ``[base_study]``: 2 modes x 2 sources x 2 kinds x 2 seeds, DQN
    first, the 80 rule's cells before the 160 rule's; each task's scenario is the family's on
    its own source rule and mode, patience kept; the DQN seeds of one cell form one ensemble,
    BC bases run alone."""
    (tasks,) = plan(StudyRun([0, 1], tmp_path, "family", design="bases"))
    assert len(tasks) == 2 * 2 * 2 * 2 and len({t.name for t in tasks}) == len(tasks)
    assert [t.base for t in tasks] == ["dqn"] * 8 + ["bc"] * 8
    assert [t.gap for t in tasks[:8]] == [80.0] * 4 + [160.0] * 4
    assert "none/gap160/bc/seed1" in {t.name for t in tasks}
    for t in tasks:
        run = t.train_run()
        assert run.scenario.rule.gap_px == t.gap and run.scenario.rule.patience_gaps == 2
        assert run.scenario.observation.flags == t.flags and run.seed == t.seed
        assert run.base == t.base and Path(t.out) == tmp_path / t.name
    units = [[t.name for t in u] for u in groups(tasks, 8)]
    assert ["paper/gap160/dqn/seed0", "paper/gap160/dqn/seed1"] in units
    assert sum(len(u) == 2 for u in units) == 4 and sum(len(u) == 1 for u in units) == 8


def test_a_bases_study_trains_each_source_rule_and_refuses_an_unreachable_one(tmp_path) -> None:
    """Two DQN seeds per source rule, each cell one ensemble; the records carry the source
    rule and the mode. A source wider than the scene spawns fails in one line, before work."""
    from intersection_adapt.cli import run_cli

    smoke = Path(__file__).resolve().parents[2] / "scenarios" / "smoke.toml"
    scenario = tmp_path / "bases.toml"
    table = '[base_study]\nmodes = ["paper"]\nkinds = ["dqn"]\nsources_px = [80.0, 120.0]\n'
    scenario.write_text(f'extends = "{smoke}"\n{table}')
    out = tmp_path / "out"
    argv = ["--design", "bases", "--scenario", str(scenario), "--seeds", "2", "--allow-mixed"]
    assert main([*argv, "--out", str(out)]) == 0
    for gap in (80, 120):
        for seed in (0, 1):
            record = json.loads((out / f"paper/gap{gap}/dqn/seed{seed}/summary.json").read_text())
            assert record["gap_px"] == gap and record["settings"]["observation"]["flags"] == "paper"
            assert record["ensemble"] == {"members": 2, "index": seed, "seeds": [0, 1]}
    wide = tmp_path / "wide.toml"
    wide.write_text(f'extends = "{smoke}"\n[base_study]\nsources_px = [80.0, 100000.0]\n')
    again = tmp_path / "again"
    assert run_cli(main, ["--design", "bases", "--scenario", str(wide), "--out", str(again)]) == 2
    assert not again.exists() or not any(again.iterdir())


def test_the_power_plan_is_the_issues_design(tmp_path) -> None:
    """``[power_study]`` of the family: 240 headline runs (2 directions x 2 modes x 3 kinds x 20),
    60 in the middle direction (x 10) and 80 ablation runs (2 new regimes x 2 directions x 2
    kinds x 5 bases x 2 seeds); the headline first, its scratch runs before its base runs, then
    the middle direction's scratch runs, then the rest; every base run is paired with the
    scratch run of its seed, cell and target, and retrains its own base of the bases study."""
    phases = plan(StudyRun([0], tmp_path, "family", design="power"))
    assert [len(p) for p in phases] == [80, 160, 20, 120]
    assert {t.base for t in phases[0] + phases[2]} == {"scratch"}
    assert {t.gap for t in phases[2]} == {120.0} and 120.0 not in {t.gap for t in phases[1]}
    assert {t.regime for t in phases[1]} == {"policy+expert"}
    scratch, rest = phases[0] + phases[2], phases[1] + phases[3]
    headline = [t for t in rest if t.regime == "policy+expert" and t.gap != 120]
    middle = [t for t in rest + scratch if (t.source_gap, t.gap) == (80.0, 120.0)]
    ablation = [t for t in rest if t.regime != "policy+expert"]
    assert len(scratch) == 2 * 2 * 20 + 2 * 10 and {t.base for t in scratch} == {"scratch"}
    assert len(headline) + sum(t.gap != 120 for t in scratch) == 240
    assert len(middle) == 2 * 3 * 10 and len(ablation) == 80
    assert {t.regime for t in ablation} == {"policy", "random+expert"}
    assert {t.flags for t in ablation} == {"paper"} and {t.base for t in ablation} == {"dqn", "bc"}
    by_dir = {t.out: t for t in scratch}
    bases_dir = Path(__file__).resolve().parents[2] / "checkpoints" / "family-v2" / "bases"
    for t in rest:
        if t.regime == "policy+expert":
            ref = by_dir[t.scratch]
            assert (ref.seed, ref.flags, ref.gap, ref.source_gap) == (
                t.seed,
                t.flags,
                t.gap,
                t.source_gap,
            )
        b = int(t.name.split("/base")[1].split("/")[0])
        want = bases_dir / t.flags / f"gap{t.source_gap:g}" / t.base / f"seed{b}" / "model.zip"
        assert Path(t.checkpoint) == want
    cell = [t for t in rest if t.name.startswith("none/160-80/policy+expert/bc/")]
    assert sorted(t.seed for t in cell) == list(range(20))  # one retraining seed per run
    assert len({t.checkpoint for t in cell}) == 5 and len({t.ensemble_key() for t in cell}) == 1
    names = [t.name for t in scratch + rest]
    assert len(set(names)) == len(names) and "paper/160-80/policy/dqn/base4/seed9" in names


def test_the_pilot_plan_runs_scratch_long_on_every_target(tmp_path) -> None:
    (tasks,) = plan(StudyRun([0], tmp_path, "family", design="pilot"))
    assert len(tasks) == 2 * 2 * 5 and {t.base for t in tasks} == {"scratch"}
    assert {(t.source_gap, t.gap) for t in tasks} == {(80.0, 160.0), (160.0, 80.0)}
    assert {t.steps for t in tasks} == {1_000_000} and {t.seed for t in tasks} == set(range(5))
    assert tasks[0].adapt_run().steps == 1_000_000  # the pilot's budget, not [adapt] steps


def test_a_mismatched_ensemble_runs_as_one_ensemble_per_base(tmp_path, monkeypatch) -> None:
    """BC bases of different data sizes differ in Adam steps: the cell's 20 runs then train as
    5 ensembles of the 4 runs of each base."""
    from intersection_adapt.agents.ensemble import EnsembleMismatch
    from intersection_adapt.studies import executors
    from intersection_adapt.studies.tasks import TransferTask

    rest = plan(StudyRun([0], tmp_path, "family", design="power"))[1]  # the headline's bases
    cell = [t for t in rest if t.name.startswith("paper/80-160/policy+expert/bc/")]
    together = []

    def run_together(cls, members):
        if len({m.checkpoint for m in members}) > 1:
            raise EnsembleMismatch("members have taken different numbers of Adam steps")
        together.append([m.seed for m in members])

    monkeypatch.setattr(TransferTask, "run_together", classmethod(run_together))
    results = executors.run_group(cell)
    assert together == [[4 * i + r for r in range(4)] for i in range(5)]
    assert [r["ensemble"] for r in results] == [4] * 20 and {r["status"] for r in results} == {
        "done"
    }


def test_the_power_study_refuses_missing_bases_before_any_work(tmp_path) -> None:
    from intersection_adapt.cli import run_cli

    scenario = tmp_path / "power.toml"
    family = Path(__file__).resolve().parents[2] / "scenarios" / "family.toml"
    scenario.write_text(f'extends = "{family}"\n[power_study]\nbases_dir = "{tmp_path}/none"\n')
    out = tmp_path / "out"
    argv = ["--design", "power", "--scenario", str(scenario), "--out", str(out), "--allow-mixed"]
    assert run_cli(main, argv) == 2
    assert not out.exists() or not any(out.iterdir())


def test_the_transfer_study_refuses_missing_bases_before_any_work(tmp_path) -> None:
    scenario = tmp_path / "fam.toml"
    family = Path(__file__).resolve().parents[2] / "scenarios" / "family-v1.toml"
    scenario.write_text(f'extends = "{family}"\nbases_folder = "nowhere"\n')
    out = tmp_path / "out"
    argv = ["--design", "transfer", "--scenario", str(scenario), "--out", str(out)]
    from intersection_adapt.cli import run_cli

    assert run_cli(main, [*argv, "--allow-mixed"]) == 2
    assert not any(p.is_dir() for p in out.glob("*"))


def test_a_failed_ensemble_fails_its_members_and_a_mismatch_runs_them_alone(
    tmp_path, monkeypatch
) -> None:
    from intersection_adapt.agents.ensemble import EnsembleMismatch
    from intersection_adapt.studies import executors
    from intersection_adapt.studies.tasks import TrainTask

    tasks = [t for t in plan(StudyRun([0, 1], tmp_path, "smoke", "smoke"))[0] if t.kind == "train"]
    group = [t for t in tasks if t.base == "dqn"]

    def boom(cls, members):
        raise RuntimeError("out of memory")

    monkeypatch.setattr(TrainTask, "run_together", classmethod(boom))
    results = executors.run_group(group)
    assert [r["status"] for r in results] == ["failed (RuntimeError: out of memory)"] * 2
    assert all(r["ensemble"] == 2 for r in results)
    for task in group:
        assert "out of memory" in (Path(task.out) / "error.txt").read_text()

    def refuse(cls, members):
        raise EnsembleMismatch("members differ in gamma")

    ran = []
    monkeypatch.setattr(TrainTask, "run_together", classmethod(refuse))
    monkeypatch.setattr(executors, "run_task", lambda t: ran.append(t.name) or {"task": t.name})
    results = executors.run_group(group)
    assert ran == [t.name for t in group]  # one after another (here each refused again)
    assert [r["alone"] for r in results] == ["members differ in gamma"] * 2


def test_a_base_task_records_the_study_command_and_shows_no_progress_bar(tmp_path) -> None:
    """The command reached ``TrainRun`` as its sixth positional field, ``progress``, once:
    every base record's ``command`` was empty and the bar was on."""
    from intersection_adapt.studies.tasks import TrainTask

    task = TrainTask(str(tmp_path / "seed0/train-dqn"), "smoke", command="study --seeds 1")
    run = task.train_run()
    assert run.command == "study --seeds 1 (task seed0/train-dqn)"
    assert run.progress is False


def _interventions_plan(tmp_path):
    from intersection_adapt.studies import Design

    return plan(StudyRun([0], tmp_path, "family-interventions", design=Design.INTERVENTIONS))


def test_the_intervention_plan_retrains_every_variant_of_every_base_with_shared_seeds(
    tmp_path,
) -> None:
    (truth,), variants, runs = _interventions_plan(tmp_path)
    assert truth.name == "ground-truth" and truth.flags == "paper"
    assert len(variants) == 2 * 5 * 10 and len(runs) == 2 * 5 * 10 * 10
    names = [t.name for t in [truth, *variants, *runs]]
    assert len(set(names)) == len(names)
    kinds = {(t.ladder, t.level) for t in variants}
    assert kinds == {
        ("base", 0.0),
        ("value", 1.8),
        ("value", 3.6),
        ("value", 7.2),
        ("advantage", 1.2),
        ("advantage", 2.4),
        ("advantage", 4.7),
        ("head", 0.0),
        ("shrink", 0.8),
        ("shrink", 0.4),
    }
    root = Path(__file__).resolve().parents[2] / "checkpoints" / "family-v2" / "bases"
    v = {t.name: t for t in variants}
    assert v["variants/paper/160-80/base3/value-3.6"].checkpoint == str(
        root / "paper" / "gap160" / "dqn" / "seed3" / "model.zip"
    )
    assert v["variants/paper/80-160/base0/shrink-0.4"].noise == 0.1
    assert {t.table for t in variants} == {str(tmp_path / "ground-truth" / "ground_truth.npz")}
    seeds: dict[tuple, set] = {}
    for t in runs:
        mode, cell, base, variant, _ = t.name.split("/")
        source, target = (float(g) for g in cell.split("-"))
        assert (mode, t.gap, t.source_gap, t.base, t.regime) == (
            "paper",
            target,
            source,
            "dqn",
            "policy+expert",
        )
        folder = tmp_path / "variants" / mode / cell / base / variant
        assert t.checkpoint == str(folder / "model.zip")
        seeds.setdefault((cell, base), set()).add((variant, t.seed))
    for (_cell, base), pairs in seeds.items():
        i = int(base.removeprefix("base"))
        by_variant: dict[str, set] = {}
        for variant, s in pairs:
            by_variant.setdefault(variant, set()).add(s)
        assert len(by_variant) == 10
        assert all(s == set(range(10 * i, 10 * i + 10)) for s in by_variant.values()), base


def test_the_intervention_study_refuses_missing_bases_and_foreign_rules(tmp_path, capsys) -> None:
    from intersection_adapt.cli import run_cli

    family = Path(__file__).resolve().parents[2] / "scenarios" / "family-interventions.toml"
    out = tmp_path / "out"
    argv = ["--design", "interventions", "--out", str(out), "--allow-mixed", "--scenario"]
    missing = tmp_path / "missing.toml"
    missing.write_text(f'extends = "{family}"\n[intervention_study]\nbases_dir = "{tmp_path}/no"\n')
    assert run_cli(main, [*argv, str(missing)]) == 2
    assert "of the 10 bases the intervention study changes are missing" in capsys.readouterr().err
    foreign = tmp_path / "foreign.toml"
    foreign.write_text(f'extends = "{family}"\n[intervention_study]\ndirections = ["80-120"]\n')
    assert run_cli(main, [*argv, str(foreign)]) == 2
    err = capsys.readouterr().err.strip()
    assert "direction 80-120: the ground truth's rules are 80 and 160 px" in err
    assert len(err.splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())


def test_an_intervention_task_saves_its_variant_with_both_q_errors(tmp_path) -> None:
    import numpy as np
    import torch
    from stable_baselines3 import DQN

    from intersection_adapt.config import load_scenario
    from intersection_adapt.studies.ground_truth import GroundTruth
    from intersection_adapt.studies.tasks import InterveneTask
    from intersection_adapt.world.env import make_env

    env = make_env(load_scenario("smoke"))
    base = tmp_path / "base"
    base.mkdir()
    DQN("MlpPolicy", env, seed=3, policy_kwargs={"net_arch": [32]}).save(base / "model.zip")
    (base / "summary.json").write_text(json.dumps({"env_steps": 1234}))
    rng = np.random.default_rng(0)
    n = 40
    obs = rng.uniform(-1, 1, (n, env.observation_space.shape[0])).astype(np.float32)
    q = rng.normal(0, 1, (2, n, 2))
    truth = GroundTruth(
        obs=obs,
        source=np.array(["expert"] * n),
        rules_px=np.array([80.0, 160.0]),
        q=q,
        se=np.full((2, n, 2), 0.01),
        rollouts=np.full((2, n, 2), 32),
        expert_action=np.zeros((2, n), np.int64),
        spread=np.ones(2),
    )
    truth.save(tmp_path / "gt.npz")

    def run(ladder: str, level: float) -> dict:
        task = InterveneTask(
            str(tmp_path / f"{ladder}-{level:g}"),
            "smoke",
            label=f"{ladder}-{level:g}",
            checkpoint=str(base / "model.zip"),
            table=str(tmp_path / "gt.npz"),
            ladder=ladder,
            level=level,
            base_seed=2,
        )
        task.run()
        return json.loads((Path(task.out) / "summary.json").read_text())

    untouched, shifted = run("base", 0.0), run("value", 3.0)
    assert untouched["q_errors"] == untouched["base_q_errors"] == shifted["base_q_errors"]
    assert untouched["env_steps"] == shifted["env_steps"] == 1234
    assert shifted["settings"]["ladder"] == "value" and shifted["base_seed"] == 2
    model = DQN.load(tmp_path / "value-3" / "model.zip")
    original = DQN.load(base / "model.zip")
    with torch.no_grad():
        x = torch.as_tensor(obs)
        diff = model.q_net(x).numpy() - original.q_net(x).numpy()
    np.testing.assert_allclose(diff, 3.0, atol=1e-5)  # the shift, and nothing else
    for rule in ("80", "160"):
        before, after = shifted["base_q_errors"], shifted["q_errors"]
        assert after[f"advantage_r{rule}"] == pytest.approx(before[f"advantage_r{rule}"])
        assert after[f"value_r{rule}"] != pytest.approx(before[f"value_r{rule}"])
    perturbed = run("advantage", 1.0)
    for rule in ("80", "160"):
        before, after = perturbed["base_q_errors"], perturbed["q_errors"]
        assert after[f"value_r{rule}"] == pytest.approx(before[f"value_r{rule}"], rel=1e-5)
        assert after[f"advantage_r{rule}"] != pytest.approx(before[f"advantage_r{rule}"])


KILL_AFTER_FIRST_MEMBER = """
import os, signal, sys
from intersection_adapt.run import folder

write = folder.RunDir.write


def killing_write(self, name, text):
    path = write(self, name, text)
    if name == "summary.json" and self.path.name == "adapt-dqn":
        # the first member of an ensemble unit has its record, the second not yet: kill -9
        # the study (this worker's parent) and the worker, in the middle of the unit
        os.kill(os.getppid(), signal.SIGKILL)
        os.kill(os.getpid(), signal.SIGKILL)
    return path


folder.RunDir.write = killing_write
from intersection_adapt.study import main

sys.exit(main(sys.argv[1:]))
"""


def test_a_study_killed_in_the_middle_of_a_unit_resumes_to_the_same_files(
    local_run, tmp_path
) -> None:
    """kill -9 of the study while an ensemble unit writes its members' records (triggered from
    inside: after the first member's record), then the same command: every record, curve and
    table equals the uninterrupted study's (the unit's last member reruns as an ensemble of
    one, whose numbers do not depend on K)."""
    import subprocess
    import sys

    from intersection_adapt.analysis.compare import identical

    out = tmp_path / "killed"
    argv = [*SMOKE_STUDY, "--workers", "1", "--out", str(out)]
    killed = subprocess.run(
        [sys.executable, "-c", KILL_AFTER_FIRST_MEMBER, *argv], capture_output=True, text=True
    )
    assert killed.returncode == -9, killed.stderr
    finished = sorted(p.parent.name for p in out.glob("seed*/adapt-dqn/summary.json"))
    assert finished == ["adapt-dqn"]  # one member of the unit had its record
    assert main(argv) == 0  # takes over the dead study's lock
    compared, problems = identical(local_run, out)
    assert compared >= 8 and problems == [], problems


def test_rerun_repeats_a_study_run_from_its_record(local_run, tmp_path, capsys) -> None:
    """``rerun RUN_FOLDER`` rebuilds the study from the run's record, reruns that one task
    alone and finds it bit for bit; a folder that is not a study run's is one line, exit 2."""
    from intersection_adapt import rerun
    from intersection_adapt.cli import run_cli

    root = tmp_path / "again"
    out = root / "seed1" / "adapt-dqn"
    argv = [str(local_run / "seed1" / "adapt-dqn"), "--out", str(root)]
    assert run_cli(rerun.main, argv) == 0
    printed = capsys.readouterr().out
    assert "rerun seed1/adapt-dqn: 2 files repeat its record bit for bit" in printed, printed
    assert json.loads((out / "summary.json").read_text())["ensemble"]["members"] == 1
    assert (root / "seed1" / "train-dqn").is_symlink()  # its base, where the study had it
    assert run_cli(rerun.main, argv) == 2  # the rerun folder exists: nothing overwritten
    assert "exists: remove it" in capsys.readouterr().err
    alone = tmp_path / "single"
    alone.mkdir()
    (alone / "summary.json").write_text(json.dumps({"command": "python -m x.adapt"}))
    assert run_cli(rerun.main, [str(alone)]) == 2
    assert "not a study task's" in capsys.readouterr().err
