"""``python -m terl_ray.play RUN [--episodes N] [--best] [--video FILE] [--seed S]``.

Evaluates a run's trained policy (``policy.pt``, or ``policy_best.pt`` with ``--best``)
noise-free on the run's environment and prints each episode's return and the mean; with
``--video FILE`` it also writes episode 1 as an MP4 (through imageio's ffmpeg plugin,
``imageio-ffmpeg``, installed with terl_ray; without it a GIF is written instead) or a GIF, rendered
headless:

- MuJoCo tasks render through EGL (GPU or Mesa) and else OSMesa (software):
  ``MUJOCO_GL`` is set to the first that works here, unless it is set already;
- pygame tasks (Pendulum, Box2D) render with SDL's dummy video driver when there is no
  display.

The environment is made as the run's test environments are
(:func:`terl_ray.core.envs.make_env`: seeded once with ``--seed``, later resets continue its
generator), and actions are the policy's own (no noise), as in the run's tests: with the
seed of individual ``b``'s test environment (a population method's tests all run on
individual 0's), the episodes are the ones its tests played.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

#: Exit status when rendering is unavailable (one line says what to install).
NO_RENDER = 3

_GL_PROBE = "import mujoco; c = mujoco.GLContext(16, 16); c.make_current(); c.free()"

#: What to install per MuJoCo GL backend (Debian/Ubuntu package names).
GL_PACKAGES = {"egl": "libegl1", "osmesa": "libosmesa6"}


class RenderUnavailable(RuntimeError):
    """Rendering cannot work here; the message says what to install."""


def is_mujoco(env_id: str) -> bool:
    """Whether a gymnasium id is a MuJoCo task (its entry point is under gymnasium's mujoco)."""
    import gymnasium as gym

    try:
        entry = str(gym.spec(env_id).entry_point)
    except Exception:  # noqa: BLE001 - unknown id: make_env reports it
        return False
    return "mujoco" in entry.lower()


def headless_gl(env_id: str) -> str | None:
    """Set up headless rendering for ``env_id`` before its environment is made.

    ``MUJOCO_GL`` picks the backend (gymnasium reads it when the env first renders); a
    backend that cannot work may take the process down with it, so each candidate (the
    one set already, else EGL, then OSMesa) is tried in a subprocess first. Returns the
    MuJoCo backend chosen (None for other tasks).

    Raises:
        RenderUnavailable: no backend works (the message names the packages to install).
    """
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")  # pygame's mixer: no sound card, no noise
    if not is_mujoco(env_id):
        if not os.environ.get("DISPLAY"):
            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        return None
    candidates = [os.environ["MUJOCO_GL"]] if os.environ.get("MUJOCO_GL") else ["egl", "osmesa"]
    for gl in candidates:
        env = {**os.environ, "MUJOCO_GL": gl, "PYOPENGL_PLATFORM": gl}
        r = subprocess.run([sys.executable, "-c", _GL_PROBE], env=env, capture_output=True, timeout=120)
        if r.returncode == 0:
            os.environ["MUJOCO_GL"] = gl
            os.environ["PYOPENGL_PLATFORM"] = gl
            return gl
    if os.environ.get("MUJOCO_GL"):
        raise RenderUnavailable(f"cannot render {env_id} headless: MUJOCO_GL={candidates[0]} does not work here; "
                                "unset it (then EGL and OSMesa are tried), or run without --video")
    raise RenderUnavailable(f"cannot render {env_id} headless: neither EGL nor OSMesa works here; install one "
                            f"(apt install {GL_PACKAGES['egl']}, or apt install {GL_PACKAGES['osmesa']}), "
                            "or run without --video")


def run_episodes(policy: Any, env: Any, episodes: int, frames: list | None = None) -> list[float]:
    """Noise-free returns of ``episodes`` episodes of ``policy`` on ``env`` (resets
    without a seed: the env's generator carries on, as the run's test env does). With
    ``frames``, episode 1's rendered frames are appended to it."""
    out = []
    for k in range(episodes):
        obs, _ = env.reset()
        total, done = 0.0, False
        record = frames is not None and k == 0
        if record:
            frames.append(env.render())
        while not done:
            obs, r, terminated, truncated, _ = env.step(policy(obs))
            total += float(r)
            done = terminated or truncated
            if record:
                frames.append(env.render())
        out.append(total)
    return out


def write_video(path: Path, frames: list, fps: float) -> Path:
    """Write ``frames`` to ``path``: MP4 through imageio's ffmpeg plugin, else (or for a
    ``.gif`` path) a GIF. Returns the file written (``.gif`` beside ``path`` when MP4 was
    asked for and ffmpeg is missing)."""
    import imageio.v2 as imageio

    if path.suffix.lower() != ".gif":
        try:
            import imageio_ffmpeg  # noqa: F401 - the plugin imageio needs for MP4

            imageio.mimsave(path, frames, fps=fps, macro_block_size=1)
            return path
        except ImportError:
            gif = path.with_suffix(".gif")
            print(f"note: no ffmpeg for {path.suffix} (pip install imageio-ffmpeg); writing {gif} instead",
                  file=sys.stderr)
            path = gif
    # GIF frame delays are whole centiseconds and viewers slow down below ~2 cs: keep at
    # most 30 frames per second of episode, so it plays at the episode's real speed.
    step = max(1, math.ceil(fps / 30))
    imageio.mimsave(path, frames[::step], duration=1000.0 * step / fps, loop=0)
    return path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m terl_ray.play",
                                description="Evaluate (and film) a run's trained policy, noise-free.")
    p.add_argument("run", help="run folder (or a policy .pt file)")
    p.add_argument("--episodes", type=int, default=5, help="episodes to evaluate (default 5)")
    p.add_argument("--best", action="store_true", help="the best-tested policy (policy_best.pt), not the final one")
    p.add_argument("--video", metavar="FILE", help="write episode 1 as a video: FILE.mp4 (ffmpeg) or FILE.gif")
    p.add_argument("--seed", type=int, default=0, help="seeds the environment once, as the run's test envs are (default 0)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.episodes < 1:
        print(f"error: --episodes {args.episodes} is invalid: evaluate at least 1 episode", file=sys.stderr)
        return 2
    from terl_ray.core.config import ConfigError
    from terl_ray.core.envs import make_env
    from terl_ray.algorithms.policies import load_policy

    try:
        policy = load_policy(args.run, "best" if args.best else "final")
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    video = Path(args.video) if args.video else None
    frames: list | None = None
    try:
        if video is not None:
            headless_gl(policy.env_id)
        env = make_env(policy.env_id, args.seed, render_mode="rgb_array" if video is not None else None)
    except RenderUnavailable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return NO_RENDER
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        if video is not None:
            frames = []
            try:
                env.render()  # before any episode: fail here, in one line, if rendering cannot work
            except Exception as exc:  # noqa: BLE001 - GL / SDL errors have many types
                first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
                hint = ("apt install libegl1 (EGL) or libosmesa6 (OSMesa)" if is_mujoco(policy.env_id)
                        else "pip install pygame, and set SDL_VIDEODRIVER=dummy without a display")
                print(f"error: cannot render {policy.env_id} here ({first}): {hint}, or run without --video",
                      file=sys.stderr)
                return NO_RENDER
        returns = run_episodes(policy, env, args.episodes, frames)
    finally:
        env.close()
    for k, r in enumerate(returns, 1):
        print(f"episode {k}: return {r:.2f}")
    which = policy.info.get("which", "final")
    print(f"mean return {np.mean(returns):.2f} ± {np.std(returns):.2f} over {len(returns)} episodes "
          f"({which} policy of {args.run}, t={policy.info.get('t')}, {policy.env_id}, seed {args.seed})")
    if video is not None and frames:
        fps = float((getattr(env, "metadata", None) or {}).get("render_fps") or 30)
        written = write_video(video, frames, fps)
        print(f"video of episode 1: {written} ({len(frames) / fps:.1f} s of episode)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
