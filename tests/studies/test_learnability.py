"""The learnability study: its event is a stopping time, its screen's rule is the committed
one, and a study screens, then plans the rest from the screen's records."""

import json
from pathlib import Path

import numpy as np
import pytest

from intersection_adapt.config import LearnabilityStudyConfig
from intersection_adapt.records.curves import CurvePoint
from intersection_adapt.studies import learnability as ln
from intersection_adapt.study import main

SMOKE = Path(__file__).resolve().parents[2] / "scenarios" / "smoke.toml"


def _curve(*accuracies: float, every: int = 10_000) -> list[CurvePoint]:
    return [CurvePoint(i * every, i, 0.0, a, 0.0, 0.0, 0.0, 0.0) for i, a in enumerate(accuracies)]


def test_the_event_needs_consecutive_evaluations_and_ignores_what_comes_after() -> None:
    assert ln.event_step(_curve(0.9, 0.96, 0.97, 0.5, 0.95, 0.96, 0.99), 0.95, 3) == 60_000
    assert ln.event_step(_curve(0.96, 0.96, 0.2), 0.95, 3) is None
    # a stopping time: the curve after the event cannot remove it
    assert ln.event_step(_curve(0.96, 0.96, 0.96, 0.0, 0.0), 0.95, 3) == 20_000
    assert ln.event_step(_curve(0.96, 0.96, 0.96), 0.95, 1) == 0


def _runs(variant: str, events, last=0.5) -> list[ln.LearnRun]:
    return [
        ln.LearnRun(variant, "paper", 160.0, "dqn", s, e, 600_000, last, None, 0.9, 0, 0, 0)
        for s, e in enumerate(events)
    ]


def test_the_screen_carries_the_fastest_frequent_learners_ties_to_the_simpler() -> None:
    cfg = LearnabilityStudyConfig(variants=("today", "a", "b", "c", "d"), carried=2)
    screen = {
        "today": _runs("today", [10_000] * 3),  # today's never competes: it goes on anyway
        "a": _runs("a", [300_000, 300_000, None]),  # median 300k, 2 of 3
        "b": _runs("b", [100_000, None, None]),  # fast but 1 of 3: not eligible
        "c": _runs("c", [200_000, 400_000, 300_000]),  # median 300k: ties with a, a is simpler
        "d": _runs("d", [250_000, 250_000, 250_000]),
    }
    assert ln.choose(screen, cfg) == ["d", "a"]
    assert ln.censored_median(screen["a"]) == 300_000
    assert ln.censored_median(_runs("x", [None, None, 100_000])) == 600_000  # censored: budget
    few = {  # only one has the event often enough: the two best last validations go on
        "today": _runs("today", [None] * 3),
        "a": _runs("a", [None] * 3, last=0.9),
        "b": _runs("b", [100_000] * 3, last=0.8),
        "c": _runs("c", [None] * 3, last=0.93),
        "d": _runs("d", [None] * 3, last=0.9),
    }
    assert ln.choose(few, cfg) == ["c", "a"]


