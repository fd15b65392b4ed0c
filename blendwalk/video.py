"""A video of the physics twin's run: MuJoCo's offscreen renderer (headless with OSMesa), the robot, the
obstacles (the target's surface in orange), the target and the planned footsteps.

A ``.gif`` is written with Pillow; an ``.mp4`` needs the optional ``imageio-ffmpeg``
(``pip install 'blendwalk[video]'``). Frames are taken at :data:`FPS` of the run's own
time; a run longer than :data:`MAX_FRAMES` frames is sped up (the speed-up is returned).
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

import sim

from .errors import UserError
from .physics import PlannedMotion

__all__ = ["render_twin_video", "FPS", "MAX_FRAMES", "SIZE"]

FPS = 12
MAX_FRAMES = 360
SIZE = (320, 240)  # width, height
_CAMERA_FROM_BEHIND_RIGHT_DEG = 55.0  # the camera looks this far left of the robot's heading
_FOOT_RGBA = {0: (0.58, 0.4, 0.74, 0.6), 1: (0.09, 0.75, 0.81, 0.6)}


def _add_marker(scene: mujoco.MjvScene, kind: int, size: list[float], pos: np.ndarray, mat: np.ndarray,
                rgba: tuple[float, ...]) -> None:
    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(scene.geoms[scene.ngeom], kind, np.asarray(size, dtype=float), np.asarray(pos, dtype=float),
                        np.asarray(mat, dtype=float).ravel(), np.asarray(rgba, dtype=np.float32))
    scene.ngeom += 1


def _frames(twin: sim.PhysicsTwin, motion: PlannedMotion, footsteps: np.ndarray) -> tuple[list[np.ndarray], float]:
    tr = twin.trace.arrays()
    t = tr["t_s"]
    speed = max(1.0, (t[-1] - t[0]) * FPS / MAX_FRAMES)
    times = np.arange(t[0], t[-1], speed / FPS)
    m = twin.model
    d = mujoco.MjData(m)
    body = twin.body
    renderer = mujoco.Renderer(m, height=SIZE[1], width=SIZE[0])
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.distance, camera.elevation = 1.1, -20.0
    target = None if motion.scene is None else np.asarray(motion.scene.target.position_in_world_m, dtype=float)
    rects = None
    if motion.robot.legged and len(footsteps):
        import planner

        rects = [planner.sole_rectangle(motion.robot, "left"), planner.sole_rectangle(motion.robot, "right")]
    frames = []
    try:
        for time_s in times:
            k = int(np.clip(np.searchsorted(t, time_s), 0, len(t) - 1))
            body.place(d, tr["q_rad"][k], tr["root_in_world"][k])
            T = tr["root_in_world"][k]
            camera.lookat[:] = [T[0, 3], T[1, 3], 0.22]
            heading = math.degrees(math.atan2(T[1, 0], T[0, 0]))
            camera.azimuth = heading + _CAMERA_FROM_BEHIND_RIGHT_DEG
            renderer.update_scene(d, camera)
            scn = renderer.scene
            scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0  # in OSMesa: 94 -> 21 ms a frame without both
            scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            if target is not None:
                _add_marker(scn, mujoco.mjtGeom.mjGEOM_SPHERE, [0.012, 0, 0], target, np.eye(3), (0.9, 0.1, 0.1, 1.0))
            if rects is not None:
                for side, x, y, yaw, _ in footsteps:
                    centre, half = rects[int(side)]
                    c, s = math.cos(yaw), math.sin(yaw)
                    pos = np.array([x + c * centre[0] - s * centre[1], y + s * centre[0] + c * centre[1], 0.001])
                    mat = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
                    _add_marker(scn, mujoco.mjtGeom.mjGEOM_BOX, [float(half[0]), float(half[1]), 0.001], pos, mat,
                                _FOOT_RGBA[int(side)])
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    return frames, speed


def render_twin_video(path: Path, twin: sim.PhysicsTwin, motion: PlannedMotion,
                      footsteps: np.ndarray | None = None) -> tuple[Path, float]:
    """Render the twin's recorded run to ``path`` (.gif or .mp4); returns the path and the speed-up (1: the run's
    own pace)."""
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise UserError(f"{path}: a video is written as .gif or .mp4, not {suffix or 'no suffix'!r}")
    writer = None
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg
        except ImportError:
            raise UserError(f"{path}: .mp4 needs imageio-ffmpeg (pip install 'blendwalk[video]'); or write a .gif"
                            ) from None
        writer = imageio_ffmpeg
    try:
        frames, speed = _frames(twin, motion, np.zeros((0, 5)) if footsteps is None else footsteps)
    except mujoco.FatalError as exc:  # no OpenGL: OSMesa missing
        raise UserError(f"cannot render the video ({exc}): install Debian's libosmesa6, or set MUJOCO_GL") from None
    path.parent.mkdir(parents=True, exist_ok=True)
    if writer is not None:
        gen = writer.write_frames(str(path), SIZE, fps=FPS, macro_block_size=8, quality=7)
        gen.send(None)
        for f in frames:
            gen.send(np.ascontiguousarray(f))
        gen.close()
    else:
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / FPS), loop=0,
                       optimize=False)
    return path, speed
