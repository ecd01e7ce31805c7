"""Every command's flags, walked with bad values: exit 2, one line on stderr, no traceback, and
nothing written; and an OS error at write time: one line, a non-zero exit, nothing half-written.

The commands run in this process (``run_cli`` is what ``python -m`` runs), so the table is fast.
"""

from __future__ import annotations

import errno
import pathlib

import pytest

import grid.__main__ as grid_cli
from intersection_adapt import adapt, bench, calibrate, evaluate, record, report, study, train
from intersection_adapt.cli import run_cli
from intersection_adapt.seeds import MAX_SEED

REPO = pathlib.Path(__file__).resolve().parent.parent

BAD_TOML = {
    "headways": "[scene]\nheadway_min_m = 40.0\nheadway_max_m = 30.0\n",
    "nan_reward": "[rewards]\nsafe_crossing = nan\n",
    "inf_reward": "[rewards]\ncollision = -inf\n",
    "zero_rate": "[scene]\nsimulation_hz = 0\n",
    "negative_speed": "[scene]\nado_speed_mps = -9.0\n",
    "zero_episodes": "[evaluation]\ncurve_episodes = 0\n",
    "gamma": "[dqn]\ngamma = 1.5\n",
    "regime": '[adapt]\nregime = "greedy"\n',
    "bc_rounds": "[bc]\nepisodes = 2\nrounds = 8\n",
}


