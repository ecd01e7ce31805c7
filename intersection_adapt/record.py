"""Record episodes headlessly to mp4: ``python -m intersection_adapt.record``.

    python -m intersection_adapt.record --policy expert|CHECKPOINT.zip --gap G \
        --episodes N --out videos/ [--expert-gap G] [--seed S] [--scenario gap80]

Every simulation frame is kept (highway-env hands its intermediate frames to the object given to
``set_record_video_wrapper``); the video plays in real time at the simulation rate. Frames come
from ``render_mode="rgb_array"``, which draws without a display: do not set
``SDL_VIDEODRIVER=dummy``, which makes highway-env skip drawing (black frames).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np

from intersection_adapt.cli import Parser, run_cli, writable_dir
from intersection_adapt.config import Scenario, check_gap, load_scenario
from intersection_adapt.env import make_env
from intersection_adapt.policies import Policy, add_policy_arguments, make_policy
from intersection_adapt.seeds import eval_seeds


class FrameRecorder:
    """Collects every frame highway-env renders during a step (its video-wrapper protocol)."""

    def __init__(self, env: gym.Env):
        self.env = env
        self.frames: list[np.ndarray] = []
        self.frames_per_sec = 0

    def _capture_frame(self) -> None:
        frame = self.env.render()
        if frame is not None:
            self.frames.append(frame)


def record_episode(
    env: gym.Env, policy: Policy, seed: int, path: Path, fps: int
) -> dict[str, object]:
    """Run one episode, write it to ``path`` (mp4), and return its outcome."""
    recorder = FrameRecorder(env)
    env.unwrapped.set_record_video_wrapper(recorder)
    obs, info = env.reset(seed=seed)
    recorder._capture_frame()
    done, steps, total = False, 0, 0.0
    while not done:
        obs, _, terminated, truncated, info = env.step(policy(obs, env))
        recorder._capture_frame()
        total += info["reward_unscaled"]
        steps += 1
        done = terminated or truncated
    tmp = path.with_name(f".{path.stem}.tmp.mp4")
    with imageio.get_writer(
        tmp, fps=fps, codec="libx264", macro_block_size=8, ffmpeg_log_level="error"
    ) as writer:
        for frame in recorder.frames:
            writer.append_data(frame)
    os.replace(tmp, path)
    return {
        "video": str(path),
        "seed": seed,
        "outcome": info["outcome"],
        "gap_px": info["gap_px"],
        "steps": steps,
        "frames": len(recorder.frames),
        "return": total,
    }


def record(
    scenario: Scenario, policy_spec: str, expert_gap_px: float, episodes: int, seed: int, out: Path
) -> list[dict[str, object]]:
    """Record ``episodes`` evaluation episodes of a policy into ``out``."""
    env = make_env(scenario, render_mode="rgb_array")
    policy = make_policy(policy_spec, env, expert_gap_px, seed=seed)
    label = "expert" if policy_spec == "expert" else Path(policy_spec).stem
    fps = scenario.scene.simulation_hz
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for i, s in enumerate(eval_seeds(scenario.evaluation.seed_offset, seed, episodes)):
        path = out / f"{label}-gap{scenario.rule.gap_px:g}-seed{seed}-ep{i}.mp4"
        results.append(record_episode(env, policy, s, path, fps))
    env.close()
    return results


def main(argv: list[str] | None = None) -> int:
    p = Parser(
        prog="python -m intersection_adapt.record",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_policy_arguments(p, episodes=1)
    p.add_argument("--out", type=Path, default=Path("videos"), help="folder (default videos/)")
    p.add_argument("--json", action="store_true", help="print the outcomes as JSON")
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario).with_gap(args.gap)
    expert_gap = check_gap(scenario, args.expert_gap or args.gap, "expert's gap")
    if args.policy not in ("expert", "random"):
        from intersection_adapt.checkpoints import check_checkpoint_file

        check_checkpoint_file(Path(args.policy))
    writable_dir(args.out, "--out")
    results = record(scenario, args.policy, expert_gap, args.episodes, args.seed, args.out)
    if args.json:
        print(json.dumps(results))
    else:
        for r in results:
            gap = "none" if r["gap_px"] is None else f"{r['gap_px']:.0f} px"
            print(f"{r['video']}: {r['outcome']}, gap {gap}, {r['frames']} frames")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
