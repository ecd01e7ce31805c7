"""The sweep runner: its plan, and the same summaries through the local pool and through Ray."""

import json
from pathlib import Path

import pytest

from intersection_adapt.study import main, plan, run_task


def test_plan_has_two_phases_per_seed(tmp_path) -> None:
    first, second = plan([0, 1], tmp_path, "smoke", "gap120")
    assert sorted(t.name for t in first) == ["mc-q", "seed0/train-bc", "seed0/train-dqn",
                                             "seed1/train-bc", "seed1/train-dqn"]  # fmt: skip
    assert len(second) == 2 * 3 + 2 * 2
    assert {t.base for t in second if t.kind == "adapt"} == {"dqn", "bc", "scratch"}


def test_a_failed_task_is_reported_not_raised(tmp_path) -> None:
    (task,) = [t for t in plan([0], tmp_path, "smoke", "smoke")[1] if t.name == "seed0/adapt-dqn"]
    result = run_task(task)  # its base was never trained
    assert result["status"].startswith("failed")
    assert (Path(task.out) / "error.txt").is_file() or "exit 2" in result["status"]


def _summaries(root: Path) -> dict[str, object]:
    out = {}
    for path in sorted(root.rglob("summary.json")):
        data = json.loads(path.read_text())
        keep = {k: data[k] for k in ("final_evaluation", "episodes", "env_steps", "mse_both",
                                     "states") if k in data}  # fmt: skip
        if "curve" in data:
            keep["curve"] = data["curve"]
        out[str(path.relative_to(root))] = keep
    return out


@pytest.fixture(scope="module")
def local_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local")
    assert main(["--seeds", "2", "--out", str(out), "--scenario", "smoke",
                 "--target-scenario", "smoke"]) == 0  # fmt: skip
    return out


def test_sweep_is_resumable(local_run) -> None:
    before = (local_run / "seed0" / "train-dqn" / "summary.json").read_text()
    assert main(["--seeds", "2", "--out", str(local_run), "--scenario", "smoke",
                 "--target-scenario", "smoke"]) == 0  # fmt: skip
    record = json.loads((local_run / "study.json").read_text())
    assert {t["status"] for t in record["tasks"]} == {"skipped"}
    assert (local_run / "seed0" / "train-dqn" / "summary.json").read_text() == before


def test_ray_executor_gives_the_same_summaries(local_run, tmp_path) -> None:
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    assert main(["--seeds", "2", "--out", str(out), "--scenario", "smoke",
                 "--target-scenario", "smoke", "--executor", "ray"]) == 0  # fmt: skip
    local, remote = _summaries(local_run), _summaries(out)
    assert len(local) == 2 * 5 + 2 * 2 + 1
    assert local == remote