@pytest.fixture(scope="module")
def paths(tmp_path_factory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("bad")
    from intersection_adapt.config import SCENARIO_DIR

    out = {}
    for name, body in BAD_TOML.items():
        path = root / f"{name}.toml"
        path.write_text(f'extends = "{SCENARIO_DIR / "smoke.toml"}"\n{body}')
        out[name] = str(path)
    afile = root / "a-file"
    afile.write_text("keep me\n")
    out["file"] = str(afile)
    out["under_file"] = str(afile / "run")  # a folder under a file: NotADirectoryError
    out["missing_zip"] = str(root / "missing.zip")
    out["root"] = str(root)
    # results of two commits: the report must refuse to combine them
    mixed = root / "mixed"
    for i, commit in enumerate(("a" * 40, "b" * 40)):
        run = mixed / f"seed{i}" / "adapt-dqn"
        run.mkdir(parents=True)
        (run / "summary.json").write_text(f'{{"commit": "{commit}", "dirty": false}}')
    out["mixed"] = str(mixed)
    return out


S = MAX_SEED
RESULTS = [
    "--grid",
    str(REPO / "results/grid"),
    "--intersection",
    str(REPO / "results/intersection"),
]
CASES = {
    "adapt": [
        ["--base", "dqn", "--gap", "120", "--seed", "-1"],
        ["--base", "dqn", "--gap", "120", "--seed", str(S)],
        ["--base", "dqn", "--gap", "120", "--seed", "99999999999999999999"],
        ["--base", "dqn", "--gap", "120", "--seed", "one"],
        ["--base", "dqn", "--gap", "120", "--steps", "0"],
        ["--base", "dqn", "--gap", "120", "--steps", "-5"],
        ["--base", "dqn", "--gap", "0"],
        ["--base", "dqn", "--gap", "nan"],
        ["--base", "dqn", "--gap", "1e400"],
        ["--base", "dqn", "--gap", "151"],  # wider than the smoke stream's largest gap
        ["--base", "ppo", "--gap", "120"],
        ["--base", "dqn", "--gap", "120", "--regime", "greedy"],
        ["--base", "dqn", "--gap", "120", "--scratch-reference", "{root}"],
        ["--base", "dqn", "--gap", "120", "--threads", "0"],
        ["--base", "dqn", "--gap", "120", "--video", "-1"],
        ["--base", "dqn", "--gap", "120", "--video", "1", "--video-dir", "{under_file}"],
        ["--base", "dqn", "--gap", "120", "--out", "{under_file}"],
        ["--base", "dqn", "--gap", "120", "--out", "{file}"],
        ["--base", "dqn", "--gap", "120", "--base-checkpoint", "{missing_zip}"],
        ["--base", "scratch", "--gap", "120", "--base-checkpoint", "{missing_zip}"],
        ["--base", "dqn", "--gap", "120", "--resume", "--force"],
        ["--base", "dqn", "--gap", "120", "--flags", "psychic"],
        ["--base", "dqn", "--gap", "120", "--flags", "none"],  # the oracle base: other spaces
        *(["--base", "dqn", "--gap", "120", "--scenario", f"{{{n}}}"] for n in BAD_TOML),
    ],
    "train": [
        ["--base", "dqn", "--seed", "-1"],
        ["--base", "dqn", "--seed", str(S)],
        ["--base", "dqn", "--steps", "0"],
        ["--base", "bc", "--episodes", "0"],
        ["--base", "dqn", "--gap", "-80"],
        ["--base", "dqn", "--gap", "1000"],
        ["--base", "ppo"],
        ["--base", "dqn", "--threads", "-2"],
        ["--base", "dqn", "--out", "{under_file}"],
        ["--base", "dqn", "--scenario", "{nan_reward}"],
        ["--base", "dqn", "--scenario", "{headways}"],
    ],
    "evaluate": [
        ["--policy", "expert", "--gap", "80", "--episodes", "0"],
        ["--policy", "expert", "--gap", "80", "--episodes", "10001"],
        ["--policy", "expert", "--gap", "80", "--seed", "-1"],
        ["--policy", "expert", "--gap", "80", "--seed", str(S)],
        ["--policy", "expert", "--gap", "-3"],
        ["--policy", "expert", "--gap", "80", "--expert-gap", "1000"],
        ["--policy", "{missing_zip}", "--gap", "80"],
        ["--policy", "{file}", "--gap", "80"],
        ["--policy", "expert", "--gap", "80", "--scenario", "{zero_rate}"],
        ["--policy", "expert", "--gap", "80", "--flags", "some"],
    ],
    "record": [
        ["--policy", "expert", "--gap", "80", "--out", "{under_file}"],
        ["--policy", "expert", "--gap", "80", "--out", "{file}"],
        ["--policy", "expert", "--gap", "80", "--episodes", "0"],
        ["--policy", "expert", "--gap", "80", "--seed", "-1"],
        ["--policy", "{missing_zip}", "--gap", "80", "--out", "{under_file}"],
        ["--policy", "expert", "--gap", "200"],
        [
            "--policy",
            "expert",
            "--gap",
            "80",
            "--out",
            "{root}/vid",
            "--still",
            "{under_file}/x.png",
        ],
    ],
    "bench": [
        ["--steps", "0"],
        ["--repeats", "0"],
        ["--seed", "-1"],
        ["--scenario", "{negative_speed}"],
    ],
    "study": [
        ["--seeds", "0"],
        ["--first-seed", "-1"],
        ["--first-seed", str(S - 2), "--seeds", "5"],
        ["--workers", "0"],
        ["--executor", "dask"],
        ["--address", "localhost:6379"],
        ["--out", "{under_file}"],
        ["--scenario", "{gamma}"],
        ["--target-scenario", "{regime}"],
    ],
    "report": [
        ["--out", "{under_file}/REPORT.md", "--allow-mixed", *RESULTS],
        ["--out", "{root}", "--allow-mixed", *RESULTS],
        ["--out", "{root}/REPORT.md", "--grid", "{root}", "--intersection", "{mixed}"],
        ["--grid", "{under_file}", "--intersection", "{under_file}"],
    ],
    "grid": [
        ["--seeds", "0"],
        ["--first-seed", "-1"],
        ["--episodes", "0"],
        ["--rollouts", "0"],
        ["--target-entry", "biggest"],
        ["--out", "{under_file}"],
        ["--out", "{file}"],
    ],
    "calibrate": [
        ["--rules", "300"],  # wider than the family's largest gap (250 px)
        ["--rules", "0"],
        ["--rules", "80", "nan"],
        ["--episodes", "0"],
        ["--search-episodes", "20000"],
        ["--scenario", "nope"],
        ["--out", "{file}"],
        ["--out", "{under_file}"],
    ],
}
MAINS = {
    "calibrate": calibrate.main,
    "adapt": adapt.main,
    "train": train.main,
    "evaluate": evaluate.main,
    "record": record.main,
    "bench": bench.main,
    "study": study.main,
    "report": report.main,
}
DEFAULT_SCENARIO = {"adapt", "train", "evaluate", "record", "bench"}


def _call(command: str, argv: list[str]) -> int:
    try:
        if command == "grid":
            return grid_cli.main(argv)
        return run_cli(MAINS[command], argv)
    except SystemExit as stop:  # argparse's own exit
        return int(stop.code)


@pytest.mark.parametrize(("command", "argv"), [(c, a) for c, cases in CASES.items() for a in cases])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(
    command, argv, paths, capsys, tmp_path, monkeypatch
) -> None:
    monkeypatch.chdir(tmp_path)  # default output folders land here, and must not appear
    argv = [a.format(**paths) for a in argv]
    if command in DEFAULT_SCENARIO and "--scenario" not in argv:
        argv += ["--scenario", "smoke"]
    if command == "adapt" and "--out" not in argv:
        argv += ["--out", str(tmp_path / "unused")]
    code = _call(command, argv)
    err = capsys.readouterr().err
    assert code == 2, (argv, err)
    assert "Traceback" not in err, argv
    assert len([line for line in err.splitlines() if line.strip()]) == 1, (argv, err)
    assert pathlib.Path(paths["file"]).read_text() == "keep me\n"
    assert not list(tmp_path.iterdir()), (argv, list(tmp_path.iterdir()))


def test_disk_full_at_write_time_is_one_line_and_leaves_nothing_half_written(
    tmp_path, capsys, monkeypatch
) -> None:
    real = pathlib.Path.write_text

    def full_for_summary(self, data, *args, **kwargs):
        if self.name == ".summary.tmp.json":
            real(self, data[: len(data) // 2])  # a partial write, then the disk is full
            raise OSError(errno.ENOSPC, "No space left on device", str(self))
        return real(self, data, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "write_text", full_for_summary)
    out = tmp_path / "run"
    argv = ["--base", "scratch", "--gap", "100", "--scenario", "smoke", "--steps", "300"]
    argv += ["--no-progress", "--out", str(out)]
    code = run_cli(adapt.main, argv)
    err = capsys.readouterr().err
    assert code == 1 and "No space left on device" in err, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (out / "summary.json").exists()
    assert not list(out.rglob(".*.tmp*"))
