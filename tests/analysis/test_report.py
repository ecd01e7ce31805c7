"""The report's verdict rule and its generation from saved results."""

import json
import os
from pathlib import Path
from types import SimpleNamespace

import pytest

from intersection_adapt.analysis.claim_inputs import verdict_from_p
from intersection_adapt.analysis.report import provenance_line
from intersection_adapt.cli import UsageError

CLEAN = {"commit": "a" * 40, "dirty": False}


@pytest.mark.parametrize(
    ("p", "verdict"),
    [
        ((0.9, 0.7, 1.0), "holds"),
        ((0.1, 0.0, 0.3), "does not hold"),
        ((0.6, 0.3, 0.9), "inconclusive"),
    ],
)
def test_verdict_rule(p, verdict) -> None:
    assert verdict_from_p(p) == verdict


def _records(root, *records) -> None:
    for i, record in enumerate(records):
        folder = root / "intersection" / f"seed{i}" / "adapt-dqn"
        folder.mkdir(parents=True)
        (folder / "summary.json").write_text(json.dumps(record))


def test_report_names_one_clean_commit(tmp_path) -> None:
    (tmp_path / "grid").mkdir()
    (tmp_path / "grid" / "run.json").write_text(json.dumps(CLEAN))
    _records(tmp_path, CLEAN, CLEAN)
    line = provenance_line(tmp_path / "grid", tmp_path / "intersection", allow_mixed=False)
    assert "a" * 40 in line and "3 run records" in line and "Mixed" not in line


def test_an_intervention_section_names_its_run_records_commit_not_its_analysis(tmp_path) -> None:
    from intersection_adapt.analysis.report.inputs import _interventions

    assert _interventions(tmp_path) is None  # not analysed yet
    run = tmp_path / "paper" / "80-160" / "base0" / "head" / "seed0"
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps(CLEAN))
    (tmp_path / "interventions.md").write_text("| table |\n")
    later = {"commit": "e" * 40, "dirty": False}  # dose, run at a later commit
    (tmp_path / "interventions.json").write_text(json.dumps(later))
    assert _interventions(tmp_path) == ("| table |\n", "a" * 40)
    (tmp_path / "study.json").write_text(json.dumps({"commit": "b" * 40, "dirty": False}))
    assert _interventions(tmp_path)[1] == f"{'a' * 40} and {'b' * 40}"


def test_an_intervention_section_says_whether_its_commit_is_the_reports() -> None:
    """Of the report's commit, the section says so; of another, it says it is its own."""
    from intersection_adapt.analysis.report import markdown
    from intersection_adapt.analysis.report.inputs import ReportRequest

    request = ReportRequest()
    for commit, says in (("a" * 40, "the commit above."), ("b" * 40, "not the commit above")):
        inputs = SimpleNamespace(
            origin=f"Every result comes from commit `{'a' * 40}` (3 run records).\n",
            interventions=("| grid |\n", commit),
            crossing_interventions=("| crossing |\n", commit),
        )
        text = "\n".join(markdown.interventions_section(request, inputs, {}, Path("f")))
        assert text.count(f"From commit `{commit}`") == 2 and text.count(says) == 2
    mixed = SimpleNamespace(
        origin="**Mixed provenance** (generated with `--allow-mixed`): ...\n",
        interventions=("| grid |\n", "a" * 40),
        crossing_interventions=None,
    )
    text = "\n".join(markdown.interventions_section(request, mixed, {}, Path("f")))
    assert "not the commit above" in text and "crossing's interventions have not run" in text


@pytest.mark.parametrize(
    "other",
    [
        {"commit": "b" * 40, "dirty": False},
        {"commit": "a" * 40, "dirty": True},
        {"commit": "a" * 40 + "-dirty"},
        {},
    ],
)
def test_report_refuses_mixed_results_unless_allowed(tmp_path, other) -> None:
    (tmp_path / "grid").mkdir()
    (tmp_path / "grid" / "run.json").write_text(json.dumps(CLEAN))
    _records(tmp_path, CLEAN, other)
    with pytest.raises(UsageError, match="refusing to combine"):
        provenance_line(tmp_path / "grid", tmp_path / "intersection", allow_mixed=False)
    line = provenance_line(tmp_path / "grid", tmp_path / "intersection", allow_mixed=True)
    assert line.startswith("**Mixed provenance**") and "2 provenance(s)" in line


