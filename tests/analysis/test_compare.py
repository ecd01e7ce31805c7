"""Comparing two studies: the same study lands inside its own CIs; a shifted one does not."""

from __future__ import annotations

import json

import pytest

from intersection_adapt.analysis.claim_inputs import ReportConfig
from intersection_adapt.analysis.compare import compare, holm_rejects, load_study, markdown
from intersection_adapt.compare import main as compare_main
from intersection_adapt.errors import UsageError
from tests.analysis.test_claims import crossing

CFG = ReportConfig(resamples=300)


def _study(shift: int):
    settle = {
        "dqn": [1000 + shift + 100 * s for s in range(5)],
        "bc": [4000 + shift] * 5,
        "scratch": [None] * 5,
    }
    return crossing(settle)


def test_a_study_lies_inside_its_own_cis_and_a_shifted_one_does_not() -> None:
    same = compare(_study(0), _study(0), CFG)
    assert same and all(r.within for r in same)
    shifted = compare(_study(0), _study(3000), CFG)
    moved = {(r.run, r.metric): r.within for r in shifted}
    assert moved[("adapt-dqn", "steps_to_settle")] is False
    assert moved[("adapt-scratch", "steps_to_settle")] is True  # never settled in both: budget
    text = markdown(shifted, "a", "b")
    assert "**no**" in text and f"of {len(shifted)} IQMs" in text


def test_each_row_carries_a_two_sample_p_and_holm_flags_only_a_real_shift() -> None:
    """Ten seeds a side: a shift of the DQN runs' settle steps is rejected after Holm, the
    unchanged runs are not, and a study against itself has p = 1 everywhere."""
    ten = [1000 + 100 * s for s in range(10)]
    base = {"dqn": ten, "bc": [4000 + 50 * s for s in range(10)], "scratch": [None] * 10}
    moved = dict(base, dqn=[v + 3000 for v in ten])
    same = compare(crossing(base), crossing(base), CFG)
    assert all(r.p_value == 1.0 for r in same)
    rows = compare(crossing(base), crossing(moved), CFG)
    p = {(r.run, r.metric): r.p_value for r in rows}
    assert p[("adapt-dqn", "steps_to_settle")] < 0.001
    assert p[("adapt-bc", "steps_to_settle")] == 1.0
    text = markdown(rows, "a", "b")
    assert text.count("(Holm: differs)") == 2  # dqn's steps to settle and to reach
    assert "2 of" in text.splitlines()[-1]


def test_holm_steps_down_and_stops_at_the_first_p_above_its_threshold() -> None:
    # sorted 0.01 <= 0.05/3, then 0.03 > 0.05/2: only the first (Bonferroni would agree)
    assert holm_rejects([0.01, 0.04, 0.03]) == [True, False, False]
    # 0.001 <= 0.05/3, 0.02 <= 0.05/2, 0.04 <= 0.05: all (Bonferroni would reject only one)
    assert holm_rejects([0.04, 0.001, 0.02]) == [True, True, True]
    assert holm_rejects([]) == []


def _family_cell(root, shift: int) -> None:
    """``seedS/BASE/summary.json`` as a family cell writes them (three bases, six seeds)."""
    for seed in range(6):
        for i, base in enumerate(("dqn", "bc", "scratch")):
            run = root / f"seed{seed}" / base
            run.mkdir(parents=True)
            curve = {"steps_to_settle": 1000 * (i + 1) + shift + seed, "steps_to_reach": 0}
            summary = {"env_steps": 9000, "curve": curve, "final_evaluation": {"accuracy": 0.5}}
            (run / "summary.json").write_text(json.dumps(summary))


def test_a_family_cell_loads_as_a_study_and_the_command_compares_two(tmp_path, capsys) -> None:
    _family_cell(tmp_path / "a", 0)
    _family_cell(tmp_path / "b", 0)
    study = load_study(tmp_path / "a")
    assert sorted(study.runs) == ["adapt-bc", "adapt-dqn", "adapt-scratch"]
    assert study.runs["adapt-bc"][3]["curve"]["steps_to_settle"] == 2003
    assert compare_main([str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    assert "9 of 9 IQMs" in capsys.readouterr().out
    with pytest.raises(UsageError, match="no study results"):
        load_study(tmp_path)


def _record_folder(root, accuracy: float = 0.5, wall: float = 1.0, extra: dict | None = None):
    """One run folder as a study writes it: a summary, a curve, a table and an array file."""
    run = root / "seed0" / "adapt-dqn"
    run.mkdir(parents=True)
    summary = {"commit": str(wall), "wall_s": wall, "final_evaluation": {"accuracy": accuracy}}
    (run / "summary.json").write_text(json.dumps(summary | (extra or {})))
    (run / "curve.csv").write_text(f"steps,wall_s,accuracy\n0,{wall},{accuracy}\n")
    (root / "table.csv").write_text("a,b\n1,2\n")
    (root / "q.npz").write_bytes(b"\x00\x01")


def test_identical_ignores_time_commit_and_new_keys_and_names_every_changed_file(tmp_path) -> None:
    from intersection_adapt.analysis.compare import identical

    _record_folder(tmp_path / "a")
    _record_folder(tmp_path / "b", wall=9.0, extra={"median_wait_s": 1.2})  # later, newer code
    assert identical(tmp_path / "a", tmp_path / "b") == (4, [])
    _record_folder(tmp_path / "c", accuracy=0.6)
    (tmp_path / "c" / "q.npz").write_bytes(b"\x00\x02")
    (tmp_path / "c" / "table.csv").unlink()
    compared, problems = identical(tmp_path / "a", tmp_path / "c")
    assert compared == 4
    assert problems == [
        "q.npz: bytes differ",
        "seed0/adapt-dqn/curve.csv: rows differ",
        "seed0/adapt-dqn/summary.json: final_evaluation differ",
        "table.csv: missing",
    ]


def test_the_identical_command_prints_its_count_and_refuses_what_is_not_a_folder(
    tmp_path, capsys
) -> None:
    _record_folder(tmp_path / "a")
    _record_folder(tmp_path / "b", wall=3.0)
    assert compare_main(["--identical", str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    assert "4 of 4 files of" in capsys.readouterr().out
    with pytest.raises(UsageError, match="is not a folder"):
        compare_main(["--identical", str(tmp_path / "a"), str(tmp_path / "nowhere")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(UsageError, match="no run records"):
        compare_main(["--identical", str(tmp_path / "empty"), str(tmp_path / "b")])
