"""Headless rendering of the corridor and ``smorl continuous render`` (Figure 2).

Rendering runs in a subprocess so that the OpenGL backend (``MUJOCO_GL``) can be chosen
before MuJoCo is imported; the tests skip when neither EGL nor OSMesa works here.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]

_PROBE = """
import warnings
import gymnasium as gym
from gymnasium.utils.env_checker import check_env
import continuous
from continuous.envs.point_obstacle import PointObstacleCorridorEnv
env = PointObstacleCorridorEnv(render_mode="rgb_array", width=280, height=100)
env.reset(seed=0)
img = env.render()
print("SHAPE", img.shape, img.dtype)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    check_env(gym.make(continuous.ENV_ID, render_mode="rgb_array", width=64, height=32).unwrapped)
print("OTHER WARNINGS", sum("must be a float" not in str(w.message) for w in caught))
"""


def _run(args: list[str], backend: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(cwd), env.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=120
    )


@pytest.fixture(scope="module")
def gl_backend(tmp_path_factory) -> str:
    """The first headless backend that renders an env frame, else skip."""
    cwd = tmp_path_factory.mktemp("gl")
    errors = []
    for backend in ("egl", "osmesa"):
        res = _run(["-c", _PROBE], backend, cwd)
        if res.returncode == 0 and "SHAPE (100, 280, 3) uint8" in res.stdout:
            # check_env's render check passed too: only the vector-reward warning is left.
            assert "OTHER WARNINGS 0" in res.stdout, res.stdout
            return backend
        errors.append(f"{backend}: {(res.stderr or res.stdout).strip().splitlines()[-1:]}")
    pytest.skip("no headless OpenGL backend works here (" + "; ".join(errors) + ")")


def _colour_fractions(img: np.ndarray) -> dict[str, float]:
    r, g, b = (img[..., k].astype(int) for k in range(3))
    masks = {
        "yellow": (r > 200) & (g > 150) & (b < 90),  # obstacles
        "green": (g > r + 30) & (g > b + 30),  # agent
        "red": (r > 200) & (g < 60) & (b < 60),  # goal sphere
        "goal_area": (r > 150) & (r <= 200) & (g > 40) & (g < 100) & (b < 100),  # its disc
        "white": (r > 225) & (g > 225) & (b > 225),  # candidate-cell crosses
    }
    return {k: float(m.mean()) for k, m in masks.items()}


def test_render_cli_writes_figure_2(gl_backend, tmp_path):
    out = tmp_path / "fig2.png"
    res = _run(
        ["-m", "smorl.cli", "continuous", "render", "--out", str(out), "--steps", "20",
         "--width", "560", "--height", "200"],
        gl_backend,
        tmp_path,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    from PIL import Image

    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape == (200, 560, 3)
    frac = _colour_fractions(img)
    # The camera frames the 14 m × 5 m maze (+3 %): 200 px / 5.15 m = 38.8 px/m, so
    # 1508 px/m² of a 112 000 px image. Obstacles: 8 · π · 0.25² = 1.57 m² → 2.1 %;
    # agent site (r 0.2): π · 0.2² = 0.126 m² → 0.17 %; goal sphere (r 0.2): 0.17 %;
    # crosses: 12 arms of 0.36 m × 0.05 m ≈ 0.2 m² → 0.27 % (less after anti-aliasing);
    # the translucent goal disc (r 0.45) around the sphere: π (0.45² − 0.2²) → 0.77 %.
    assert 0.015 < frac["yellow"] < 0.025, frac
    assert 0.0010 < frac["green"] < 0.0025, frac
    assert 0.0008 < frac["red"] < 0.0025, frac
    assert 0.0008 < frac["white"] < 0.0035, frac
    assert 0.003 < frac["goal_area"] < 0.009, frac


def test_render_cli_video_and_given_policy(gl_backend, tmp_path):
    (tmp_path / "my_policy.py").write_text(
        "import numpy as np\n\ndef right(obs):\n    return np.array([1.0, 0.0])\n"
    )
    out, gif = tmp_path / "fig.png", tmp_path / "roll.gif"
    res = _run(
        ["-m", "smorl.cli", "continuous", "render", "--out", str(out), "--steps", "3",
         "--width", "160", "--height", "64", "--video", str(gif), "--video-steps", "6",
         "--policy", "my_policy:right"],
        gl_backend,
        tmp_path,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 7  # the reset frame + 6 steps
        assert im.size == (160, 64)
    assert Image.open(out).size == (160, 64)


@pytest.mark.parametrize(
    ("extra", "line"),
    [
        (["--out", "f.jpg"], "smorl: error: argument: --out: must end in .png"),
        (["--width", "5"], "smorl: error: argument: --width: must be between 16 and 4096"),
        (["--policy", "nope"], "smorl: error: argument: --policy: must look like MODULE:FUNCTION"),
        (["--n-obstacles", "-1"], "smorl: error: argument: --n-obstacles: must be >= 0"),
    ],
)
def test_render_cli_rejects_bad_input_with_exit_2(tmp_path, extra, line):
    res = _run(["-m", "smorl.cli", "continuous", "render", *extra], "egl", tmp_path)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [line]
    assert not list(tmp_path.iterdir())  # nothing written