def test_the_family_study_and_calibration_count_towards_provenance(tmp_path) -> None:
    (tmp_path / "grid").mkdir()
    (tmp_path / "grid" / "run.json").write_text(json.dumps(CLEAN))
    _records(tmp_path, CLEAN, CLEAN)
    family, calibration = tmp_path / "family", tmp_path / "calibration"
    run = family / "paper" / "gap120" / "policy+expert" / "seed0" / "dqn"
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps(CLEAN))
    calibration.mkdir()
    (calibration / "calibration.json").write_text(json.dumps({"commit": "b" * 40, "dirty": False}))
    grid, crossing = tmp_path / "grid", tmp_path / "intersection"
    with pytest.raises(UsageError, match="refusing to combine"):
        provenance_line(grid, crossing, False, family, calibration)
    (calibration / "calibration.json").write_text(json.dumps(CLEAN))
    assert "5 run records" in provenance_line(grid, crossing, False, family, calibration)


def test_the_dose_studies_count_towards_provenance_and_decide_the_central_claim(tmp_path) -> None:
    """Both dose folders' records count; the section shows each study's table, figure and
    ground truth, and the central claim needs both studies."""
    from intersection_adapt.analysis.claim_inputs import DoseResults
    from intersection_adapt.analysis.report import figures, markdown
    from intersection_adapt.analysis.report.inputs import ReportRequest

    (tmp_path / "grid").mkdir()
    (tmp_path / "grid" / "run.json").write_text(json.dumps(CLEAN))
    _records(tmp_path, CLEAN)
    grid_dose, crossing_dose = tmp_path / "grid-dose", tmp_path / "crossing-dose"
    grid_dose.mkdir()
    (grid_dose / "run.json").write_text(json.dumps({"commit": "b" * 40, "dirty": False}))
    args = (tmp_path / "grid", tmp_path / "intersection", False, grid_dose, crossing_dose)
    with pytest.raises(UsageError, match="refusing to combine"):
        provenance_line(*args)
    (grid_dose / "run.json").write_text(json.dumps(CLEAN))
    assert "3 run records" in provenance_line(*args)
    cell = {"spearman": [0.6, 0.2, 0.8], "n_per_kind": {"a": 3}, "verdict": "holds"}
    study = {"results": {"policy+expert": {"mse_q": cell}}, "verdict": "holds"}
    (grid_dose / "dose.json").write_text(json.dumps(study))
    (grid_dose / "dose.md").write_text("| the grid's table |\n")
    (grid_dose / "dose_policy+expert.png").write_bytes(b"png")
    doses = DoseResults.load(grid_dose, crossing_dose)
    assert doses.crossing is None
    figdir = tmp_path / "figs"
    figdir.mkdir()
    grid_iv, crossing_iv = tmp_path / "grid-iv", tmp_path / "crossing-iv"
    crossing_iv.mkdir()
    (crossing_iv / "interventions_80-160.png").write_bytes(b"png2")
    request = ReportRequest(
        grid_dose=grid_dose,
        crossing_dose=crossing_dose,
        grid_interventions=grid_iv,
        crossing_interventions=crossing_iv,
    )
    inputs = SimpleNamespace(
        doses=doses,
        dose_md={"grid-dose": (grid_dose / "dose.md").read_text()},
        ground_truths={"grid-dose": (), "crossing-dose": ()},
        interventions=None,
        crossing_interventions=None,
        origin=provenance_line(*args),
    )
    names = figures.dose_figures(request, figdir)
    text = "\n".join(markdown.dose_section(request, inputs, names, figdir))
    assert "| the grid's table |" in text and "Crossing: not analysed" in text
    assert "Central claim, both experiments: inconclusive" in text
    assert "Interventions on the Q error" not in text
    inputs.interventions = ("| the interventions' table |\n", "c" * 40)
    text = "\n".join(markdown.dose_section(request, inputs, names, figdir))
    assert "| the interventions' table |" in text and f"From commit `{'c' * 40}`" in text
    # they are shown as the grid's and do not decide the central claim yet
    assert "stays decided by the observational rule" in text
    assert "The crossing's interventions have not run" in text
    assert "interventions_80-160" not in text  # the crossing's section, not shown yet
    inputs.crossing_interventions = ("| the crossing's table |\n", "d" * 40)
    text = "\n".join(markdown.dose_section(request, inputs, names, figdir))
    assert f"### Interventions on the Q error: crossing (`{crossing_iv}`)" in text
    assert f"![interventions_80-160]({figdir}/crossing-iv_interventions_80-160.png)" in text
    assert "| the crossing's table |" in text and f"From commit `{'d' * 40}`" in text
    assert "stays decided" not in text and text.count("so they decide the central claim") == 2
    assert (figdir / "grid-dose_dose_policy+expert.png").read_bytes() == b"png"
    assert (figdir / "crossing-iv_interventions_80-160.png").read_bytes() == b"png2"


