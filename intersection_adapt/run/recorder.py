"""Record episodes headlessly to mp4, with an optional overlay (the HUD).

Every simulation frame is kept (highway-env hands its intermediate frames to the object given to
``set_record_video_wrapper``); the video plays in real time at the simulation rate. Frames come
from ``render_mode="rgb_array"``, which draws without a display: do not set
``SDL_VIDEODRIVER=dummy``, which makes highway-env skip drawing (black frames). The HUD is drawn
with pygame on each rgb frame: the rule, the observation's threshold flags, the policy step, the
action being executed, the gap the ego entered and, on the last frames, the outcome.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np

from intersection_adapt.agents.policies import Policy, make_policy
from intersection_adapt.atomic import atomic_path
from intersection_adapt.config import Scenario
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.vocab import FlagMode
from intersection_adapt.world.env import GO, make_env

HUD_BACKGROUND = (20, 20, 20)  # a dark panel in the top-left corner
HUD_TEXT = (255, 255, 255)
HUD_MARGIN_PX = 4
HUD_FONT_PX = 14


@dataclass
class HudState:
    """What the overlay shows; ``record_episode`` updates it as the episode runs."""

    rule: str
    observation: str
    step: int = 0
    action: str = "-"
    gap: str = "-"
    outcome: str = "-"

    @classmethod
    def of(cls, scenario: Scenario, note: str = "") -> HudState:
        """The overlay of ``scenario``: its rule (with ``note`` after it) and its observation's
        threshold flags."""
        mode, gaps = scenario.observation.flags, "/".join(f"{g:g}" for g in scenario.flag_gaps_px)
        flags = {FlagMode.NONE: "no flags", FlagMode.GAPS: "gap sizes, no flags"}.get(
            mode, f"{mode} flags {gaps} px"
        )
        return cls(f"gap >= {scenario.rule.gap_px:g} px" + (f", {note}" if note else ""), flags)

    def lines(self) -> list[str]:
        return [
            f"rule: {self.rule}   obs: {self.observation}",
            f"step {self.step}   action: {self.action}",
            f"gap at entry: {self.gap}   outcome: {self.outcome}",
        ]


def draw_hud(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    """``frame`` (H, W, 3 uint8) with ``lines`` of text on a dark panel, top left."""
    import pygame

    if not pygame.font.get_init():
        pygame.font.init()
    font = pygame.font.Font(None, HUD_FONT_PX + 4)
    surface = pygame.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1)))
    texts = [font.render(line, True, HUD_TEXT) for line in lines]
    width = max(t.get_width() for t in texts) + 2 * HUD_MARGIN_PX
    height = sum(t.get_height() for t in texts) + 2 * HUD_MARGIN_PX
    surface.fill(HUD_BACKGROUND, pygame.Rect(0, 0, width, height))
    y = HUD_MARGIN_PX
    for t in texts:
        surface.blit(t, (HUD_MARGIN_PX, y))
        y += t.get_height()
    return pygame.surfarray.array3d(surface).swapaxes(0, 1).copy()


class FrameRecorder:
    """Collects every frame highway-env renders during a step (its video-wrapper protocol)."""

    def __init__(self, env: gym.Env, hud: HudState | None = None):
        self.env = env
        self.hud = hud
        self.frames: list[np.ndarray] = []
        self.frames_per_sec = 0
        self.entry: int | None = None  # the first frame with the ego in the ado lane

    def _capture_frame(self) -> None:
        frame = self.env.render()
        if frame is None:
            return
        if self.hud is not None:
            gap = self.env.unwrapped.gap_px
            self.hud.gap = "-" if gap is None else f"{gap:.0f} px"
            frame = draw_hud(frame, self.hud.lines())
        if self.entry is None and self.env.unwrapped.in_crossing:
            self.entry = len(self.frames)
        self.frames.append(frame)


def record_episode(
    env: gym.Env,
    policy: Policy,
    seed: int,
    path: Path,
    fps: int,
    hud: HudState | None = None,
    still: Path | None = None,
) -> dict[str, object]:
    """Run one episode, write it to ``path`` (mp4), and return its outcome; with ``still``,
    also write the frame at which the ego enters the ado lane (the last frame if it never does)
    to that PNG."""
    recorder = FrameRecorder(env, hud)
    env.unwrapped.set_record_video_wrapper(recorder)
    obs, info = env.reset(seed=seed)
    recorder._capture_frame()
    done, steps, total = False, 0, 0.0
    while not done:
        action = policy(obs, env)
        if hud is not None:
            hud.step, hud.action = steps + 1, "go" if action == GO else "stop"
        obs, _, terminated, truncated, info = env.step(action)
        total += info["reward_unscaled"]
        steps += 1
        done = terminated or truncated
        if done and hud is not None:
            hud.outcome = info["outcome"]
        recorder._capture_frame()
    with (
        atomic_path(path) as tmp,
        imageio.get_writer(
            tmp, fps=fps, codec="libx264", macro_block_size=8, ffmpeg_log_level="error"
        ) as writer,
    ):
        for frame in recorder.frames:
            writer.append_data(frame)
    if still is not None:
        frame = recorder.frames[-1 if recorder.entry is None else recorder.entry]
        with atomic_path(still) as tmp:
            imageio.imwrite(tmp, frame, format="png")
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
    scenario: Scenario,
    policy_spec: str,
    expert_gap_px: float,
    episodes: int,
    seed: int,
    out: Path,
    hud: bool = True,
    still: Path | None = None,
) -> list[dict[str, object]]:
    """Record ``episodes`` evaluation episodes (block ``seed``) of a policy into ``out``; with
    ``still``, the first episode's frame at the ego's entry also goes to that PNG."""
    env = make_env(scenario, render_mode="rgb_array")
    policy = make_policy(policy_spec, env, expert_gap_px, seed=seed)
    label = "expert" if policy_spec == "expert" else Path(policy_spec).stem
    fps = scenario.scene.simulation_hz
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for i, s in enumerate(eval_seeds(scenario.evaluation.seed_offset, seed, episodes)):
        path = out / f"{label}-gap{scenario.rule.gap_px:g}-seed{seed}-ep{i}.mp4"
        state = HudState.of(scenario) if hud else None
        picture = still if i == 0 else None
        results.append(record_episode(env, policy, s, path, fps, state, picture))
    env.close()
    return results
