"""Base training: short runs learn, and the train command writes its artifacts."""

import json
import subprocess
import sys

from intersection_adapt.agents.policies import make_policy
from intersection_adapt.config import load_scenario
from intersection_adapt.run.evaluate import evaluate, greedy
from intersection_adapt.run.train import run_dqn
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.world.env import make_env

SMOKE = load_scenario("smoke")


def test_short_expert_regime_dqn_beats_random() -> None:
    import dataclasses

    scenario = dataclasses.replace(SMOKE, train=dataclasses.replace(SMOKE.train, regime="expert"))
    model, points, _ = run_dqn(scenario, seed=0, steps=8000, progress=False)
    seeds = eval_seeds(SMOKE.evaluation.seed_offset, 5, 40)
    env = make_env(SMOKE)
    learned = evaluate(greedy(model), env, seeds).accuracy
    random = evaluate(make_policy("random", env, 80.0, seed=0), env, seeds).accuracy
    assert learned > random + 0.2
    assert points[0].steps == 0 and points[-1].steps == 8000


def test_train_cli_writes_a_checkpoint_and_its_record(tmp_path) -> None:
    out = tmp_path / "bc"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "intersection_adapt.train",
            "--base",
            "bc",
            "--gap",
            "80",
            "--scenario",
            "smoke",
            "--out",
            str(out),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    for name in ("model.zip", "curve.csv", "curve.png", "summary.json", "scenario.json"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["base"] == "bc" and summary["final_evaluation"]["episodes"] == 20
    assert "stable-baselines3" in summary["versions"]
    assert summary["command"] == (
        f"python -m intersection_adapt.train --base bc --gap 80 --scenario smoke --out {out} "
        "--no-progress"
    )
    assert len(summary["commit"]) == 40 and isinstance(summary["dirty"], bool)


def test_keep_best_restores_the_best_curve_points_networks() -> None:
    """A single run with ``keep_best``: the returned model scores, on the curve's episodes,
    the point it reports (the latest of the highest accuracy: 0.7 at 200 and 400 steps here),
    which is not the last one; without it the model is the last point's."""
    import dataclasses

    from intersection_adapt.run.evaluate import evaluate_batched, greedy_batch
    from intersection_adapt.run.train import curve_seeds

    train = dataclasses.replace(SMOKE.train, keep_best=True, eval_every_steps=200)
    scenario = dataclasses.replace(SMOKE, train=train)
    model, points, selected = run_dqn(scenario, seed=0, steps=800, progress=False)
    best = max(p.accuracy for p in points)
    assert selected == [p.steps for p in points if p.accuracy == best][-1]
    chosen = next(p for p in points if p.steps == selected)
    got = evaluate_batched(greedy_batch(model), scenario, curve_seeds(scenario))
    assert (got.accuracy, got.mean_return) == (chosen.accuracy, chosen.mean_return)
    assert selected == 400 and model.num_timesteps == 800
    _, _, last = run_dqn(SMOKE, seed=0, steps=1000, progress=False)
    assert last == 1000