def test_the_report_builds_from_the_shipped_results_and_equals_the_shipped_files(tmp_path) -> None:
    """The whole report, from ``results/`` into a temporary folder: REPORT.md and the README's
    claims table come out byte for byte as shipped (a change that flips a verdict fails here)."""
    from intersection_adapt.analysis.report import build_report
    from intersection_adapt.analysis.report.inputs import ReportRequest

    root = Path(__file__).resolve().parents[2]
    results = root / "results"
    readme = tmp_path / "README.md"
    readme.write_text((root / "README.md").read_text())
    request = ReportRequest(
        grid=results / "grid",
        intersection=results / "intersection",
        out=tmp_path / "REPORT.md",
        readme=readme,
        family=results / "family-v1",
        calibration=results / "family-v1" / "calibration",
        grid_dose=results / "grid-dose",
        crossing_dose=results / "crossing-dose",
        grid_interventions=results / "grid-interventions",
        power=results / "family",
        # a report shipped with --allow-mixed says so in its header, which must come out equal
        allow_mixed="**Mixed provenance**" in (results / "REPORT.md").read_text(),
    )
    measured = build_report(request)
    assert len(measured) == 16
    shipped = (results / "REPORT.md").read_text()
    made = (tmp_path / "REPORT.md").read_text()
    # the report names the folders it read, and links the videos relative to itself; the
    # shipped one was made with relative paths, beside the results
    made = made.replace(os.path.relpath(results, tmp_path) + "/", "")
    assert made.replace(str(root) + "/", "") == shipped
    assert readme.read_text() == (root / "README.md").read_text()
    assert (tmp_path / "report_figures" / "fig_adaptation.png").is_file()


def test_the_power_section_shows_each_claim_and_cell_once_the_study_has_run() -> None:
    """On the pilot's scratch runs and the kept bases: claim 1 per mode and source rule, the
    pilot's four cells' tables, and nothing for claims that need base runs; nothing at all
    without runs."""
    from intersection_adapt.analysis import power, power_runs
    from intersection_adapt.analysis.report import markdown
    from intersection_adapt.analysis.report.inputs import ReportRequest

    request = ReportRequest(power=Path("results/family-pilot"))
    inputs = SimpleNamespace(
        power_runs=tuple(power_runs.load_power(request.power)),
        power_bases=tuple(power_runs.load_bases(request.power_bases)),
        power_videos=None,
        power_calibration_md="| the patient calibration |\n",
    )
    text = "\n".join(markdown.power_section(request, inputs, {}, Path("report_figures")))
    calibration = "### Calibration of the patient family (`results/calibration`)\n"
    assert calibration + "\n| the patient calibration |" in text
    assert text.index(calibration) < text.index("| claim |")
    assert text.startswith("## The patient family at power (`results/family-pilot`)")
    assert text.count(power.FAST) == 4 and power.SETTLES not in text
    for where in ("paper, 80 px (bases)", "none, 160 px (bases)"):
        assert f"| {where} |" in text
    assert text.count("#### ") == 5 and "#### paper, 160 -> 80 px" in text  # 4 cells
    assert "#### The bases (" in text and "| dqn | paper | 160 px |" in text  # and the bases
    assert "No videos recorded yet" in text and "![" not in text
    assert markdown.power_section(request, SimpleNamespace(power_runs=()), {}, Path(".")) == []


