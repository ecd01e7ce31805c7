"""Checks a study before any of its work: its flags against its design, the bases and
checkpoints it retrains, and the folders it reads (``validate``: one clear line, exit 2,
nothing written)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from intersection_adapt.agents.checkpoints import check_spaces
from intersection_adapt.config import check_gap, direction, load_scenario
from intersection_adapt.errors import UsageError, require_module, writable_dir
from intersection_adapt.records.summaries import relative_path
from intersection_adapt.run.adapt import BASE_GAP_PX
from intersection_adapt.run.train import shipped_checkpoint
from intersection_adapt.run.vecenv import BatchedVecEnv
from intersection_adapt.seeds import MAX_SEED
from intersection_adapt.studies import dose_bases
from intersection_adapt.studies.plan import intervention_bases, power_bases, transfer_plan
from intersection_adapt.studies.study_run import Design, Executor, StudyRun
from intersection_adapt.vocab import BaseKind


def validate(study: StudyRun) -> None:
    """Check seeds, scenarios, executor and output folder before any work.

    Raises:
        UsageError, ScenarioError: bad input.
    """
    if max(study.seeds) >= MAX_SEED:
        raise UsageError(f"--first-seed + --seeds must not exceed {MAX_SEED}")
    for name in (study.scenario, study.target_scenario):
        load_scenario(name)
    CHECKS.get(study.design, lambda s: None)(study)
    if study.executor == Executor.RAY:
        require_module("ray", "--executor ray needs the [ray] extra (pip install ray)")
    elif study.address:
        raise UsageError("--address is for --executor ray")
    writable_dir(study.out, "--out")


def _check_transfer_bases(study: StudyRun) -> None:
    """Every shipped base and target the transfer plan needs exists and fits, before any work.

    Raises:
        UsageError, ScenarioError: a missing base, a target no gap reaches, or a bad mode.
    """
    base = load_scenario(study.scenario)
    needed = {(t.flags, t.gap, t.base) for phase in transfer_plan(study) for t in phase}
    for flags, gap, kind in sorted(needed):
        scenario = base.with_flags(flags).with_gap(gap)
        if kind != BaseKind.SCRATCH:
            path = shipped_checkpoint(kind, BASE_GAP_PX, scenario)
            check_spaces(path, *BatchedVecEnv.spaces_of(scenario))


def _check_dose(study: StudyRun) -> None:
    """The dose design's target can be met and its ground-truth sources exist.

    Raises:
        UsageError, ScenarioError: a target no gap reaches, or an unknown source.
    """
    scenario = load_scenario(study.scenario)
    cfg = scenario.dose_study
    check_gap(scenario, cfg.target_px, "dose_study target")
    labels = set(dose_bases.base_labels(scenario))
    for source in cfg.gt_sources:
        if source not in (*dose_bases.POLICY_SOURCES, *labels):
            raise UsageError(
                f"dose_study.gt_sources: {source!r} is neither one of "
                f"{', '.join(dose_bases.POLICY_SOURCES)} nor a base of the study"
            )


def _check_bases(study: StudyRun) -> None:
    """Every source rule of ``[base_study]`` can be met in the scenario.

    Raises:
        ScenarioError: a source no gap of the ado stream reaches.
    """
    scenario = load_scenario(study.scenario)
    for gap in scenario.base_study.sources_px:
        check_gap(scenario, gap, "base_study source")


def _check_directions(study: StudyRun) -> None:
    """Every rule of ``[power_study]``'s directions can be met in the scenario.

    Raises:
        ScenarioError: a rule no gap of the ado stream reaches.
    """
    scenario = load_scenario(study.scenario)
    cfg = scenario.power_study
    for text in (*cfg.directions, *cfg.middle):
        for gap in direction(text):
            check_gap(scenario, gap, f"power_study direction {text}")


def _require_bases(paths: dict[tuple, Path], what: str, hint: str) -> None:
    """Raise ``UsageError`` naming the first missing base checkpoint of ``paths``.

    Args:
        what: what the study does with them ("the power study retrains").
        hint: how to get them: "train them with HINT.bases_dir".
    """
    missing = [p for p in paths.values() if not p.is_file()]
    if missing:
        raise UsageError(
            f"{len(missing)} of the {len(paths)} bases {what} are missing, first "
            f"{relative_path(missing[0])} (train them with {hint}.bases_dir)"
        )


def _check_power(study: StudyRun) -> None:
    """The directions can be met, and every base the power plan retrains exists and fits.

    Raises:
        UsageError, ScenarioError: a rule no gap reaches, or missing or unfit bases.
    """
    _check_directions(study)
    base = load_scenario(study.scenario)
    paths = power_bases(study)
    _require_bases(paths, "the power study retrains", "--design bases, or set power_study")
    for (_, flags, source, _), path in paths.items():
        check_spaces(path, *BatchedVecEnv.spaces_of(base.with_flags(flags).with_gap(source)))


def _check_interventions(study: StudyRun) -> None:
    """The directions can be met, the ground truth's two rules are theirs, and every base the
    plan changes exists and fits.

    Raises:
        UsageError, ScenarioError: a rule no gap reaches, other rules, or missing or unfit bases.
    """
    scenario = load_scenario(study.scenario)
    cfg = scenario.intervention_study
    rules = {scenario.rule.gap_px, scenario.dose_study.target_px}
    for text in cfg.directions:
        if set(direction(text)) != rules:
            raise UsageError(
                f"intervention_study direction {text}: the ground truth's rules are "
                f"{' and '.join(f'{g:g}' for g in sorted(rules))} px ([rule] gap_px and "
                "[dose_study] target_px)"
            )
        for gap in direction(text):
            check_gap(scenario, gap, f"intervention_study direction {text}")
    paths = intervention_bases(study)
    hint = "--design bases and ship them, or set intervention_study"
    _require_bases(paths, "the intervention study changes", hint)
    for (source, _), path in paths.items():
        check_spaces(path, *BatchedVecEnv.spaces_of(scenario.with_flags(cfg.mode).with_gap(source)))


#: What each design checks before any work, beyond seeds, scenarios and the output folder.
def _check_learnability(study: StudyRun) -> None:
    """Variants that load and meet every rule, enough seeds for the screen, and the ensemble
    path (the study's learners are trained there, even a lone run).

    Raises:
        UsageError, ScenarioError: bad input.
    """
    cfg = load_scenario(study.scenario).learnability_study
    if not cfg.variants:
        raise UsageError(f"{study.scenario}: [learnability_study] variants is empty")
    if len(study.seeds) < cfg.screen_seeds:
        raise UsageError(f"--seeds must be at least the screen's {cfg.screen_seeds}")
    if study.ensemble_size() < 2:
        raise UsageError("--design learnability trains on the ensemble path: --ensemble >= 2")
    for name in dict.fromkeys([*cfg.variants, *cfg.bc_variants]):
        scenario = load_scenario(name)
        for gap in dict.fromkeys((cfg.screen_gap_px, *cfg.gaps_px)):
            check_gap(scenario, gap, f"learnability rule of {name}")


CHECKS: dict[Design, Callable[[StudyRun], None]] = {
    Design.TRANSFER: _check_transfer_bases,
    Design.DOSE: _check_dose,
    Design.BASES: _check_bases,
    Design.PILOT: _check_directions,
    Design.POWER: _check_power,
    Design.INTERVENTIONS: _check_interventions,
    Design.LEARNABILITY: _check_learnability,
}
