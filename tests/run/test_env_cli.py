"""The evaluate, record and bench command lines: valid JSON out, one-line errors."""

import json
import subprocess
import sys

import pytest

from intersection_adapt.config import load_scenario


def _run(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", f"intersection_adapt.{module}", *args],
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_evaluate_prints_json() -> None:
    res = _run("evaluate", "--policy", "expert", "--gap", "80", "--episodes", "5", "--json")
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    assert report["episodes"] == 5
    total = report["accuracy"] + report["collision"] + report["unsafe"] + report["frozen"]
    assert abs(total - 1.0) < 1e-9
    assert report["accuracy"] == 1.0


def test_bench_prints_json() -> None:
    res = _run("bench", "--steps", "30", "--repeats", "1", "--json")
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    rates = report["steps_per_s"]
    assert set(rates) == {"stock_intersection_v0", "crossing"} and min(rates.values()) > 0
    ratio = rates["crossing"] / rates["stock_intersection_v0"]
    assert report["ratio_crossing_vs_stock"] == pytest.approx(ratio)
    assert all(len(runs) == 1 for runs in report["all_runs"].values())


def test_record_cli(tmp_path) -> None:
    res = _run(
        "record",
        "--policy",
        "expert",
        "--gap",
        "120",
        "--episodes",
        "1",
        "--out",
        str(tmp_path),
        "--json",
    )
    assert res.returncode == 0, res.stderr
    (video,) = json.loads(res.stdout)
    assert video["video"].endswith(".mp4") and video["outcome"] == "safe"  # the expert's
    assert (tmp_path / video["video"].split("/")[-1]).stat().st_size > 1000
    assert video["frames"] == video["steps"] * 3 + 1  # 15 Hz simulation, 5 Hz policy


def test_bad_input_is_one_line_and_exit_2(tmp_path) -> None:
    bad_zip = tmp_path / "model.zip"
    bad_zip.write_bytes(b"not a zip")
    cases = [  # the python -m wiring of both error paths; the rest: tests/test_cli_inputs.py
        ("evaluate", "--policy", "expert", "--gap", "wide"),
        ("evaluate", "--policy", str(bad_zip), "--gap", "80"),
    ]
    for args in cases:
        res = _run(*args)
        assert res.returncode == 2, (args, res.stderr)
        assert "Traceback" not in res.stderr, args
        lines = [line for line in res.stderr.splitlines() if "error" in line]
        assert len(lines) == 1, (args, res.stderr)


def test_bench_training_reports_both_paths_the_limit_and_the_speedup() -> None:
    res = _run(
        "bench", "--training", "--steps", "200", "--repeats", "1", "--scenario", "smoke", "--json"
    )
    assert res.returncode == 0, res.stderr
    r = json.loads(res.stdout)
    rates = r["env_steps_per_s"]
    assert set(rates) == {"base_highway", "base_batched", "adapt_highway", "adapt_batched"}
    assert min(rates.values()) > 0
    speedups = {k: rates[f"{k}_batched"] / rates[f"{k}_highway"] for k in ("base", "adapt")}
    assert r["speedups"] == pytest.approx(speedups)
    assert r["training_speedup"] == pytest.approx(min(speedups.values()))
    per_step_s = r["ms_per_gradient_step"]["train"] / 1e3
    assert r["limit_env_steps_per_s"] == pytest.approx(4 / per_step_s)  # train_freq 4, 1 step
    assert r["fraction_of_limit"] == pytest.approx(
        rates["adapt_batched"] / r["limit_env_steps_per_s"]
    )
    assert r["n_envs"] == 20 and set(r["env_alone_steps_per_s"]) == {"highway", "batched_n64"}


def test_bench_ensemble_derives_its_speedup_from_the_rates_it_measured(monkeypatch) -> None:
    from intersection_adapt.studies import bench, profile

    monkeypatch.setattr(bench, "ENSEMBLE_SIZES", (1, 2))
    monkeypatch.setattr(profile, "CELL_INTERVALS", 1)
    smoke = load_scenario("smoke")
    r = bench.bench_ensemble(smoke, steps=200, repeats=1)
    rates = r["env_steps_per_s"]
    assert set(rates) == {
        f"{kind}_{p}" for kind in ("base", "adapt") for p in ("single", "k1", "k2")
    }
    by_k = {
        k: min(rates[f"{kind}_k{k}"] / rates[f"{kind}_single"] for kind in ("base", "adapt"))
        for k in (1, 2)
    }
    assert r["speedup_by_k"] == pytest.approx(by_k)
    assert r["ensemble_speedup"] == pytest.approx(max(by_k.values()))
    assert r["speedup_by_k"][r["best_k"]] == r["ensemble_speedup"]
    assert set(r["ms_per_update"]) == {"train", "raw_torch", "member_k1", "member_k2"}
    # 16-1024-2 at batch 64: 2 forwards of 2.36 MFLOP, one backward of 2.62 (no input gradient)
    assert r["update_mflop"] == pytest.approx((2 * 2.359296 + 2.621440), rel=1e-6)
    assert r["flop_floor_ms"] == pytest.approx(r["update_mflop"] / r["gemm_gflops"])
    best_ms = min(r["ms_per_update"]["member_k1"], r["ms_per_update"]["member_k2"])
    assert r["fraction_of_floor"] == pytest.approx(r["flop_floor_ms"] / best_ms)
    rss = r["rss_mb_k16_full_buffers"]
    assert rss["k"] == 16 and rss["buffer_size"] == smoke.dqn.buffer_size
    # two (16, 5000, 16) float32 arrays, (16, 5000) int64 actions and two float32 columns
    want = (2 * 16 * 5000 * 16 * 4 + 16 * 5000 * 8 + 2 * 16 * 5000 * 4) / 2**20
    assert rss["replay_mib"] == pytest.approx(want) and rss["after"] >= rss["replay_mib"]
    cell = r["study_rate"]  # the scenario's ensemble over one evaluation interval
    assert cell["k"] == smoke.sim.ensemble_size
    every = smoke.train.eval_every_steps
    assert cell["env_steps_per_s"] == pytest.approx(cell["k"] * every / cell["wall_s"])