def test_each_power_cell_shows_its_own_figure_and_videos(tmp_path: Path, monkeypatch) -> None:
    """The figures drawn for the pilot's four cells (one per cell; the settle panel of the
    cell where every run settled ends at a share of 1, of the one where none did at 0), and a
    manifest's videos, each linked under its own cell's table relative to the report, with
    the manifest's commit named."""
    from intersection_adapt.analysis import power_runs
    from intersection_adapt.analysis.claim_inputs import ReportConfig
    from intersection_adapt.analysis.report import figures, markdown
    from intersection_adapt.analysis.report.inputs import ReportRequest

    runs = power_runs.load_power(Path("results/family-pilot"))
    drawn = []
    real_save = figures.save_figure

    def keep(fig, path):
        drawn.append((path.name, [ax.lines[0].get_ydata()[-1] for ax in fig.axes[2:]]))
        real_save(fig, path)

    monkeypatch.setattr(figures, "save_figure", keep)
    names = figures.power_figures(runs, ReportConfig(resamples=200), tmp_path)
    assert sorted(names) == power_runs.cells(runs) and len(set(names.values())) == 4
    assert all((tmp_path / png).is_file() for png in names.values())
    ends = dict(drawn)
    assert ends[names[("paper", 160.0, 80.0)]] == [1.0]  # 5 of 5 settled
    assert ends[names[("paper", 80.0, 160.0)]] == [0.0]  # 0 of 5
    request = ReportRequest(power=Path("results/family-pilot"), out=Path("results/REPORT.md"))
    video = {
        "flags": "paper",
        "source_px": 160.0,
        "target_px": 80.0,
        "kind": "scratch",
        "video": "paper/160-80/scratch.mp4",
        "outcome": "safe",
        "run": "paper/x/seed3",
        "final_accuracy": 0.944,
        "rank": 3,
        "runs": 5,
        "model_from": "rerun",
        "rerun": "runs/rerun/paper/x/seed3",
        "rerun_final_accuracy": 0.95,
        "rerun_identical": False,
    }
    gone = {
        "flags": "paper",
        "source_px": 80.0,
        "target_px": 160.0,
        "kind": "scratch",
        "run": "paper/y/seed3",
        "reason": "its run's model.zip was not kept",
    }
    manifest = {"commit": "c" * 40, "dirty": False, "videos": [video], "missing": [gone]}
    inputs = SimpleNamespace(
        power_runs=tuple(runs), power_bases=(), power_videos=manifest, power_calibration_md=None
    )
    text = "\n".join(markdown.power_section(request, inputs, names, Path("report_figures")))
    cell = text[text.index("#### paper, 160 -> 80 px") :]
    cell = cell[: cell.index("####", 5)] if "####" in cell[5:] else cell
    assert f"![paper, 160 -> 80 px](report_figures/{names[('paper', 160.0, 80.0)]})" in cell
    link = "[scratch](family-pilot/videos/paper/160-80/scratch.mp4) (safe; run `paper/x/seed3`"
    assert link in cell and "final 0.944, 3 of 5" in cell
    rerun = "filmed from its rerun `runs/rerun/paper/x/seed3`, final 0.950, not bit for bit"
    assert rerun in cell and text.count("filmed from") == 1
    assert text.count("Videos: ") == 2 and f"commit `{'c' * 40}`" in text
    other = text[text.index("#### paper, 80 -> 160 px") :]
    assert (
        "Videos: scratch: no video (run `paper/y/seed3`: its run's model.zip was not kept)"
        in (other[: other.index("####", 5)])
    )