@pytest.mark.slow
def test_a_learnability_study_screens_then_runs_todays_and_the_chosen_everywhere(
    tmp_path, monkeypatch
) -> None:
    """Three variants screened on one seed, the best one carried with today's onto two rules
    with two seeds, beside BC; the table and the rows are written; the rerun skips all."""
    scenarios = tmp_path / "scenarios"
    scenarios.mkdir()
    for name, table in {
        "today": "",
        "double": "[dqn]\ndouble = true\n",
        "nstep": "[dqn]\nn_steps = 3\n",
    }.items():
        (scenarios / f"{name}.toml").write_text(f'extends = "{SMOKE}"\n{table}')
    variants = ", ".join(f'"{scenarios / n}.toml"' for n in ("today", "double", "nstep"))
    study = scenarios / "learn.toml"
    study.write_text(
        f'extends = "{SMOKE}"\n[learnability_study]\nvariants = [{variants}]\n'
        "screen_gap_px = 80.0\nscreen_seeds = 1\ncarried = 1\ngaps_px = [80.0, 100.0]\n"
        f'modes = ["paper"]\nevent_accuracy = 0.0\nevent_evaluations = 2\n'
        f'bc_variants = ["{scenarios / "today.toml"}", "{scenarios / "double.toml"}"]\n'
    )
    out = tmp_path / "out"
    argv = [
        "--design",
        "learnability",
        "--scenario",
        str(study),
        "--seeds",
        "2",
        "--allow-mixed",
        "--out",
        str(out),
        "--ensemble",
        "2",
    ]
    assert main(argv) == 0
    done = sorted(str(p.parent.relative_to(out)) for p in out.rglob("summary.json"))
    # every variant learns at its second evaluation (bar 0): ties to the simpler, double
    want = {"nstep/paper/gap80/dqn/seed0", "double/paper/gap80/bc/seed0"}  # screen only
    want |= {
        f"{v}/paper/gap{g}/dqn/seed{s}"
        for v in ("today", "double")
        for g in (80, 100)
        for s in (0, 1)
    }
    want |= {f"today/paper/gap{g}/bc/seed{s}" for g in (80, 100) for s in (0, 1)}
    assert done == sorted(want)
    record = json.loads((out / "nstep/paper/gap80/dqn/seed0/summary.json").read_text())
    assert record["settings"]["dqn"]["n_steps"] == 3 and record["ensemble"]["members"] == 1
    table = (out / ln.TABLE).read_text()
    assert "Chosen by the screen: today, double." in table
    assert (out / ln.ROWS).read_text().count("\n") == 1 + len(done)
    assert main(argv) == 0  # everything finished: skipped
    import functools

    from intersection_adapt import learnability as command

    monkeypatch.setattr(ln, "build_truth", functools.partial(ln.build_truth, design=SMALL_TRUTH))
    small = functools.partial(ln.build_decisions, design=SMALL_DECISIONS)
    monkeypatch.setattr(ln, "build_decisions", small)
    assert command.main([str(out), "--scenario", str(study)]) == 0
    q_rows = (out / ln.Q_ERRORS).read_text().splitlines()
    assert len(q_rows) == 1 + len(done) and q_rows[0].startswith("run,mse,")
    assert q_rows[0].endswith(",agreement,go_recall,near_accuracy")
    assert {p.name for p in (out / ln.TRUTH_DIR).iterdir()} == {
        "gap80-paper.npz",
        "gap100-paper.npz",
        "gap80.json",
        "gap100.json",
        "decisions-gap80-paper.npz",
        "decisions-gap100-paper.npz",
    }
    assert "| Q error (MSE) | agreement | go recall (held out) |" in (out / ln.TABLE).read_text()
    gone = out / "today/paper/gap80/dqn/seed0/model.zip"
    gone.unlink()  # as in a packed study: its row stays
    assert command.main([str(out), "--scenario", str(study)]) == 0
    assert (out / ln.Q_ERRORS).read_text().splitlines() == q_rows
    for model in out.rglob("model.zip"):  # packed: no model, so nothing is rolled out again
        model.unlink()
    for held in (out / ln.TRUTH_DIR).glob("decisions-*"):
        held.unlink()
    assert command.main([str(out), "--scenario", str(study)]) == 0
    assert not list((out / ln.TRUTH_DIR).glob("decisions-*"))
    assert (out / ln.Q_ERRORS).read_text().splitlines() == q_rows


SMALL_TRUTH = ln.TruthDesign(states_per_source=10, rollouts=2, max_rollouts=4)
SMALL_DECISIONS = ln.ceiling.CeilingDesign(episodes=20)


def test_the_truth_is_one_q_table_seen_in_each_mode() -> None:
    """The same states (every source acts on the true state) and one Q table in every mode;
    only the observation differs; each source gives its share of the states."""
    from intersection_adapt.config import load_scenario

    tables, summary = ln.build_truth(load_scenario(SMOKE), ["paper", "none"], SMALL_TRUTH)
    paper, none = tables["paper"], tables["none"]
    np.testing.assert_array_equal(paper.q, none.q)
    np.testing.assert_array_equal(paper.expert_action, none.expert_action)
    assert paper.obs.shape[0] == 30 and not np.array_equal(paper.obs, none.obs)
    assert summary["states_per_source"] == {"expert": 10, "perturbed": 10, "random": 10}
    k = load_scenario(SMOKE).scene.observed_ado + 4  # positions and the ego's: mode-free
    np.testing.assert_array_equal(paper.obs[:, :k], none.obs[:, :k])


