"""The grid command line, end to end on a tiny budget."""

import json
import subprocess
import sys

import pytest

from grid.__main__ import OUTPUTS, main


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "grid", *args], capture_output=True, text=True, timeout=300
    )


def test_quick_writes_every_output_and_refuses_to_overwrite(tmp_path) -> None:
    out = tmp_path / "grid"
    res = _run("--quick", "--seeds", "2", "--episodes", "60", "--out", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    for name in OUTPUTS:
        assert (out / name).stat().st_size > 0, name
    record = json.loads((out / "run.json").read_text())
    assert record["seeds"] == [0, 1]
    assert record["settings"]["learner"]["episodes"] == 60
    assert "numpy" in record["versions"]
    table1 = (out / "table1.csv").read_text().splitlines()
    assert len(table1) == 1 + 8
    assert len((out / "table2.csv").read_text().splitlines()) == 1 + 16

    before = (out / "table1.md").read_text()
    again = _run("--quick", "--out", str(out))
    assert again.returncode == 2
    assert "already holds a finished run" in again.stderr
    assert "Traceback" not in again.stderr
    assert (out / "table1.md").read_text() == before


def test_bad_flags_exit_2_with_one_line(tmp_path, capsys) -> None:
    """In this process (the ``python -m grid`` path is the test above's): argparse's exit 2
    and its one ``error:`` line, before anything is written."""
    for args in (["--seeds", "0"], ["--episodes", "ten"], ["--target-entry", "min"]):
        with pytest.raises(SystemExit) as exit_:
            main([*args, "--out", str(tmp_path / "x")])
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and err.count("error:") == 1
        assert not (tmp_path / "x").exists()


class _Stop(Exception):
    """The interruption a test raises from inside the retraining."""


def test_an_interrupted_side_study_resumes_to_the_same_outputs(monkeypatch, tmp_path) -> None:
    """The dose study, stopped from inside its third batched call, then run again with the same
    command: the one kept retraining call is not trained again, the outputs equal an
    uninterrupted run's, and the kept calls are gone once the outputs are written."""
    from grid import dose

    args = ["--dose", "--seeds", "1", "--episodes", "20", "--no-progress"]
    monkeypatch.setattr(dose, "STREAM_BYTES", 9 * 20 * 3 * 20)  # three networks a call
    real, calls, stop_at = dose.train_batch, [], [0]

    def counted(*a, **k):
        calls.append(1)
        if len(calls) == stop_at[0]:
            raise _Stop
        return real(*a, **k)

    monkeypatch.setattr(dose, "train_batch", counted)
    assert main([*args, "--out", str(tmp_path / "whole")]) == 0
    whole = len(calls)  # the bases' call and the retraining's
    assert whole > 3
    calls.clear()
    stop_at[0] = 3
    out = tmp_path / "resumed"
    with pytest.raises(_Stop):
        main([*args, "--out", str(out)])
    assert len(list((out / ".parts").glob("*.npy"))) == 1  # the bases' call is not kept
    assert not (out / "run.json").exists() and not (out / ".writer.json").exists()
    calls.clear()
    stop_at[0] = 0
    assert main([*args, "--out", str(out)]) == 0
    assert len(calls) == whole - 1
    assert (out / "runs.csv").read_text() == (tmp_path / "whole" / "runs.csv").read_text()
    assert not (out / ".parts").exists()


def test_a_held_folder_is_refused_with_one_line(tmp_path, capsys) -> None:
    from intersection_adapt.locks import folder_lock

    out = tmp_path / "held"
    with folder_lock(out, "another study"):
        assert main(["--dose", "--seeds", "1", "--episodes", "20", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is being written by" in err and "another study" in err
    assert sorted(p.name for p in out.iterdir()) == [".writer.lock"]