def test_a_dose_folder_of_two_directions_shows_each_directions_ground_truth(tmp_path) -> None:
    """The dose study at power is one study per direction (``80-160/``, ``160-80/``): the
    report reads each one's ground truth and labels it; one study keeps its single paragraph."""
    from intersection_adapt.analysis.claim_inputs import DoseResults
    from intersection_adapt.analysis.report import figures, markdown
    from intersection_adapt.analysis.report.inputs import ReportRequest, ground_truths

    shipped = Path(__file__).resolve().parents[2] / "results/crossing-dose/80-160/ground-truth"
    truth = json.loads((shipped / "summary.json").read_text())
    crossing = tmp_path / "crossing-dose"
    for direction, states in (("80-160", 900), ("160-80", 901)):
        (crossing / direction / "ground-truth").mkdir(parents=True)
        record = dict(truth, states=states)
        (crossing / direction / "ground-truth" / "summary.json").write_text(json.dumps(record))
    got = ground_truths(crossing)
    assert [d for d, _ in got] == ["160-80", "80-160"]
    assert [g["states"] for _, g in got] == [901, 900]
    assert ground_truths(crossing / "80-160") == (("", dict(truth, states=900)),)
    assert ground_truths(tmp_path / "grid-dose") == ()  # no folder, no ground truth
    cell = {"spearman": [0.6, 0.2, 0.8], "n_per_kind": {"a": 3}, "verdict": "holds"}
    study = {"results": {"policy+expert": {"mse_q": cell}}, "verdict": "holds"}
    (crossing / "dose.json").write_text(json.dumps(study))
    request = ReportRequest(grid_dose=tmp_path / "grid-dose", crossing_dose=crossing)
    inputs = SimpleNamespace(
        doses=DoseResults.load(tmp_path / "grid-dose", crossing),
        dose_md={"crossing-dose": "| the crossing's table |\n"},
        ground_truths={"crossing-dose": got},
        interventions=None,
        crossing_interventions=None,
    )
    names = figures.dose_figures(request, tmp_path)
    text = "\n".join(markdown.dose_section(request, inputs, names, tmp_path))
    assert "160-80 px. Ground truth: Monte-Carlo Q of the expert on 901 states" in text
    assert "80-160 px. Ground truth: Monte-Carlo Q of the expert on 900 states" in text


def test_a_videos_manifest_must_read_and_name_only_videos_that_are_there(tmp_path: Path) -> None:
    """No manifest: None. A manifest that is not JSON, or names a missing video: one error."""
    from intersection_adapt.analysis.report.inputs import _videos

    assert _videos(tmp_path) is None
    (tmp_path / "videos.json").write_text("{not json")
    with pytest.raises(UsageError, match="not a videos manifest"):
        _videos(tmp_path)
    (tmp_path / "videos.json").write_text(json.dumps({"videos": [{"video": "a/dqn.mp4"}]}))
    with pytest.raises(UsageError, match=r"names a/dqn\.mp4, which is not there"):
        _videos(tmp_path)
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "dqn.mp4").write_bytes(b"x")
    assert _videos(tmp_path)["videos"][0]["video"] == "a/dqn.mp4"


def test_the_header_names_each_folder_read_and_the_power_study_only_once_it_has_run(
    tmp_path: Path,
) -> None:
    """The provenance header lists the folders that exist, in the sections' order; the power
    study, its bases and its calibration join only once the study has runs."""
    from intersection_adapt.analysis.report import markdown
    from intersection_adapt.analysis.report.inputs import ReportRequest

    names = ["grid", "intersection", "family", "calibration", "grid_dose", "crossing_dose"]
    names += ["grid_interventions", "crossing_interventions", "power", "power_bases"]
    names += ["power_calibration"]
    folders = {name: tmp_path / name for name in names}
    for name in ("grid", "crossing_dose", "power", "power_bases", "power_calibration"):
        folders[name].mkdir()
    request = ReportRequest(**folders)
    before = markdown.sources(request, SimpleNamespace(power_runs=()))
    after = markdown.sources(request, SimpleNamespace(power_runs=("a run",)))
    assert before == [folders["grid"], folders["crossing_dose"]]
    assert after == before + [folders[n] for n in ("power", "power_bases", "power_calibration")]


