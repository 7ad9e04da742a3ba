"""Drawing of an n-RRR for the envs' ``render``: a PIL ``ImageDraw`` picture, fast (~1 ms).

The mechanism is drawn from a geometry and a pose: base joints O_n, platform joints C_n,
and the elbows B_n from the rigid-link inverse kinematics of that geometry (the compliant
settle moves B_n by micrometres, invisible at this scale). Errors are magnified by ``gain``:
the position error as a red arrow from the target, ``gain × (x, y) error`` long; the
orientation error as a purple arrow tangent to the platform at the tip of its X' axis,
``gain × r × phi error`` long, r the robot's mean platform radius (the reward's mm scale; 112 mm
for the paper's robot). The view is a square of half width 1.1 × the farthest base joint from the
centre (rounded to 10 mm: 440 mm for the paper's robot, whose elbows reach ~401 mm).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from PIL import Image, ImageDraw

from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import chain_state

VIEW_MARGIN = 1.1  # half the drawn square over the farthest base joint's distance from the centre [-]
VIEW_ROUNDING_MM = 10.0  # the view's half width is rounded to this [mm]
ARROW_HEAD_PX = 7.0  # length of an arrow head [px]

_BACKGROUND = (255, 255, 255)
_WORKSPACE = (200, 200, 200)
_BASE = (40, 40, 40)
_DRIVING = (31, 119, 180)
_FOLLOWER = (255, 127, 14)
_PLATFORM_FILL = (220, 220, 235)
_PLATFORM_EDGE = (90, 90, 120)
_TARGET = (44, 160, 44)
_ERROR_XY = (214, 39, 40)
_ERROR_PHI = (148, 103, 189)
_TEXT = (0, 0, 0)


def view_half_width_mm(geometry: Geometry) -> float:
    """Half the drawn square [mm]: 1.1 × the farthest base joint's distance, rounded to 10 mm."""
    reach = VIEW_MARGIN * float(np.max(np.hypot(geometry.base[:, 0], geometry.base[:, 1])))
    return max(VIEW_ROUNDING_MM, VIEW_ROUNDING_MM * round(reach / VIEW_ROUNDING_MM))


def _to_px(xy: npt.ArrayLike, size: int, view_mm: float) -> list[tuple[float, float]]:
    """World [mm] (y up) to image pixels (y down), the view ``view_mm`` half width [mm]."""
    a = np.atleast_2d(np.asarray(xy, dtype=np.float64))
    s = size / (2.0 * view_mm)
    return [(float((p[0] + view_mm) * s), float((view_mm - p[1]) * s)) for p in a]


def _arrow(
    draw: ImageDraw.ImageDraw,
    start: tuple[float, float],
    end: tuple[float, float],
    color: tuple[int, int, int],
    width: int = 2,
) -> None:
    draw.line([start, end], fill=color, width=width)
    dx, dy = end[0] - start[0], end[1] - start[1]
    length = math.hypot(dx, dy)
    if length < 1.0:
        return
    ux, uy = dx / length, dy / length
    h = min(ARROW_HEAD_PX, 0.5 * length)
    left = (end[0] - h * (ux - 0.5 * uy), end[1] - h * (uy + 0.5 * ux))
    right = (end[0] - h * (ux + 0.5 * uy), end[1] - h * (uy - 0.5 * ux))
    draw.polygon([end, left, right], fill=color)