def test_a_runs_q_error_is_read_in_its_own_inputs(tmp_path) -> None:
    """A standardised learner's Q error is computed on standardised inputs: it equals the
    MSE of its network on them, not on the raw ones."""
    import torch as th

    from intersection_adapt.agents.dqn import new_dqn
    from intersection_adapt.config import load_scenario
    from intersection_adapt.run.vecenv import make_vec_env
    from intersection_adapt.world.observation import standardise

    std = tmp_path / "std.toml"
    std.write_text(
        f'extends = "{SMOKE}"\n[observation]\nflags = "paper"\n'
        'standardise = "input-stats/family.json"\n'
    )
    scenario = load_scenario(std).with_flags("paper")
    tables, _ = ln.build_truth(load_scenario(SMOKE), ["paper"], SMALL_TRUTH)
    path = ln.truth_path(tmp_path, 80.0, "paper")
    path.parent.mkdir()
    tables["paper"].save(path)
    model = new_dqn(make_vec_env(scenario), scenario, 0, stream="dqn_train")
    folder = tmp_path / ln.run_label(str(std), "paper", 80.0, "dqn", 0)
    folder.mkdir(parents=True)
    model.save(folder / "model.zip")
    run = ln.LearnRun("std", "paper", 80.0, "dqn", 0, None, 1, 0.0, None, 0.0, 0.0, 0.0, 0.0)
    row = ln.q_error_row(run, tmp_path, str(std))
    table = tables["paper"]
    with th.no_grad():
        seen = model.q_net(th.from_numpy(standardise(table.obs, scenario))).numpy()
        raw = model.q_net(th.from_numpy(table.obs)).numpy()
    assert row["mse"] == pytest.approx(float(((seen - table.q[0]) ** 2).mean()), rel=1e-5)
    assert row["mse"] != pytest.approx(float(((raw - table.q[0]) ** 2).mean()), rel=1e-3)
    assert row["run"] == "std/paper/gap80/dqn/seed0"


def test_once_screened_the_bc_bases_run_first_everywhere_then_the_chosen_dqn(
    tmp_path, monkeypatch
) -> None:
    """The done bar rests on BC, so the second phase runs every rule and mode's BC bases before
    the DQN learners; every task of the old order is still planned, once."""
    from intersection_adapt.studies import Design, StudyRun, plan

    monkeypatch.setattr(ln, "screen_runs", lambda *a: {"screened": []})
    monkeypatch.setattr(ln, "choose", lambda runs, cfg: ["family-learn-deeper"])
    seeds = [0, 1]
    _screen, rest = plan(StudyRun(seeds, tmp_path, "family-learn", design=Design.LEARNABILITY))
    kinds = [t.name.split("/")[3] for t in rest]
    cells = 3 * 3  # rules 80, 120, 160 x modes paper, none, gaps
    assert kinds == ["bc"] * cells * len(seeds) + ["dqn"] * 2 * cells * len(seeds)
    assert {t.name.split("/")[0] for t in rest if t.base == "bc"} == {"family-learn-bc"}
    assert {t.name.split("/")[0] for t in rest if t.base == "dqn"} == {
        "family-learn",
        "family-learn-deeper",
    }
    assert len({t.name for t in rest}) == len(rest)


