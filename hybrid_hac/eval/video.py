"""Render a recorded robot to a video with ``mujoco.Renderer`` (offscreen GL).

MuJoCo picks its GL backend when it is first imported, from ``MUJOCO_GL``; a process
that has already imported it without ``egl``/``osmesa`` cannot render headless. So
:func:`render_video` runs this module as a subprocess (``python -m
hybrid_hac.eval.video SERIES.npz OUT``) with ``MUJOCO_GL=egl`` and then ``osmesa``.
It writes an MP4 when ``imageio`` with its ffmpeg plugin is installed, else an
animated GIF (Pillow); it returns ``None`` with the reason when neither GL backend
works (:func:`probe_gl` finds that out in seconds, once).
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

__all__ = ["probe_gl", "render_video"]

log = logging.getLogger(__name__)


_GL_BACKENDS = ("egl", "osmesa")
_PROBE = (
    "import mujoco\n"
    "m = mujoco.MjModel.from_xml_string('<mujoco><worldbody/></mujoco>')\n"
    "mujoco.Renderer(m, 8, 8).close()\n"
)
_probed: tuple[str | None, str] | None = None


def _gl_env(gl: str) -> dict:
    return {**os.environ, "MUJOCO_GL": gl, "PYOPENGL_PLATFORM": gl}


def probe_gl(timeout: float = 20.0) -> tuple[str | None, str]:
    """``(backend or None, message)``: the first offscreen GL backend (``egl``, then
    ``osmesa``) that can open an 8 x 8 MuJoCo renderer in a subprocess within
    ``timeout`` seconds each. Asked once per process (a missing GL does not appear)."""
    global _probed
    if _probed is not None:
        return _probed
    reasons = []
    for gl in _GL_BACKENDS:
        try:
            res = subprocess.run(
                [sys.executable, "-c", _PROBE],
                env=_gl_env(gl),
                capture_output=True,
                text=True,
                timeout=timeout,
                check=False,
            )
        except subprocess.TimeoutExpired:
            reasons.append(f"{gl}: no context within {timeout:g} s")
            continue
        if res.returncode == 0:
            _probed = (gl, f"MUJOCO_GL={gl}")
            return _probed
        tail = (res.stderr or res.stdout).strip().splitlines()
        reasons.append(f"{gl}: {tail[-1] if tail else 'failed'}")
    _probed = (None, "no offscreen OpenGL context (" + "; ".join(reasons) + ")")
    return _probed


def render_video(
    series: str | Path, out_stem: str | Path, robot: int = 0, timeout: float = 120.0
) -> tuple[Path | None, str]:
    """Render robot ``robot`` of a ``series_<controller>.npz`` (see the runner).

    The GL backend is found once (:func:`probe_gl`, seconds); without one nothing is
    rendered and the message says why.

    Args:
        series: the npz written by :func:`~hybrid_hac.eval.runner.run_scenario`.
        out_stem: output path without suffix (``.mp4`` or ``.gif`` is added).
        robot: robot index among the saved ones.
        timeout: [s] for the rendering subprocess.

    Returns:
        ``(path or None, message)``.
    """
    gl, why = probe_gl()
    if gl is None:
        return None, f"not rendered: {why}"
    cmd = [sys.executable, "-m", "hybrid_hac.eval.video", str(series), str(out_stem), str(robot)]
    try:
        res = subprocess.run(
            cmd, env=_gl_env(gl), capture_output=True, text=True, timeout=timeout, check=False
        )
    except subprocess.TimeoutExpired:
        return None, f"not rendered: {gl} took longer than {timeout:g} s"
    if res.returncode == 0 and res.stdout.strip():
        return Path(res.stdout.strip().splitlines()[-1]), f"rendered with MUJOCO_GL={gl}"
    tail = (res.stderr or res.stdout).strip().splitlines()
    return None, f"not rendered ({gl}: {tail[-1] if tail else 'failed'})"


def _render(series: Path, out_stem: Path, robot: int, fps: int = 15) -> Path:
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
    renderer = mujoco.Renderer(model, 360, 480)  # height, width [px]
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
        # No shadows or reflections: software GL (EGL on a CPU) renders a frame in
        # 0.025 s instead of 0.14 s without them.
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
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