def test_the_readmes_caveat_says_what_the_shipped_results_say() -> None:
    """Every number and count in README's caveat paragraph is recomputed from the shipped
    results (issue 41, item 8): the power study's runs, bases per kind, the cells where the
    DQN base beats scratch and where DQN settles sooner than BC, whether scratch is sooner in
    total time somewhere, the dose study's bases per direction and its truth's states, and
    that no base learnt the 160 px rule."""
    import re

    from intersection_adapt.analysis import power, power_runs
    from intersection_adapt.analysis.claim_inputs import ReportConfig
    from intersection_adapt.vocab import BaseKind, Verdict

    root = Path(__file__).resolve().parents[2]
    readme = (root / "README.md").read_text()
    caveat = readme[readme.index("Three caveats.") :].split("\n\n")[0].replace("\n", " ")
    runs = power_runs.load_power(root / "results" / "family")
    bases = power_runs.load_bases(root / "checkpoints" / "family-v2" / "bases")
    judged = power.judge(runs, bases, ReportConfig(resamples=200), power_runs.PowerRules())
    beats = [j for j in judged if j.claim == power.BEATS]
    sooner = [j for j in judged if j.claim == power.SETTLES]
    per_kind = {  # distinct bases of a kind in a headline cell
        len({r.base for r in power_runs.cell_runs(runs, cell, k)})
        for cell in power_runs.cells(runs)
        for k in (BaseKind.DQN, BaseKind.BC)
    }
    words = {6: "six"}
    assert f"{len(runs)} runs" in caveat and per_kind == {5} and "5 bases a kind" in caveat
    all_hold = all(j.verdict == Verdict.HOLDS for j in beats)
    assert all_hold and f"in all {words[len(beats)]} cells" in caveat
    assert any("scratch sooner" in j.measured for j in beats) and "not in total time" in caveat
    assert not any(j.verdict == Verdict.HOLDS for j in sooner)
    assert "settles no sooner than BC in any" in caveat
    assert not any(b.learnt for b in bases if b.source_px == 160)
    assert "no base learnt the 160 px rule" in caveat
    dose = root / "results" / "crossing-dose"
    count = int(re.search(r"(\d+) crossing bases a direction", caveat).group(1))
    for cell in json.loads((dose / "dose.json").read_text())["results"].values():
        assert sum(cell["mse_q"]["n_per_kind"].values()) == count
    truth = json.loads((dose / "80-160" / "ground-truth" / "summary.json").read_text())
    assert f"{truth['states']}-state Monte-Carlo truth" in caveat


def test_a_grid_regenerated_on_its_own_is_named_experiment_by_experiment(tmp_path) -> None:
    """Rule 6 of docs/statistics.md: the grid's folders from one commit, the crossing's from
    another. Refused without --allow-mixed; with it, the header names each experiment's commit
    and the grid's sections say theirs is the grid's commit above."""
    from intersection_adapt.analysis.report import markdown

    grid, grid_dose = tmp_path / "grid", tmp_path / "grid-dose"
    for folder in (grid, grid_dose):
        folder.mkdir()
        (folder / "run.json").write_text(json.dumps({"commit": "b" * 40, "dirty": False}))
    _records(tmp_path, CLEAN, CLEAN)
    args = (grid, tmp_path / "intersection")
    with pytest.raises(UsageError, match="refusing to combine"):
        provenance_line(*args, False, grid_dose)
    line = provenance_line(*args, True, grid_dose)
    assert f"the grid's results come from commit `{'b' * 40}` (2 run records)" in line
    assert f"the crossing's from commit `{'a' * 40}` (2 run records)" in line
    assert markdown.section_origin(line, "b" * 40, "grid").endswith("the grid's commit above.")
    assert "not the commit above" in markdown.section_origin(line, "b" * 40, "crossing")
    assert "not the commit above" in markdown.section_origin(line, "c" * 40, "grid")
    _records(tmp_path / "more", CLEAN, {"commit": "c" * 40, "dirty": False})  # a third commit
    mixed = provenance_line(*args, True, grid_dose, tmp_path / "more" / "intersection")
    assert "3 provenance(s)" in mixed and "the grid's results come" not in mixed