def test_a_runs_go_recall_is_its_greedy_policy_on_the_ceilings_held_out_decisions(
    tmp_path,
) -> None:
    """The held-out states are the ceiling's own (same roll-outs, same split); the run's go
    recall is its greedy policy's share of go on the decision states labelled go, read in its
    own (standardised) inputs; the states round-trip through their file."""
    import torch as th

    from intersection_adapt.agents.dqn import new_dqn
    from intersection_adapt.config import load_scenario
    from intersection_adapt.run.vecenv import make_vec_env
    from intersection_adapt.studies import ceiling
    from intersection_adapt.world.env import GO
    from intersection_adapt.world.observation import standardise

    std = tmp_path / "std.toml"
    std.write_text(
        f'extends = "{SMOKE}"\n[observation]\nflags = "paper"\n'
        'standardise = "input-stats/family.json"\n'
    )
    scenario = load_scenario(std).with_flags("paper")
    held = ln.build_decisions(scenario, SMALL_DECISIONS)
    states = ceiling.roll_out(scenario.with_raw_inputs(), SMALL_DECISIONS)
    np.testing.assert_array_equal(held.x, ceiling.split(states, 5)[1].x)
    assert held.waiting.any() and (held.y[held.waiting] == GO).any()
    path = ln.decisions_path(tmp_path, 80.0, "paper")
    path.parent.mkdir()
    ln.save_decisions(held, path)
    back = ln.load_decisions(path)
    for name in ln.DECISION_FIELDS:
        np.testing.assert_array_equal(getattr(back, name), getattr(held, name))
    tables, _ = ln.build_truth(load_scenario(SMOKE), ["paper"], SMALL_TRUTH)
    tables["paper"].save(ln.truth_path(tmp_path, 80.0, "paper"))
    model = new_dqn(make_vec_env(scenario), scenario, 0, stream="dqn_train")
    with th.no_grad():  # a network that always goes (bias 1 on go)
        model.q_net.q_net[-1].weight.zero_()
        model.q_net.q_net[-1].bias.copy_(th.tensor([0.0, 1.0]))
    folder = tmp_path / ln.run_label(str(std), "paper", 80.0, "dqn", 0)
    folder.mkdir(parents=True)
    model.save(folder / "model.zip")
    run = ln.LearnRun("std", "paper", 80.0, "dqn", 0, None, 1, 0.0, None, 0.0, 0.0, 0.0, 0.0)
    row = ln.q_error_row(run, tmp_path, str(std))
    assert row["go_recall"] == 1.0
    near = held.waiting & (np.abs(held.gap_px - 80.0) <= ceiling.CeilingDesign().near_px)
    assert row["near_accuracy"] == pytest.approx(float((held.y[near] == GO).mean()))
    first, last = model.q_net.q_net[0], model.q_net.q_net[-1]
    with th.no_grad():  # Q(go) - Q(stop) = input j, through relu(x_j) - relu(-x_j)
        go = held.waiting & (held.y == GO)
        flips = (standardise(held.x, scenario)[go] > 0) != (held.x[go] > 0)
        j = int(np.argmax(flips.mean(axis=0)))  # the input whose sign standardising flips most
        first.weight.zero_(), first.bias.zero_(), last.bias.zero_()
        first.weight[0, j], first.weight[1, j] = 1.0, -1.0
        last.weight.zero_()
        last.weight[1, 0], last.weight[1, 1] = 1.0, -1.0
    model.save(folder / "model.zip")
    seen = float((standardise(held.x, scenario)[go, j] > 0).mean())
    raw = float((held.x[go, j] > 0).mean())
    assert seen != raw  # the inputs standardised or not give other decisions here
    assert ln.q_error_row(run, tmp_path, str(std))["go_recall"] == pytest.approx(seen)


def test_q_error_rows_of_two_ages_share_one_file() -> None:
    """A row measured before the go recall existed keeps its columns; the file has every
    column and reads back with the missing value left out."""
    old = {"run": "a", "mse": 1.5, "agreement": 0.9}
    new = {"run": "b", "mse": 2.0, "agreement": 0.8, "go_recall": 0.75}
    text = ln.q_errors_csv([old, new])
    assert text.splitlines() == ["run,mse,agreement,go_recall", "a,1.5,0.9,", "b,2.0,0.8,0.75"]


def test_the_q_error_file_reads_back_without_the_values_a_row_has_not(tmp_path) -> None:
    text = ln.q_errors_csv([{"run": "a", "mse": 1.5}, {"run": "b", "mse": 2.0, "go_recall": 0.5}])
    (tmp_path / ln.Q_ERRORS).write_text(text)
    assert ln.read_q_errors(tmp_path) == {
        "a": {"run": "a", "mse": 1.5},
        "b": {"run": "b", "mse": 2.0, "go_recall": 0.5},
    }
