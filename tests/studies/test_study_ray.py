"""The study on a real multi-node Ray cluster survives a lost node (slow: ``make test-slow``).

``ray.cluster_utils.Cluster`` starts a head node and a worker node on this machine. The worker
node is started with ``KILL_NODE_ENV`` set, and Ray's worker set-up hook (``_kill_hook``, run in
every worker process as it starts) replaces ``run_group`` in the workers of that node only, so
that the first unit started there kills the node's raylet from inside (no timing involved):
every unit then running on it is lost and Ray retries it on the head node. The package holds
no fault-injection code. The study must still finish with every run present exactly once
and with the same numbers as the local process pool.
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest

from intersection_adapt.study import main

pytestmark = pytest.mark.slow

#: Set in the environment of the worker node only: its workers' set-up hook arms the fault.
KILL_NODE_ENV = "INTERSECTION_ADAPT_TEST_KILL_NODE"
ARGS = ["--seeds", "2", "--scenario", "smoke", "--target-scenario", "smoke", "--allow-mixed"]


def _summaries(root: Path) -> dict[str, dict]:
    keep = ("final_evaluation", "episodes", "env_steps", "mse_both", "states", "curve")
    out = {}
    for path in sorted(root.rglob("summary.json")):
        data = json.loads(path.read_text())
        out[str(path.relative_to(root))] = {k: data[k] for k in keep if k in data}
    return out


def _kill_hook(marker: str):
    """Ray's ``worker_process_setup_hook`` (pickled by value: a closure): in a worker of the
    node started with ``KILL_NODE_ENV``, the first unit to start SIGKILLs that node's raylet,
    once over the whole cluster (``marker`` is created exclusively)."""

    def hook() -> None:
        if os.environ.get(KILL_NODE_ENV) is None:
            return
        from intersection_adapt.studies import executors

        real = executors.run_group

        def killing(group, together=True):
            try:
                fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                return real(group, together)
            os.write(fd, f"{os.getpid()} {os.getppid()}\n".encode())
            os.close(fd)
            os.kill(os.getppid(), signal.SIGKILL)  # the raylet that started this worker
            os._exit(1)

        executors.run_group = killing

    return hook


def test_study_survives_a_killed_worker_node(tmp_path, monkeypatch) -> None:
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    marker = tmp_path / "killed"
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    try:
        monkeypatch.setenv(KILL_NODE_ENV, str(marker))  # seen only by the node started next
        cluster.add_node(num_cpus=1)
        monkeypatch.delenv(KILL_NODE_ENV)
        cluster.wait_for_nodes()
        ray.init(
            address=cluster.address,
            log_to_driver=False,
            runtime_env={"worker_process_setup_hook": _kill_hook(str(marker))},
        )
        assert len([n for n in ray.nodes() if n["Alive"]]) == 2
        out = tmp_path / "ray"
        assert main([*ARGS, "--out", str(out), "--executor", "ray", "--workers", "2"]) == 0
        assert marker.is_file(), "no task ever started on the worker node"
        # the hook SIGKILLed that node's raylet: it is gone, or a zombie its parent (this
        # process, which started the node) has not reaped yet; no waiting on Ray's health check
        raylet = int(marker.read_text().split()[1])
        status = Path(f"/proc/{raylet}/status")
        assert not status.exists() or "State:\tZ" in status.read_text()
    finally:
        ray.shutdown()
        cluster.shutdown()
    record = json.loads((out / "study.json").read_text())
    names = [t["task"] for t in record["tasks"]]
    assert len(names) == len(set(names)) == 2 * 5 + 2 * 2 + 1  # every run, once
    assert {t["status"] for t in record["tasks"]} == {"done"}
    local = tmp_path / "local"
    assert main([*ARGS, "--out", str(local), "--workers", "2"]) == 0
    assert _summaries(out) == _summaries(local)
    assert len(_summaries(out)) == 15
    assert os.environ.get(KILL_NODE_ENV) is None
