"""An animation of a run: the arm drawn from its forward kinematics, as an animated GIF.

`write_animation` draws, frame by frame, the arm at q(k) (`dsmc_ros.core.kinematics`: the same
model as the plant), the desired pose qd(k) as a grey ghost, the tool frame's axes, the time and
the current ||e(k)|| on screen, the payload change marked (in the strip and as a banner from
its time on), and below it a strip of the tracking errors e_i(k) that fills as the animation
plays. A planar arm (every link in one plane over the whole run, such as the paper's) is drawn
in that plane, seen from the side its joints' positive angles turn counter-clockwise; any
other arm as a 3D stick figure.

Cost and size are bounded by the frame count, not by the run: frames are samples picked every
`seconds_per_second` x `frame_interval_ms` of simulated time (2 s of animation per simulated
second at 12.5 frames/s by default), at most `max_frames` (a longer run plays faster). Each
frame redraws only what moves over a background drawn once (matplotlib's Agg canvas, blitting),
and every frame is mapped onto one palette made from the first, middle and last frame, so the
same run gives the same bytes (`test_the_animation_is_the_same_bytes_twice`). Pillow, which
matplotlib depends on, writes the GIF: no new system dependency.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
import math
from pathlib import Path
import time

import numpy as np
from numpy.typing import NDArray

from ..core.kinematics import Kinematics
from ..core.record import Trajectory

ProgressCallback = Callable[[int, int], None]
"""progress(frames_done, frames_total)."""

_JOINT_COLOURS = ('tab:blue', 'tab:red', 'tab:green', 'tab:orange', 'tab:purple', 'tab:brown',
                  'tab:pink', 'tab:olive', 'tab:cyan', 'tab:gray')
_STRIP_POINTS = 1500
_PLANAR_TOLERANCE = 1e-9


class AnimationError(RuntimeError):
    """The animation cannot be made (a package is missing, the run is empty); one line."""


def _pillow() -> object:
    try:
        from PIL import Image
    except ImportError as error:
        raise AnimationError(f'the animation needs Pillow, which cannot be imported ({error}): '
                             'pip install pillow (matplotlib depends on it)') from None
    return Image


def _pyplot() -> object:
    try:
        import matplotlib
        matplotlib.use('Agg')  # no display on our machines; the file is the product
        import matplotlib.pyplot as plt
    except ImportError as error:
        raise AnimationError(f'the animation needs matplotlib, which cannot be imported '
                             f'({error}): pip install -r requirements.txt') from None
    return plt


@dataclass(frozen=True)
class AnimationSettings:
    """How an animation is timed and sized.

    Attributes:
        seconds_per_second: Seconds of animation per simulated second (slow motion), > 0.
        frame_interval_ms: Time between frames [ms], a multiple of 10 (GIF's unit).
        max_frames: At most this many frames (a longer run plays faster).
        size: Figure size [in] (width, height).
        dpi: Dots per inch (size x dpi = pixels).

    """

    seconds_per_second: float = 2.0
    frame_interval_ms: int = 80
    max_frames: int = 300
    size: tuple[float, float] = (6.4, 6.4)
    dpi: int = 80

    def __post_init__(self) -> None:
        if not (math.isfinite(self.seconds_per_second) and self.seconds_per_second > 0.0):
            raise ValueError(f'seconds_per_second must be > 0, got {self.seconds_per_second!r}')
        if self.frame_interval_ms < 10 or self.frame_interval_ms % 10:
            raise ValueError('frame_interval_ms must be a positive multiple of 10, got '
                             f'{self.frame_interval_ms!r}')
        if self.max_frames < 2:
            raise ValueError(f'max_frames must be >= 2, got {self.max_frames!r}')


@dataclass(frozen=True)
class Animation:
    """What `write_animation` wrote."""

    path: Path
    frames: int
    frame_interval_ms: int
    seconds_per_second: float
    size_bytes: int
    seconds: float
    """Wall time the rendering took [s]."""


def frame_rows(t: NDArray[np.float64], settings: AnimationSettings) -> tuple[NDArray, float]:
    """Return the trajectory row of each frame and the slow-motion factor they play at."""
    if len(t) == 0:
        raise AnimationError('the run has no samples to animate')
    duration = float(t[-1] - t[0])
    wanted = round(duration * settings.seconds_per_second * 1000.0
                   / settings.frame_interval_ms) + 1
    count = max(2, min(settings.max_frames, wanted)) if len(t) > 1 else 1
    times = np.linspace(t[0], t[-1], count)
    rows = np.minimum(np.searchsorted(t, times - 1e-12), len(t) - 1)
    played = ((count - 1) * settings.frame_interval_ms / 1000.0 / duration if duration > 0.0
              else settings.seconds_per_second)
    return rows, played


@dataclass(frozen=True)
class _View:
    """How world points map onto the picture: 2D (axes h, v, h flipped?) or 3D."""

    planar: bool
    horizontal: int = 0
    vertical: int = 2
    flip: bool = False


def _choose_view(points: NDArray[np.float64]) -> _View:
    """Return a planar view if every point lies in a plane normal to a world axis, else 3D."""
    spread = points.max(axis=(0, 1)) - points.min(axis=(0, 1))
    scale = max(float(spread.max()), 1e-3)
    flat = [axis for axis in range(3) if spread[axis] <= _PLANAR_TOLERANCE * scale]
    if not flat:
        return _View(planar=False)
    normal = flat[-1] if 2 not in flat else 2
    if normal == 2:  # an arm in a horizontal plane, seen from above
        return _View(True, 0, 1, False)
    # Seen from +normal with z up: h x z = +normal gives h = -x for y (flipped), y for x.
    return _View(True, 0, 2, True) if normal == 1 else _View(True, 1, 2, False)


class _Scene:
    """The link tree of an arm, its points at the frames, and the tool axes."""

    def __init__(self, kinematics: Kinematics, q: NDArray, qd: NDArray) -> None:
        names = list(kinematics.urdf.inertials)
        self.segments = [(names.index(joint.parent), names.index(joint.child))
                         for joint in kinematics.urdf.joints]
        tool = names.index(kinematics.tool)
        self.actual, self.desired, self.tool_axes = [], [], []
        for row in range(len(q)):
            frames = kinematics.link_frames(q[row])
            self.actual.append([frames[name][:3, 3] for name in names])
            self.desired.append([frame[:3, 3] for frame in (
                kinematics.link_frames(qd[row])[name] for name in names)])
            self.tool_axes.append(frames[kinematics.tool][:3, :3])
        self.actual = np.array(self.actual)
        self.desired = np.array(self.desired)
        self.tool_axes = np.array(self.tool_axes)
        self.tool = tool
        drawn = np.isfinite(self.actual).all(axis=(1, 2)) & np.isfinite(self.desired).all(
            axis=(1, 2))
        if not drawn.any():
            raise AnimationError('the run has no finite state to draw')
        self.finite = np.concatenate((self.actual[drawn], self.desired[drawn]), axis=1)
        """The points of the frames whose state is finite (a diverged run's end is not)."""
        span = self.finite.max(axis=(0, 1)) - self.finite.min(axis=(0, 1))
        reach = np.linalg.norm(self.finite - self.finite[:, :1], axis=2).max()
        self.reach = float(max(reach, span.max(), 1e-3))

    def polyline(self, points: NDArray) -> NDArray:
        """Return the segments as one polyline with NaN breaks, shape (3 per segment, 3)."""
        gap = np.full(3, np.nan)
        return np.array([p for parent, child in self.segments
                         for p in (points[parent], points[child], gap)])


def _mass_banner(trajectory: Trajectory) -> tuple[float | None, str]:
    for event in trajectory.events:
        if event.kind == 'mass' and event.values.get('source') != 'initial':
            return event.time, event.description
    return None, ''


def write_animation(trajectory: Trajectory, kinematics: Kinematics, path: str | Path, *,
                    title: str = '', settings: AnimationSettings = AnimationSettings(),
                    progress: ProgressCallback | None = None) -> Animation:
    """Write the animated GIF of a run (module docstring).

    Raises:
        AnimationError: Pillow or matplotlib is missing, the run is empty, or it lacks a joint
            of the model; one line.
        OSError: The file cannot be written.
    """
    image_module = _pillow()
    plt = _pyplot()
    started = time.perf_counter()
    missing = [name for name in kinematics.joint_names if name not in trajectory.joints]
    if missing:
        raise AnimationError(f'the run has no joint {missing[0]!r} of the robot model')
    columns = [trajectory.joints.index(name) for name in kinematics.joint_names]
    t = np.asarray(trajectory.t)
    rows, played = frame_rows(t, settings)
    scene = _Scene(kinematics, trajectory.q[rows][:, columns], trajectory.qd[rows][:, columns])
    view = _choose_view(scene.finite)
    change_time, change_text = _mass_banner(trajectory)
    banners = ([''] if change_time is None else
               [f'payload change at {change_time:g} s',
                f'payload changed at {change_time:g} s: {change_text}'])
    figure, draw, banner = _figure(plt, trajectory, scene, view, title, settings)
    error_norm = np.linalg.norm(trajectory.error, axis=1)
    status = _StatusText(image_module, settings)
    images = []
    try:
        canvas = figure.canvas
        backgrounds = []
        for text in banners:  # the banner changes once: drawn into two backgrounds
            banner.set_text(text)
            canvas.draw()
            backgrounds.append(canvas.copy_from_bbox(figure.bbox))

        def render(index: int) -> object:
            row = int(rows[index])
            now = float(t[row])
            after = change_time is not None and now >= change_time
            canvas.restore_region(backgrounds[1 if after else 0])
            draw(index, now)
            return status.write(canvas, f't = {now:6.2f} s   ||e|| = '
                                        f'{float(error_norm[row]):.2e} rad')

        palette = _palette(image_module, [render(i) for i in (0, len(rows) // 2, len(rows) - 1)])
        for index in range(len(rows)):
            images.append(render(index).quantize(palette=palette,
                                                 dither=image_module.Dither.NONE))
            if progress is not None:
                progress(index + 1, len(rows))
    finally:
        plt.close(figure)
    target = Path(path)
    images[0].save(target, save_all=True, append_images=images[1:],
                   duration=settings.frame_interval_ms, loop=0, optimize=False, disposal=1)
    return Animation(target, len(images), settings.frame_interval_ms, played,
                     target.stat().st_size, time.perf_counter() - started)


def _palette(image_module: object, chosen: Sequence[object]) -> object:
    """Return one palette (255 colours) for every frame, made from a few frames' colours."""
    sample = image_module.new('RGB', (chosen[0].width, chosen[0].height * len(chosen)))
    for index, frame in enumerate(chosen):
        sample.paste(frame, (0, index * frame.height))
    return sample.quantize(colors=255, method=image_module.Quantize.MEDIANCUT,
                           dither=image_module.Dither.NONE)


def _figure(plt: object, trajectory: Trajectory, scene: _Scene, view: _View, title: str,
            settings: AnimationSettings) -> tuple[object, Callable[[int, float], None], object]:
    """Build the figure; return it, draw(frame, t) of the moving artists, the banner text."""
    figure = plt.figure(figsize=settings.size, dpi=settings.dpi)
    grid = figure.add_gridspec(2, 1, height_ratios=(3.2, 1.0), left=0.13, right=0.97,
                               bottom=0.08, top=0.86, hspace=0.3)
    if title:
        figure.suptitle(title, fontsize=10, y=0.985)
    if view.planar:
        arm = figure.add_subplot(grid[0])
        arm.set_aspect('equal', adjustable='box')
        names = 'xyz'
        seen = ' (seen from +y)' if view.flip else ''
        arm.set_xlabel(f'{names[view.horizontal]} [m]{seen}', fontsize=8)
        arm.set_ylabel(f'{names[view.vertical]} [m]', fontsize=8)
        axes_of = (view.horizontal, view.vertical)
    else:
        arm = figure.add_subplot(grid[0], projection='3d')
        arm.set_xlabel('x [m]', fontsize=8)
        arm.set_ylabel('y [m]', fontsize=8)
        arm.set_zlabel('z [m]', fontsize=8)
        axes_of = (0, 1, 2)
    arm.tick_params(labelsize=7)
    everything = scene.finite.reshape(-1, 3)
    low, high = everything.min(axis=0), everything.max(axis=0)
    margin = 0.12 * scene.reach
    setters = (arm.set_xlim, arm.set_ylim, getattr(arm, 'set_zlim', None))
    for axis, setter in zip(axes_of, setters):
        if setter is not None:
            setter(low[axis] - margin, high[axis] + margin)
    if view.flip:
        arm.invert_xaxis()
    if not view.planar:
        arm.set_box_aspect(tuple(high - low + 2 * margin), zoom=1.1)
    arm.grid(True, alpha=0.3)

    def line(**style: object) -> object:
        empty = ([], [], []) if not view.planar else ([], [])
        artist, = arm.plot(*empty, **style)
        artist.set_animated(True)
        return artist

    ghost = line(color='0.6', linewidth=3.0, alpha=0.6, linestyle='--', label='desired qd')
    body = line(color='0.15', linewidth=3.5, marker='o', markersize=5,
                markerfacecolor='tab:orange', label='arm q')
    tool_axes = [line(color=colour, linewidth=1.6)
                 for colour in ('tab:red', 'tab:green', 'tab:blue')]
    arm.legend(handles=[body, ghost], loc='upper right', fontsize=7)
    banner = figure.text(0.13, 0.885, '', fontsize=8, color='tab:red')

    strip = figure.add_subplot(grid[1])
    t = np.asarray(trajectory.t)
    every = max(1, len(t) // _STRIP_POINTS)
    strip_t = t[::every]
    strip_e = trajectory.error[::every]
    bound = float(np.nanmax(np.abs(strip_e))) if np.isfinite(strip_e).any() else 1.0
    bound = bound * 1.15 if bound > 0.0 else 1.0
    strip.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0)
    strip.set_ylim(-bound, bound)
    strip.axhline(0.0, color='0.7', linewidth=0.8)
    strip.set_xlabel('time [s]', fontsize=8)
    strip.set_ylabel('e = q - qd [rad]', fontsize=8)
    strip.tick_params(labelsize=7)
    strip.grid(True, alpha=0.3)
    for event in trajectory.events:
        if event.kind == 'mass' and event.values.get('source') != 'initial':
            strip.axvline(event.time, color='k', linestyle='--', linewidth=1.0)
    traces = []
    named = len(trajectory.joints) <= 3
    for index, name in enumerate(trajectory.joints):
        trace, = strip.plot([], [], color=_JOINT_COLOURS[index % len(_JOINT_COLOURS)],
                            linewidth=1.0, label=f'e{index + 1} ({name})' if named
                            else f'e{index + 1}')
        trace.set_animated(True)
        traces.append(trace)
    strip.legend(handles=traces, loc='lower right', bbox_to_anchor=(1.0, 1.0), fontsize=6,
                 ncol=len(traces), frameon=False, borderaxespad=0.1)
    cursor = strip.axvline(t[0], color='0.3', linewidth=0.8, animated=True)
    axis_length = 0.12 * scene.reach

    def place(artist: object, points: NDArray) -> None:
        if view.planar:
            artist.set_data(points[:, view.horizontal], points[:, view.vertical])
        else:
            artist.set_data_3d(points[:, 0], points[:, 1], points[:, 2])

    def draw(frame: int, now: float) -> None:
        place(ghost, scene.polyline(scene.desired[frame]))
        place(body, scene.polyline(scene.actual[frame]))
        origin = scene.actual[frame][scene.tool]
        for axis, artist in enumerate(tool_axes):
            place(artist, np.array([origin, origin + axis_length
                                    * scene.tool_axes[frame][:, axis]]))
        end = int(np.searchsorted(strip_t, now, side='right'))
        for index, trace in enumerate(traces):
            trace.set_data(strip_t[:end], strip_e[:end, index])
        cursor.set_xdata([now, now])
        for artist in (ghost, body, *tool_axes):
            arm.draw_artist(artist)
        for artist in (*traces, cursor):
            strip.draw_artist(artist)

    return figure, draw, banner


class _StatusText:
    """The per-frame line (time, ||e||), drawn with Pillow: matplotlib's text costs 10 ms."""

    def __init__(self, image_module: object, settings: AnimationSettings) -> None:
        from matplotlib import font_manager
        from PIL import ImageDraw, ImageFont
        self._image, self._draw = image_module, ImageDraw
        size = max(8, round(9 * settings.dpi / 72))
        self._font = ImageFont.truetype(font_manager.findfont('DejaVu Sans Mono'), size)
        self._where = (round(0.13 * settings.size[0] * settings.dpi),
                       round(0.065 * settings.size[1] * settings.dpi))

    def write(self, canvas: object, text: str) -> object:
        """Return the canvas as an RGB image with the text drawn on it (black)."""
        width, height = canvas.get_width_height()
        image = self._image.frombuffer('RGBA', (width, height), canvas.buffer_rgba(), 'raw',
                                       'RGBA', 0, 1).convert('RGB')
        self._draw.Draw(image).text(self._where, text, fill=(0, 0, 0), font=self._font)
        return image
