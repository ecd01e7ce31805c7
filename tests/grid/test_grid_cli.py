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