def draw_robot(
    geometry: Geometry,
    pose: npt.ArrayLike,
    target: npt.ArrayLike,
    *,
    size: int = 400,
    gain: float = 1000.0,
    workspace_half_width_mm: float = 60.0,
    caption: str = "",
) -> npt.NDArray[np.uint8]:
    """The mechanism at ``pose`` with the magnified error to ``target``, shape (size, size, 3) uint8.

    pose, target: (3,) [mm, mm, rad]. gain: error magnification [-].
    """
    pose = np.asarray(pose, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    view = view_half_width_mm(geometry)
    arc = geometry.orientation_arc_mm_per_rad
    img = Image.new("RGB", (size, size), _BACKGROUND)
    draw = ImageDraw.Draw(img)
    lw = max(1, size // 130)
    hw = workspace_half_width_mm
    draw.rectangle(_to_px([[-hw, hw]], size, view) + _to_px([[hw, -hw]], size, view), outline=_WORKSPACE, width=1)

    state = chain_state(geometry, pose[None, :])
    o = geometry.base
    b = o + geometry.L1[:, None] * np.stack([np.cos(state.alpha[0]), np.sin(state.alpha[0])], axis=1)
    c = geometry.platform_joints(pose[None, :])[0]
    o_px, b_px, c_px = _to_px(o, size, view), _to_px(b, size, view), _to_px(c, size, view)
    draw.polygon(c_px, fill=_PLATFORM_FILL, outline=_PLATFORM_EDGE)
    r = 1.5 * lw + 1
    for n in range(len(o_px)):
        draw.line([o_px[n], b_px[n]], fill=_DRIVING, width=2 * lw)
        draw.line([b_px[n], c_px[n]], fill=_FOLLOWER, width=lw)
        ox, oy = o_px[n]
        draw.rectangle([ox - 2 * r, oy - 2 * r, ox + 2 * r, oy + 2 * r], fill=_BASE)
        for px, py in (b_px[n], c_px[n]):
            draw.ellipse([px - r, py - r, px + r, py + r], outline=_BASE, width=1)

    # Target: a cross, and the platform X' axis of the target.
    ((tx, ty),) = _to_px(target[:2], size, view)
    k = 3 * r
    draw.line([(tx - k, ty), (tx + k, ty)], fill=_TARGET, width=lw)
    draw.line([(tx, ty - k), (tx, ty + k)], fill=_TARGET, width=lw)
    tip = target[:2] + arc * np.array([math.cos(target[2]), math.sin(target[2])])
    draw.line(_to_px(target[:2], size, view) + _to_px(tip, size, view), fill=_TARGET, width=1)

    # Magnified errors.
    err = pose - target
    dphi = (err[2] + math.pi) % (2 * math.pi) - math.pi
    end = target[:2] + gain * err[:2]
    _arrow(draw, _to_px(target[:2], size, view)[0], _to_px(end, size, view)[0], _ERROR_XY, width=lw + 1)
    tangent = np.array([-math.sin(target[2]), math.cos(target[2])])
    tip_end = tip + gain * arc * dphi * tangent
    _arrow(draw, _to_px(tip, size, view)[0], _to_px(tip_end, size, view)[0], _ERROR_PHI, width=lw + 1)

    if caption:
        draw.text((4, 4), caption, fill=_TEXT)
    return np.asarray(img, dtype=np.uint8)


def caption(step: int, episode_length: int, info: dict[str, Any], truth: bool, gain: float) -> str:
    """The picture's caption: the step and the pose error of ``info`` (true if ``truth``, else measured)."""
    err_mm = info["true_error_mm"] if truth else info["measured_error_mm"]
    err_phi = info["true_error_phi_deg"] if truth else info["measured_error_phi_deg"]
    return f"step {step}/{episode_length}  err {1e3 * err_mm:.1f} um, {err_phi:+.4f} deg  (arrows x{gain:g})"


class Window:
    """A matplotlib window showing the frames of ``render_mode="human"`` (imports matplotlib when built)."""

    def __init__(self, frame: npt.NDArray[np.uint8], title: str):
        import matplotlib.pyplot as plt

        plt.ion()
        self.figure, ax = plt.subplots(figsize=(6, 6))
        ax.set_axis_off()
        self.image = ax.imshow(frame)
        if self.figure.canvas.manager is not None:
            self.figure.canvas.manager.set_window_title(title)

    def show(self, frame: npt.NDArray[np.uint8], fps: float) -> None:
        import matplotlib.pyplot as plt

        self.image.set_data(frame)
        self.figure.canvas.draw_idle()
        plt.pause(1.0 / fps)

    def close(self) -> None:
        import matplotlib.pyplot as plt

        plt.close(self.figure)


class Rendering:
    """``render`` / ``close`` of the envs (:class:`fourrrr_env.planar.PlanarRRREnv`; a mixin: it draws the env's last
    move, ``_last``, and keeps the window in ``_figure``)."""

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        frame = self._frame()
        if self.render_mode == "rgb_array":
            return frame
        self._show(frame)
        return None

    def _frame(self) -> npt.NDArray[np.uint8]:
        if self._last is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        geometry = getattr(self.cell, "geometry", None)
        if not isinstance(geometry, Geometry):
            geometry = self.model_geometry
        last, truth = self._last, self._last["true_pose"] is not None
        text = caption(self._t, self.episode_length, last["info"], truth, self.render_error_gain)
        return draw_robot(
            geometry,
            last["true_pose"] if truth else last["measured"],
            last["target"],
            size=self.render_size_px,
            gain=self.render_error_gain,
            workspace_half_width_mm=self.workspace_half_width_mm,
            caption=text,
        )

    def _show(self, frame: npt.NDArray[np.uint8]) -> None:
        if self._figure is None:
            self._figure = Window(frame, self.spec.id if self.spec is not None else type(self).__name__)
        self._figure.show(frame, self.metadata["render_fps"])

    def close(self) -> None:
        if self._figure is not None:
            self._figure.close()
            self._figure = None
