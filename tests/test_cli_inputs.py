"""Every command's flags, walked with bad values: exit 2, one line on stderr, no traceback, and
nothing written; and an OS error at write time: one line, a non-zero exit, nothing half-written.

The commands run in this process (``run_cli`` is what ``python -m`` runs), so the table is fast.
"""

from __future__ import annotations

import errno
import pathlib
import re
import zipfile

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


FINISHED = '{"kept": true}\n'


def _spaces_mismatch_checkpoint(path: pathlib.Path) -> pathlib.Path:
    """An SB3 DQN zip whose observation space (4 values) is not the crossing's."""
    import gymnasium as gym
    from stable_baselines3 import DQN

    class Other(gym.Env):
        observation_space = gym.spaces.Box(-1, 1, (4,))
        action_space = gym.spaces.Discrete(2)

        def reset(self, *, seed=None, options=None):
            return self.observation_space.sample(), {}

        def step(self, action):
            return self.observation_space.sample(), 0.0, True, False, {}

    DQN("MlpPolicy", Other(), policy_kwargs={"net_arch": [8]}).save(path)
    return path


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
    out["oracle_zip"] = str(REPO / "checkpoints" / "dqn-gap80.zip")
    base = (REPO / "checkpoints" / "dqn-gap80.zip").read_bytes()
    (root / "truncated.zip").write_bytes(base[: len(base) // 2])
    out["truncated_zip"] = str(root / "truncated.zip")
    with zipfile.ZipFile(root / "not-sb3.zip", "w") as z:
        z.writestr("hello.txt", "hi")
    out["not_sb3_zip"] = str(root / "not-sb3.zip")
    out["mismatch_zip"] = str(_spaces_mismatch_checkpoint(root / "mismatch.zip"))
    (root / "finished").mkdir()
    (root / "finished" / "summary.json").write_text(FINISHED)
    out["finished"] = str(root / "finished")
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
        ["--base", "dqn", "--gap", "-120"],
        ["--base", "dqn", "--gap", "wide"],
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
        ["--base", "dqn", "--gap", "120", "--base-checkpoint", "{truncated_zip}"],
        ["--base", "dqn", "--gap", "120", "--base-checkpoint", "{not_sb3_zip}"],
        ["--base", "dqn", "--gap", "120", "--base-checkpoint", "{mismatch_zip}"],  # other spaces
        ["--base", "dqn", "--gap", "120", "--out", "{finished}"],  # finished, no --force
        ["--base", "dqn", "--gap", "120", "--out", "{root}/fresh", "--resume"],  # nothing there
        ["--base", "dqn", "--gap", "120", "--scenario", "no-such"],
        ["--base", "dqn", "--gap", "120", "--resume", "--force"],
        ["--base", "dqn", "--gap", "120", "--flags", "psychic"],
        # the oracle base seen through `none` flags: other spaces
        ["--base", "dqn", "--gap", "120", "--flags", "none", "--base-checkpoint", "{oracle_zip}"],
        ["--base", "dqn", "--gap", "120", "--flags", "none"],  # no shipped oracle base for none
        ["--base", "dqn", "--gap", "120", "--source-gap", "0"],
        ["--base", "dqn", "--gap", "120", "--source-gap", "151"],
        ["--base", "bc", "--gap", "120", "--source-gap", "100"],  # no shipped base of that rule
        # the family's 160-px bases were kept, not shipped: none learnt its rule
        ["--base", "bc", "--gap", "80", "--source-gap", "160", "--scenario", "family-v2"],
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
        ["--policy", "expert", "--gap", "wide"],
        ["--policy", "expert", "--gap", "80", "--scenario", "nope"],
        ["--policy", "expert", "--gap", "80", "--expert-gap", "1000"],
        ["--policy", "{missing_zip}", "--gap", "80"],
        ["--policy", "{file}", "--gap", "80"],
        ["--policy", "expert", "--gap", "80", "--scenario", "{zero_rate}"],
        ["--policy", "expert", "--gap", "80", "--flags", "some"],
    ],
    "record": [
        ["--gap", "80"],
        ["--study", "{file}"],
        ["--study", "{mixed}"],
        ["--study", "{root}", "--policy", "expert"],
        ["--study", "{root}", "--regime", "greedy"],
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
        ["--against", "{root}"],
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
        ["--ensemble", "0"],
    ],
    "report": [
        ["--out", "{under_file}/REPORT.md", "--no-readme", "--allow-mixed", *RESULTS],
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
        ["--patience", "-1"],
        ["--patience", "two"],
        ["--out", "{file}"],
        ["--out", "{under_file}"],
    ],
}
#: The message each bad input must give (``{path}``: any one path), so that no case passes
#: for another reason than its own.
MESSAGES = {
    "adapt --base dqn --gap 120 --seed -1": (
        "argument --seed: expected a seed in [0, 1048575], got -1"
    ),
    "adapt --base dqn --gap 120 --seed 1048576": (
        "argument --seed: expected a seed in [0, 1048575], got 1048576"
    ),
    "adapt --base dqn --gap 120 --seed 99999999999999999999": (
        "argument --seed: expected a seed in [0, 1048575], got 99999999999999999999"
    ),
    "adapt --base dqn --gap 120 --seed one": "argument --seed: expected a whole number, got 'one'",
    "adapt --base dqn --gap 120 --steps 0": (
        "argument --steps: expected a positive whole number, got 0"
    ),
    "adapt --base dqn --gap 120 --steps -5": (
        "argument --steps: expected a positive whole number, got -5"
    ),
    "adapt --base dqn --gap 0": "argument --gap: expected a positive number, got 0",
    "adapt --base dqn --gap nan": "argument --gap: expected a positive number, got nan",
    "adapt --base dqn --gap 1e400": "argument --gap: expected a positive number, got 1e400",
    "adapt --base dqn --gap -120": "argument --gap: expected a positive number, got -120",
    "adapt --base dqn --gap wide": "argument --gap: expected a number, got 'wide'",
    "adapt --base dqn --gap 151": (
        "the gap of 151 px is wider than any gap scenario 'smoke' spawns: the largest reachable gap"
    ),
    "adapt --base ppo --gap 120": (
        "argument --base: invalid choice: 'ppo' (choose from 'dqn', 'bc', 'scratch')"
    ),
    "adapt --base dqn --gap 120 --regime greedy": (
        "argument --regime: unknown regime 'greedy': use behaviours policy, random, expert joined"
    ),
    "adapt --base dqn --gap 120 --scratch-reference {root}": (
        "--scratch-reference {path} no finished adaptation run there"
    ),
    "adapt --base dqn --gap 120 --threads 0": (
        "argument --threads: expected a positive whole number, got 0"
    ),
    "adapt --base dqn --gap 120 --video -1": (
        "argument --video: expected a positive whole number, got -1"
    ),
    "adapt --base dqn --gap 120 --video 1 --video-dir {under_file}": (
        "--video-dir {path} cannot be used (Not a directory)"
    ),
    "adapt --base dqn --gap 120 --out {under_file}": (
        "output folder {path} cannot be used (Not a directory)"
    ),
    "adapt --base dqn --gap 120 --out {file}": "output {path} exists and is not a folder",
    "adapt --base dqn --gap 120 --base-checkpoint {missing_zip}": (
        "checkpoint {path} does not exist"
    ),
    "adapt --base dqn --gap 120 --base-checkpoint {truncated_zip}": (
        "checkpoint {path} is not a readable zip (File is not a zip file)"
    ),
    "adapt --base dqn --gap 120 --base-checkpoint {not_sb3_zip}": (
        "checkpoint {path} is not a stable-baselines3 model (no data/policy.pth)"
    ),
    "adapt --base dqn --gap 120 --base-checkpoint {mismatch_zip}": (
        "checkpoint {path} observes Box(-1.0, 1.0, (4,), float32), the scenario Box("
    ),
    "adapt --base dqn --gap 120 --out {finished}": (
        "{path} already holds a finished run (use --force to overwrite, or --out)"
    ),
    "adapt --base dqn --gap 120 --out {root}/fresh --resume": (
        "nothing to resume in {path} (no readable state.json)"
    ),
    "adapt --base dqn --gap 120 --scenario no-such": "{path} no such scenario file",
    "adapt --base dqn --gap 120 --source-gap 0": (
        "argument --source-gap: expected a positive number, got 0"
    ),
    "adapt --base dqn --gap 120 --source-gap 151": (
        "the --source-gap of 151 px is wider than any gap scenario 'smoke' spawns"
    ),
    "adapt --base bc --gap 120 --source-gap 100": "checkpoint {path} does not exist",
    "adapt --base bc --gap 80 --source-gap 160 --scenario family-v2": (
        "no bc base of the 160 px rule ships for paper flags: none of the 5 kept in "
        "checkpoints/family-v2/bases/paper/gap160/bc learnt it (checkpoints/family-v2/bases/"
        "bases.csv); to adapt from one anyway, pass --base-checkpoint "
        "checkpoints/family-v2/bases/paper/gap160/bc/seed0/model.zip"
    ),
    "adapt --base scratch --gap 120 --base-checkpoint {missing_zip}": (
        "--base scratch takes no --base-checkpoint"
    ),
    "adapt --base dqn --gap 120 --resume --force": (
        "argument --force: not allowed with argument --resume"
    ),
    "adapt --base dqn --gap 120 --flags psychic": (
        "argument --flags: invalid choice: 'psychic' "
        "(choose from 'oracle', 'paper', 'none', 'gaps')"
    ),
    "adapt --base dqn --gap 120 --flags none --base-checkpoint {oracle_zip}": (
        "checkpoint {path} observes Box(-1.0, 1.0, (16,), float32), the scenario Box(-1.0, 1.0,"
    ),
    "adapt --base dqn --gap 120 --flags none": "checkpoint {path} does not exist",
    "adapt --base dqn --gap 120 --scenario {headways}": (
        "{path} 'scene.headway_min_m' (40) must not exceed 'headway_max_m' (30)"
    ),
    "adapt --base dqn --gap 120 --scenario {nan_reward}": (
        "{path} 'rewards.safe_crossing' must be a finite number, not nan"
    ),
    "adapt --base dqn --gap 120 --scenario {inf_reward}": (
        "{path} 'rewards.collision' must be a finite number, not -inf"
    ),
    "adapt --base dqn --gap 120 --scenario {zero_rate}": (
        "{path} 'scene.simulation_hz' must be positive, not 0"
    ),
    "adapt --base dqn --gap 120 --scenario {negative_speed}": (
        "{path} 'scene.ado_speed_mps' must be positive, not -9.0"
    ),
    "adapt --base dqn --gap 120 --scenario {zero_episodes}": (
        "{path} 'evaluation.curve_episodes' must be in [1, 10000], not 0"
    ),
    "adapt --base dqn --gap 120 --scenario {gamma}": (
        "{path} 'dqn.gamma' must be in [0, 1], not 1.5"
    ),
    "adapt --base dqn --gap 120 --scenario {regime}": (
        "{path} unknown regime 'greedy': use behaviours policy, random, expert joined by '+'"
    ),
    "adapt --base dqn --gap 120 --scenario {bc_rounds}": (
        "{path} 'bc.rounds' (8) must not exceed 'episodes' (2)"
    ),
    "train --base dqn --seed -1": "argument --seed: expected a seed in [0, 1048575], got -1",
    "train --base dqn --seed 1048576": (
        "argument --seed: expected a seed in [0, 1048575], got 1048576"
    ),
    "train --base dqn --steps 0": "argument --steps: expected a positive whole number, got 0",
    "train --base bc --episodes 0": "argument --episodes: expected a positive whole number, got 0",
    "train --base dqn --gap -80": "argument --gap: expected a positive number, got -80",
    "train --base dqn --gap 1000": (
        "the gap of 1000 px is wider than any gap scenario 'smoke' spawns: the largest reachable"
    ),
    "train --base ppo": "argument --base: invalid choice: 'ppo' (choose from 'dqn', 'bc')",
    "train --base dqn --threads -2": "argument --threads: expected a positive whole number, got -2",
    "train --base dqn --out {under_file}": "output folder {path} cannot be used (Not a directory)",
    "train --base dqn --scenario {nan_reward}": (
        "{path} 'rewards.safe_crossing' must be a finite number, not nan"
    ),
    "train --base dqn --scenario {headways}": (
        "{path} 'scene.headway_min_m' (40) must not exceed 'headway_max_m' (30)"
    ),
    "evaluate --policy expert --gap 80 --episodes 0": (
        "argument --episodes: expected a positive whole number, got 0"
    ),
    "evaluate --policy expert --gap 80 --episodes 10001": (
        "argument --episodes: expected at most 10000 episodes (one evaluation block), got 10001"
    ),
    "evaluate --policy expert --gap 80 --seed -1": (
        "argument --seed: expected a seed in [0, 1048575], got -1"
    ),
    "evaluate --policy expert --gap 80 --seed 1048576": (
        "argument --seed: expected a seed in [0, 1048575], got 1048576"
    ),
    "evaluate --policy expert --gap -3": "argument --gap: expected a positive number, got -3",
    "evaluate --policy expert --gap wide": "argument --gap: expected a number, got 'wide'",
    "evaluate --policy expert --gap 80 --scenario nope": "{path} no such scenario file",
    "evaluate --policy expert --gap 80 --expert-gap 1000": (
        "the expert's gap of 1000 px is wider than any gap scenario 'smoke' spawns: the largest"
    ),
    "evaluate --policy {missing_zip} --gap 80": "checkpoint {path} does not exist",
    "evaluate --policy {file} --gap 80": (
        "checkpoint {path} is not a readable zip (File is not a zip file)"
    ),
    "evaluate --policy expert --gap 80 --scenario {zero_rate}": (
        "{path} 'scene.simulation_hz' must be positive, not 0"
    ),
    "evaluate --policy expert --gap 80 --flags some": (
        "argument --flags: invalid choice: 'some' (choose from 'oracle', 'paper', 'none', 'gaps')"
    ),
    "record --gap 80": "--policy and --gap are required (or --study)",
    "record --policy expert --gap 80 --rerun {root}": (
        "--rerun and --prepare-rerun go with --study"
    ),
    "record --policy expert --gap 80 --prepare-rerun {root}": (
        "--rerun and --prepare-rerun go with --study"
    ),
    "record --study {file}": "--study {path} is not a folder",
    "record --study {mixed}": "{path}: not an adaptation record",
    "record --study {root} --policy expert": (
        "--study chooses its policies and rules: drop --policy and --gap"
    ),
    "record --study {root} --regime greedy": "argument --regime: unknown regime 'greedy'",
    "record --policy expert --gap 80 --out {under_file}": (
        "--out {path} cannot be used (Not a directory)"
    ),
    "record --policy expert --gap 80 --out {file}": "--out {path} exists and is not a folder",
    "record --policy expert --gap 80 --episodes 0": (
        "argument --episodes: expected a positive whole number, got 0"
    ),
    "record --policy expert --gap 80 --seed -1": (
        "argument --seed: expected a seed in [0, 1048575], got -1"
    ),
    "record --policy {missing_zip} --gap 80 --out {under_file}": "checkpoint {path} does not exist",
    "record --policy expert --gap 200": (
        "the gap of 200 px is wider than any gap scenario 'smoke' spawns: the largest reachable gap"
    ),
    "record --policy expert --gap 80 --out {root}/vid --still {under_file}/x.png": (
        "--still folder {path} cannot be used (Not a directory)"
    ),
    "bench --steps 0": "argument --steps: expected a positive whole number, got 0",
    "bench --repeats 0": "argument --repeats: expected a positive whole number, got 0",
    "bench --seed -1": "argument --seed: expected a seed in [0, 1048575], got -1",
    "bench --scenario {negative_speed}": "{path} 'scene.ado_speed_mps' must be positive, not -9.0",
    "bench --against {root}": "argument --against: '{path}' is not a checkout of this project",
    "study --seeds 0": "argument --seeds: expected a positive whole number, got 0",
    "study --first-seed -1": "argument --first-seed: expected a seed in [0, 1048575], got -1",
    "study --first-seed 1048574 --seeds 5": "--first-seed + --seeds must not exceed 1048576",
    "study --workers 0": "argument --workers: expected a positive whole number, got 0",
    "study --executor dask": (
        "argument --executor: invalid choice: 'dask' (choose from 'local', 'ray')"
    ),
    "study --address localhost:6379": "--address is for --executor ray",
    "study --ensemble 0": "argument --ensemble: expected a positive whole number, got 0",
    "study --out {under_file}": "--out {path} cannot be used (Not a directory)",
    "study --scenario {gamma}": "{path} 'dqn.gamma' must be in [0, 1], not 1.5",
    "study --target-scenario {regime}": (
        "{path} unknown regime 'greedy': use behaviours policy, random, expert joined by '+'"
    ),
    "report --out {under_file}/REPORT.md --no-readme --allow-mixed {results}": (
        "report folder {path} cannot be used (Not a directory)"
    ),
    "report --out {root} --allow-mixed {results}": "--out {path} is a folder; name the report file",
    "report --out {root}/REPORT.md --grid {root} --intersection {mixed}": (
        "refusing to combine results from 2 provenance(s): aaaaaaaaaaaa x1, bbbbbbbbbbbb x1 (rerun"
    ),
    "report --grid {under_file} --intersection {under_file}": (
        "no run records under {path} or {path} run the studies first"
    ),
    "grid --seeds 0": "argument --seeds: expected a positive whole number, got 0",
    "grid --first-seed -1": "argument --first-seed: expected a seed in [0, 2147483647], got -1",
    "grid --episodes 0": "argument --episodes: expected a positive whole number, got 0",
    "grid --rollouts 0": "argument --rollouts: expected a positive whole number, got 0",
    "grid --target-entry biggest": (
        "argument --target-entry: invalid choice: 'biggest' (choose from 'taken', 'max')"
    ),
    "grid --out {under_file}": "--out {path} cannot be used (Not a directory)",
    "grid --out {file}": "output {path} exists and is not a folder",
    "calibrate --rules 300": (
        "the rule of 300 px is wider than any gap scenario 'family' spawns: the largest reachable"
    ),
    "calibrate --rules 0": "argument --rules: expected a positive number, got 0",
    "calibrate --rules 80 nan": "argument --rules: expected a positive number, got nan",
    "calibrate --episodes 0": "argument --episodes: expected a positive whole number, got 0",
    "calibrate --search-episodes 20000": (
        "argument --search-episodes: expected at most 10000 episodes (one evaluation block), got"
    ),
    "calibrate --scenario nope": "{path} no such scenario file",
    "calibrate --patience -1": "argument --patience: expected a whole number >= 0, got -1",
    "calibrate --patience two": "argument --patience: expected a whole number, got 'two'",
    "calibrate --out {file}": "--out {path} exists and is not a folder",
    "calibrate --out {under_file}": "--out {path} cannot be used (Not a directory)",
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
    template, argv = argv, [a.format(**paths) for a in argv]
    if command in DEFAULT_SCENARIO and "--scenario" not in argv:
        argv += ["--scenario", "smoke"]
    if command == "adapt" and "--out" not in argv:
        argv += ["--out", str(tmp_path / "unused")]
    key = f"{command} {' '.join(template)}".replace(" ".join(RESULTS), "{results}")
    code = _call(command, argv)
    err = capsys.readouterr().err
    assert code == 2, (argv, err)
    pattern = r"\S+".join(re.escape(part) for part in MESSAGES[key].split("{path}"))
    assert re.search(pattern, err), (key, err)
    assert "Traceback" not in err, argv
    assert len([line for line in err.splitlines() if line.strip()]) == 1, (argv, err)
    assert pathlib.Path(paths["file"]).read_text() == "keep me\n"
    assert (pathlib.Path(paths["finished"]) / "summary.json").read_text() == FINISHED
    assert not (pathlib.Path(paths["root"]) / "fresh").exists()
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
