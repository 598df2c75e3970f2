"""``smorl continuous render``: save the paper's Figure 2 (and optionally a short GIF).

Figure 2 is the top-down view of the corridor: the agent (green), its goal (red), the
obstacles (yellow) and the candidate start/goal cells (white crosses). Rendering is
headless: ``MUJOCO_GL`` is set to ``egl`` (or ``osmesa`` when only OSMesa is found)
unless already set. No MuJoCo import at module level, so ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import ctypes.util
import os
import sys
from pathlib import Path

from smorl.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="fig2.png", help="PNG to write (default: fig2.png)")
    parser.add_argument("--seed", type=int, default=0, help="reset seed (default: 0)")
    parser.add_argument(
        "--steps", type=int, default=60,
        help="random-policy steps before the snapshot, so the agent has left its cell "
        "(default: 60)",
    )  # fmt: skip
    parser.add_argument("--width", type=int, default=1120, help="image width in pixels")
    parser.add_argument("--height", type=int, default=400, help="image height in pixels")
    parser.add_argument("--n-obstacles", type=int, default=8, help="number of obstacles")
    parser.add_argument(
        "--video", default=None, help="also write an animated GIF of a random-policy rollout"
    )
    parser.add_argument("--video-steps", type=int, default=200, help="frames in the GIF")
    parser.add_argument(
        "--policy", default=None, metavar="MODULE:FUNCTION",
        help="drive the agent with FUNCTION(obs) -> action imported from MODULE instead of "
        "the default random goal-biased policy",
    )  # fmt: skip


def _pick_gl_backend() -> str | None:
    """Choose a headless OpenGL backend for MuJoCo (before mujoco is imported).

    EGL needs the GLVND dispatcher (``libEGL``) *and* a vendor library (Mesa's
    ``libEGL_mesa`` or NVIDIA's ``libEGL_nvidia``); otherwise OSMesa if present.
    """
    if "MUJOCO_GL" in os.environ:
        return os.environ["MUJOCO_GL"]
    find = ctypes.util.find_library
    egl = find("EGL") and (find("EGL_mesa") or find("EGL_nvidia"))
    for backend, ok in (("egl", egl), ("osmesa", find("OSMesa"))):
        if ok:
            os.environ["MUJOCO_GL"] = backend
            os.environ.setdefault("PYOPENGL_PLATFORM", backend)
            return backend
    return None


def _load_policy(spec: str):
    """Import ``MODULE:FUNCTION`` (a callable ``obs -> action``)."""
    import importlib

    module, _, name = spec.partition(":")
    if not module or not name:
        raise InputError("must look like MODULE:FUNCTION", "--policy", "argument")
    try:
        fn = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise InputError(f"cannot import {spec} ({exc})", "--policy", "argument") from None
    if not callable(fn):
        raise InputError(f"{spec} is not callable", "--policy", "argument")
    return fn


def run(args: argparse.Namespace) -> int:
    for name in ("steps", "video_steps"):
        if getattr(args, name) < 0:
            raise InputError("must be >= 0", f"--{name.replace('_', '-')}", "argument")
    for name in ("width", "height"):
        if not 16 <= getattr(args, name) <= 4096:
            raise InputError("must be between 16 and 4096", f"--{name}", "argument")
    if args.n_obstacles < 0:
        raise InputError("must be >= 0", "--n-obstacles", "argument")
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise InputError("must end in .png", "--out", "argument")
    if args.video is not None and Path(args.video).suffix.lower() != ".gif":
        raise InputError("must end in .gif", "--video", "argument")
    policy = _load_policy(args.policy) if args.policy else None
    _pick_gl_backend()

    import numpy as np
    from PIL import Image

    from continuous.envs.point_obstacle import PointObstacleCorridorEnv
    from smorl.io import atomic_path

    env = PointObstacleCorridorEnv(
        n_obstacles=args.n_obstacles, render_mode="rgb_array", width=args.width,
        height=args.height,
    )  # fmt: skip
    try:
        obs, _ = env.reset(seed=args.seed)
        rng = np.random.default_rng(args.seed)
        try:
            frame = env.render()
        except Exception as exc:  # no usable OpenGL context
            print(
                f"smorl continuous render: cannot render headless "
                f"(MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {exc}",
                file=sys.stderr,
            )
            return 1
        frames = [frame] if args.video else []
        for t in range(max(args.steps, args.video_steps if args.video else 0)):
            if policy is not None:
                a = np.asarray(policy(obs), dtype=np.float32).reshape(2)
            else:  # random, biased towards the goal so that the agent visibly travels
                g = env.goal - env.agent_xy
                a = 0.6 * g / max(np.linalg.norm(g), 1e-9) + rng.normal(0, 0.5, 2)
                a = np.clip(a, -1, 1).astype(np.float32)
            obs, *_ = env.step(a)
            if t + 1 == args.steps:
                frame = env.render()
            if args.video and t < args.video_steps:
                frames.append(env.render())
        with atomic_path(out) as tmp:
            Image.fromarray(frame).save(tmp, format="PNG")
        print(f"wrote {out}", file=sys.stderr)
        if args.video:
            with atomic_path(args.video) as tmp:
                imgs = [Image.fromarray(f) for f in frames]
                imgs[0].save(
                    tmp,
                    format="GIF",
                    save_all=True,
                    append_images=imgs[1:],
                    duration=int(1000 * env.dt),
                    loop=0,
                )
            print(f"wrote {args.video} ({len(frames)} frames)", file=sys.stderr)
    finally:
        env.close()
    return 0
