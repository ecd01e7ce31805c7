"""One writer per folder: a second command on a held folder stops in one line naming the
holder, a lock left by a killed process is taken over, and ``--wait`` waits. The holder is
another process, driven through its pipes (no sleeps)."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from intersection_adapt import locks
from intersection_adapt.cli import run_cli
from intersection_adapt.errors import UsageError

HOLD = """
import sys
from intersection_adapt.locks import folder_lock
with folder_lock(sys.argv[1], "python -m intersection_adapt.study --out held"):
    print("held", flush=True)
    sys.stdin.readline()
"""


@pytest.fixture
def holder(tmp_path):
    """A process holding ``tmp_path / "out"``; yields (process, folder)."""
    folder = tmp_path / "out"
    child = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(folder)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout.readline().strip() == "held"
    yield child, folder
    if child.poll() is None:
        child.kill()
    child.wait()


def test_a_second_study_on_a_held_folder_exits_2_in_one_line(holder, capsys):
    from intersection_adapt.study import main

    child, folder = holder
    argv = ["--scenario", "smoke", "--target-scenario", "smoke", "--seeds", "1"]
    assert run_cli(main, [*argv, "--out", str(folder)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"is being written by pid {child.pid} on " in err
    assert "intersection_adapt.study --out held" in err
    assert not (folder / "study.json").exists()


def test_a_lock_left_by_a_killed_process_is_taken_over(holder, capsys):
    child, folder = holder
    child.send_signal(signal.SIGKILL)
    child.wait()
    assert locks.holder(folder)["pid"] == child.pid  # its record is left behind
    with locks.folder_lock(folder, "the next command"):
        assert locks.holder(folder)["command"] == "the next command"
    err = capsys.readouterr().err
    assert f"left locked by pid {child.pid}" in err and "taking it over" in err
    assert locks.holder(folder) is None


def test_an_error_inside_ends_the_holder_cleanly(tmp_path, capsys):
    with pytest.raises(RuntimeError), locks.folder_lock(tmp_path, "first"):
        raise RuntimeError("a failed run")
    with locks.folder_lock(tmp_path, "second"):
        pass
    assert "taking it over" not in capsys.readouterr().err


def test_wait_blocks_until_the_holder_ends(holder, monkeypatch):
    child, folder = holder
    tried = threading.Event()

    class Watched(locks.FileLock):
        def _acquire(self) -> None:
            super()._acquire()
            if not self.is_locked:
                tried.set()  # one attempt failed: the holder still holds

    monkeypatch.setattr(locks, "FileLock", Watched)
    with pytest.raises(UsageError), locks.folder_lock(folder, "impatient"):
        pass
    got: list[str] = []

    def patient() -> None:
        with locks.folder_lock(folder, "patient", wait=True):
            got.append(str(locks.holder(folder)["command"]))

    tried.clear()
    thread = threading.Thread(target=patient)
    thread.start()
    tried.wait()
    assert not got
    child.stdin.write("\n")
    child.stdin.flush()
    child.wait()
    thread.join()
    assert got == ["patient"]


def test_a_file_in_the_folders_place_is_one_line(tmp_path):
    (tmp_path / "a-file").write_text("keep me\n")
    with (
        pytest.raises(UsageError, match="exists and is not a folder"),
        locks.folder_lock(tmp_path / "a-file", "x"),
    ):
        pass
    assert (tmp_path / "a-file").read_text() == "keep me\n"


def test_every_writing_command_takes_the_lock():
    """The commands that write a run, a study or the report name the lock (a command that
    forgot it would write beside another)."""
    root = Path(__file__).resolve().parents[1] / "intersection_adapt"
    for name in ("adapt", "train", "study", "report"):
        text = (root / f"{name}.py").read_text()
        assert "folder_lock(" in text or "cli.holding(" in text, name
