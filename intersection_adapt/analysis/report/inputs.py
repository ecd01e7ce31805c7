"""What the report reads: the request, the saved results, their provenance, and the labels
its headers are written with (from the studies' own records and ``ReportConfig``)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from intersection_adapt import provenance
from intersection_adapt.analysis import dose_response, family, power_runs
from intersection_adapt.analysis.claim_inputs import (
    CrossingResults,
    DoseResults,
    GridResults,
    ReportConfig,
    load_crossing,
    load_grid,
)
from intersection_adapt.analysis.power_runs import BaseTimes, PowerRun
from intersection_adapt.errors import UsageError
from intersection_adapt.records.summaries import VIDEO_MANIFEST, relative_path


@dataclass(frozen=True)
class ReportRequest:
    """Where the results are and where the report goes."""

    grid: Path = field(default_factory=lambda: Path("results/grid"))
    intersection: Path = field(default_factory=lambda: Path("results/intersection"))
    out: Path = field(default_factory=lambda: Path("results/REPORT.md"))
    readme: Path | None = None
    allow_mixed: bool = False
    config: ReportConfig = field(default_factory=ReportConfig)
    family: Path = field(default_factory=lambda: Path("results/family-v1"))
    calibration: Path = field(default_factory=lambda: Path("results/family-v1/calibration"))
    grid_dose: Path = field(default_factory=lambda: Path("results/grid-dose"))
    crossing_dose: Path = field(default_factory=lambda: Path("results/crossing-dose"))
    # its own commit until the round's last issue regenerates everything (docs/dose.md)
    grid_interventions: Path = field(default_factory=lambda: Path("results/grid-interventions"))
    crossing_interventions: Path = field(
        default_factory=lambda: Path("results/crossing-interventions")
    )
    # the patient family's transfer study at power (issue 22) and the bases it retrains
    power: Path = field(default_factory=lambda: Path("results/family"))
    power_bases: Path = field(default_factory=lambda: Path("checkpoints/family-v2/bases"))
    power_calibration: Path = field(default_factory=lambda: Path("results/calibration"))


@dataclass(frozen=True)
class Labels:
    """The words of the crossing's headers, read from its run records (the reproduction's
    scenario) and the report's configuration.

    Attributes:
        source_gap_px: the rule the bases were trained on [px].
        target_gap_px: the rule they were adapted to [px].
        final_episodes: episodes of each final evaluation.
        target: the accuracy a run must reach and settle at (a fraction).
    """

    source_gap_px: float
    target_gap_px: float
    final_episodes: int
    target: float

    @property
    def target_text(self) -> str:
        return f"{self.target:.0%}"

    @classmethod
    def of(cls, crossing: CrossingResults, cfg: ReportConfig) -> Labels:
        adapt = next(iter(crossing.runs["adapt-dqn"].values()))["settings"]
        train = next(iter(crossing.runs["train-dqn"].values()))["settings"]
        return cls(
            source_gap_px=float(train["rule"]["gap_px"]),
            target_gap_px=float(adapt["rule"]["gap_px"]),
            final_episodes=int(adapt["evaluation"]["final_episodes"]),
            target=cfg.target_accuracy,
        )


@dataclass(frozen=True)
class ReportInputs:
    """Everything the report renders from, loaded once."""

    origin: str
    grid: GridResults
    crossing: CrossingResults
    doses: DoseResults
    family: family.FamilyResults
    calibration_md: str | None
    ground_truths: dict[str, tuple[tuple[str, dict], ...]]  # per dose folder: (direction, record)
    dose_md: dict[str, str]
    labels: Labels
    #: the grid interventions' ``interventions.md`` and its records' commit, if analysed
    interventions: tuple[str, str] | None
    readme: str | None
    #: the crossing interventions' ``interventions.md`` and commit, if analysed
    crossing_interventions: tuple[str, str] | None = None
    #: the power study's runs and its bases' training times (empty: not run yet)
    power_runs: tuple[PowerRun, ...] = ()
    power_bases: tuple[BaseTimes, ...] = ()
    #: the power study's videos' manifest (``POWER/videos/videos.json``; None: not recorded)
    power_videos: dict | None = None
    #: the patient family's calibration (``POWER_CALIBRATION/calibration.md``; None: none)
    power_calibration_md: str | None = None


#: the provenance sentence of results that all come from one commit (``provenance_line``)
ONE_COMMIT = "Every result comes from commit `{}`"
#: how a header whose experiments come from two commits names the grid's (``provenance_line``)
GRID_COMMIT = "the grid's results come from commit `{}`"


def provenance_line(grid: Path, intersection: Path, allow_mixed: bool, *more: Path) -> str:
    """The report's provenance sentence; refuses mixed results unless ``allow_mixed``.

    Reads the commit of every run record: the grid's ``run.json`` (and the grid dose study's,
    a ``run.json`` in ``more``), each ``summary.json`` under the crossing study and under the
    folders ``more`` (the family's study), and their ``calibration.json``. Mixed results whose
    grid records share one clean commit and crossing records another are named experiment by
    experiment (docs/statistics.md, rule 6: the grid regenerated on its own).

    Raises:
        UsageError: several commits, a dirty tree or an unknown commit, without ``allow_mixed``.
    """
    grid_records = [grid / "run.json", *(folder / "run.json" for folder in more)]
    records = sorted(intersection.rglob("summary.json"))
    for folder in more:
        records += [*sorted(folder.rglob("summary.json")), folder / "calibration.json"]
    grid_labels = [provenance.of_file(r) for r in grid_records if r.is_file()]
    crossing_labels = [provenance.of_file(r) for r in records if r.is_file()]
    labels = grid_labels + crossing_labels
    if not labels:
        raise UsageError(f"no run records under {grid} or {intersection}: run the studies first")
    problem = provenance.mixture(labels)
    if problem is None:
        return f"{ONE_COMMIT.format(labels[0])} ({len(labels)} run records).\n"
    if not allow_mixed:
        raise UsageError(
            f"refusing to combine {problem} (rerun from one clean commit, or pass --allow-mixed)"
        )
    head = "**Mixed provenance** (generated with `--allow-mixed`): "
    if (
        grid_labels
        and crossing_labels
        and not any(provenance.mixture(group) for group in (grid_labels, crossing_labels))
    ):
        return (
            f"{head}{GRID_COMMIT.format(grid_labels[0])} ({len(grid_labels)} run records) and "
            f"the crossing's from commit `{crossing_labels[0]}` ({len(crossing_labels)} run "
            "records): each experiment from one clean commit, the grid regenerated on its own "
            "(docs/statistics.md, rule 6) until every result is regenerated from one commit.\n"
        )
    return f"{head}{problem}. The numbers below were not all produced by one clean commit.\n"


def load_inputs(request: ReportRequest) -> ReportInputs:
    """Check the request and load every result the report reads, before anything is written.

    Raises:
        UsageError: mixed provenance, no results, an ``--out`` that is a folder, or a missing
            ``--readme``.
    """
    origin = provenance_line(
        request.grid,
        request.intersection,
        request.allow_mixed,
        request.family,
        request.calibration,
        request.grid_dose,
        request.crossing_dose,
        request.power,
        request.power_calibration,
    )
    if request.out.is_dir():
        raise UsageError(f"--out {request.out} is a folder; name the report file")
    readme = None
    if request.readme is not None:
        if not request.readme.is_file():
            raise UsageError(f"--readme {request.readme} does not exist")
        readme = request.readme.read_text()
    crossing = load_crossing(request.intersection)
    doses = DoseResults.load(
        request.grid_dose,
        request.crossing_dose,
        (request.grid_interventions, request.crossing_interventions),
    )
    dose_md, truths = {}, {}
    for folder in (request.grid_dose, request.crossing_dose):
        if (folder / "dose.md").is_file():
            dose_md[folder.name] = (folder / "dose.md").read_text()
        truths[folder.name] = ground_truths(folder)
    interventions = _interventions(request.grid_interventions)
    runs = power_runs.load_power(request.power) if request.power.is_dir() else []
    bases = power_runs.load_bases(request.power_bases) if runs else []
    return ReportInputs(
        origin=origin,
        grid=load_grid(request.grid),
        crossing=crossing,
        doses=doses,
        family=family.load_family(request.family),
        calibration_md=_text(request.calibration / "calibration.md"),
        ground_truths=truths,
        dose_md=dose_md,
        labels=Labels.of(crossing, request.config),
        interventions=interventions,
        readme=readme,
        crossing_interventions=_interventions(request.crossing_interventions),
        power_runs=tuple(runs),
        power_bases=tuple(bases),
        power_videos=_videos(request.power / "videos") if runs else None,
        power_calibration_md=_text(request.power_calibration / "calibration.md"),
    )


def _text(path: Path) -> str | None:
    """A file's text, or None if there is no such file."""
    return path.read_text() if path.is_file() else None


def _videos(folder: Path) -> dict | None:
    """A videos folder's manifest, or None without one.

    Raises:
        UsageError: a manifest that does not read, or one naming a video that is not there.
    """
    path = folder / VIDEO_MANIFEST
    if not path.is_file():
        return None
    try:
        manifest = json.loads(path.read_text())
        missing = [v["video"] for v in manifest["videos"] if not (folder / v["video"]).is_file()]
    except (ValueError, KeyError, TypeError) as err:
        raise UsageError(f"{relative_path(path)}: not a videos manifest ({err})") from None
    if missing:
        raise UsageError(f"{relative_path(path)} names {missing[0]}, which is not there")
    return manifest


def ground_truths(folder: Path) -> tuple[tuple[str, dict], ...]:
    """The Monte-Carlo ground truth records of a dose folder's studies (``crossing_folders``)
    as (direction, record): the folder's own (direction ``""``), or one per direction
    subfolder (``80-160/``, ...), sorted; none for the grid."""
    try:
        studies = dose_response.crossing_folders(folder)
    except ValueError:  # no study with a ground truth: the grid's folder
        return ()
    return tuple(
        (
            "" if study == Path(folder) else study.name,
            json.loads((study / "ground-truth" / "summary.json").read_text()),
        )
        for study in studies
    )


def _interventions(folder: Path) -> tuple[str, str] | None:
    """An intervention study's ``interventions.md`` and the commit(s) of its run records (the
    grid's ``run.json``, the crossing's ``summary.json`` files), not of the analysis that wrote
    the table (``interventions.json``, made by ``dose`` at any later commit). None: not
    analysed."""
    md = folder / "interventions.md"
    if not md.is_file():
        return None
    records = [folder / "run.json", folder / "study.json", *sorted(folder.rglob("summary.json"))]
    labels = {provenance.of_file(r) for r in records if r.is_file()}
    return md.read_text(), " and ".join(sorted(labels))
