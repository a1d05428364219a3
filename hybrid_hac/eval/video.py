"""Render a recorded robot to a video with ``mujoco.Renderer`` (offscreen GL).

MuJoCo picks its GL backend when it is first imported, from ``MUJOCO_GL``; a process
that has already imported it without ``egl``/``osmesa`` cannot render headless. So
:func:`render_video` runs this module as a subprocess (``python -m
hybrid_hac.eval.video SERIES.npz OUT``) with ``MUJOCO_GL=egl`` and then ``osmesa``.
It writes an MP4 when ``imageio`` with its ffmpeg plugin is installed, else an
animated GIF (Pillow); it returns ``None`` with the reason logged when neither GL
backend works.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

__all__ = ["render_video"]

log = logging.getLogger(__name__)


def render_video(
    series: str | Path, out_stem: str | Path, robot: int = 0, timeout: float = 120.0
) -> tuple[Path | None, str]:
    """Render robot ``robot`` of a ``series_<controller>.npz`` (see the runner).

    Args:
        series: the npz written by :func:`~hybrid_hac.eval.runner.run_scenario`.
        out_stem: output path without suffix (``.mp4`` or ``.gif`` is added).
        robot: robot index among the saved ones.
        timeout: [s] for the rendering subprocess.

    Returns:
        ``(path or None, message)``.
    """
    reasons = []
    for gl in ("egl", "osmesa"):
        env = {**os.environ, "MUJOCO_GL": gl, "PYOPENGL_PLATFORM": gl}
        try:
            res = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "hybrid_hac.eval.video",
                    str(series),
                    str(out_stem),
                    str(robot),
                ],
                env=env,
                capture_output=True,
                text=True,
                timeout=timeout,
                check=False,
            )
        except subprocess.TimeoutExpired:
            reasons.append(f"{gl}: timed out")
            continue
        if res.returncode == 0 and res.stdout.strip():
            return Path(res.stdout.strip().splitlines()[-1]), f"rendered with MUJOCO_GL={gl}"
        tail = (res.stderr or res.stdout).strip().splitlines()
        reasons.append(f"{gl}: {tail[-1] if tail else 'failed'}")
    return None, "cannot render (" + "; ".join(reasons) + ")"


def _render(series: Path, out_stem: Path, robot: int, fps: int = 25) -> Path:
    import mujoco

    from hybrid_hac.robot import load_robot

    data = np.load(series)
    pos = data["trunk_pos_saved"][:, robot]
    quat = data["quat_wxyz"][:, robot]
    joints = data["joint_pos_saved"][:, robot]
    valid = data["valid"][:, robot]
    t = data["time"]
    r = load_robot("go1")
    model = r.mujoco_spec(floor="plane").compile()
    d = mujoco.MjData(model)
    lay = r.mujoco_layout
    renderer = mujoco.Renderer(model, 360, 480)
    cam = mujoco.MjvCamera()
    cam.distance, cam.elevation, cam.azimuth = 1.6, -20.0, 135.0
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.02
    every = max(1, round(1.0 / (fps * dt)))
    frames = []
    for k in range(0, len(t), every):
        if not valid[k]:
            break
        d.qpos[0:3] = pos[k]
        d.qpos[3:7] = quat[k]
        d.qpos[lay.qpos_joints] = joints[k]
        mujoco.mj_forward(model, d)
        cam.lookat[:] = pos[k]
        renderer.update_scene(d, camera=cam)
        frames.append(renderer.render().copy())
    renderer.close()
    try:
        import imageio.v2 as imageio

        path = out_stem.with_suffix(".mp4")
        imageio.mimwrite(path, frames, fps=fps)
        return path
    except Exception:  # no imageio or no ffmpeg plugin: an animated GIF instead
        from PIL import Image

        path = out_stem.with_suffix(".gif")
        imgs = [Image.fromarray(f) for f in frames]
        imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)
        return path


if __name__ == "__main__":
    p = _render(Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else 0)
    sys.stdout.write(f"{p}\n")
