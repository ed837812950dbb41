"""The replay of a job's test phase as an animation (the paper's MPEG demo, 4.2.1).

:func:`write_movie` draws a :class:`wcore.train.Trace` frame by frame: the torus
with the nest, the food, the predators and the robot (coloured by the agent in
control, an orange dot inside while it carries food), a strip of who was in
control at every step so far, and the step number with the running F and P.

The figure is drawn once; each frame then restores that background and draws
only the artists that move (blitting), so a frame costs a few milliseconds.
A ``.gif`` is written with Pillow; an ``.mp4`` by piping the frames to ffmpeg
(matplotlib's ``animation.ffmpeg_path``) when it is installed.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.colors import ListedColormap
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from PIL import Image

from wcore.job import ACTION_METHODS, COMPROMISE, Job
from wcore.train import Frame, Trace
from wcore.validate import JobError
from wsweep.plots import COMPROMISE_COLOUR, agent_colours, collection_label, new_figure, units

FOOD_COLOUR = "#ff9f1c"
PREDATOR_COLOUR = "#222222"
NEST_COLOUR = "#c6dbef"
SUFFIXES = (".gif", ".mp4")


def running_rates(job: Job, t: int, delivered: int, encounters: int) -> tuple[float, float]:
    """(F, P) over the first ``t`` test steps, in the units of the stored result (per 100 steps, or per run).

    After the whole test they are the stored F and P exactly (:func:`wcore.scoring.rates`).
    """
    per = 100 if job.world.run_steps is None else job.world.run_steps
    return per * delivered / t, per * encounters / t


def check_output(path: Path) -> None:
    """Fail early, with a clear message, when ``path`` is not a movie this machine can write."""
    if path.suffix not in SUFFIXES:
        raise JobError("--out", f"must end in {' or '.join(SUFFIXES)}, got {str(path)!r}")
    if not path.parent.is_dir():
        raise JobError("--out", f"no directory {str(path.parent)!r} to write {path.name!r} in")
    if path.suffix == ".mp4" and _ffmpeg() is None:
        raise JobError("--out", f"writing {str(path)!r} needs ffmpeg, which is not installed "
                       f"(looked for {matplotlib.rcParams['animation.ffmpeg_path']!r}); install it or write a .gif")


def _ffmpeg() -> str | None:
    return shutil.which(matplotlib.rcParams["animation.ffmpeg_path"])


def write_movie(job: Job, trace: Trace, path: Path, title: str, fps: int = 8, dpi: int = 80) -> int:
    """Draw every frame of ``trace`` into the movie ``path`` (.gif or .mp4); returns the number of frames."""
    check_output(path)
    frames = Scene(job, trace, title, dpi).frames(trace)
    if path.suffix == ".gif":
        # One palette for all frames, from the first: the legend shows every colour a frame can hold.
        palette = Image.fromarray(next(frames)).quantize(256)
        palette.save(path, save_all=True, duration=round(1000 / fps), loop=0, append_images=(
            Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames))
    else:
        _pipe_to_ffmpeg(frames, path, fps)
    return len(trace.frames)


def _pipe_to_ffmpeg(frames: Iterator[np.ndarray], path: Path, fps: int) -> None:
    first = next(frames)
    height, width = first.shape[:2]
    command = [_ffmpeg(), "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
               "-s", f"{width}x{height}", "-r", str(fps), "-i", "-",
               "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p", "-vcodec", "libx264", str(path)]
    with subprocess.Popen(command, stdin=subprocess.PIPE, stderr=subprocess.PIPE) as ffmpeg:
        for frame in (first, *frames):
            ffmpeg.stdin.write(frame.tobytes())
        _, errors = ffmpeg.communicate()
    if ffmpeg.returncode != 0:
        raise JobError("--out", f"ffmpeg could not write {str(path)!r}: {errors.decode(errors='replace').strip()}")


class Scene:
    """The figure of a replay: drawn once; :meth:`frames` then moves and redraws only what moves."""

    def __init__(self, job: Job, trace: Trace, title: str, dpi: int):
        self.job = job
        self.total = len(trace.frames)
        self.names = [a.name for a in job.agents]
        self.colours = agent_colours(job.agents)
        if job.training.method in ACTION_METHODS:  # a step whose action no agent suggested
            self.names.append("compromise")
            self.colours.append(COMPROMISE_COLOUR)
        self.units = units(job)
        size = trace.size
        self.fig = new_figure(5.6, 6.8)
        self.fig.set_dpi(dpi)
        world, strip = self.fig.subplots(2, 1, height_ratios=[12, 1])
        self.fig.suptitle(f"{title}\n{collection_label(job)}", fontsize=9)

        world.set_xlim(-0.5, size - 0.5)
        world.set_ylim(size - 0.5, -0.5)  # y grows south (SPEC 1)
        world.set_aspect("equal")
        world.set_xticks([])
        world.set_yticks([])
        edges = np.arange(-0.5, size)
        world.add_collection(LineCollection(
            [[(e, -0.5), (e, size - 0.5)] for e in edges] + [[(-0.5, e), (size - 0.5, e)] for e in edges],
            colors="#d0d0d0", linewidths=0.6, zorder=0))
        nx, ny = trace.nest
        world.add_patch(Rectangle((nx - 0.5, ny - 0.5), 1, 1, color=NEST_COLOUR, zorder=0))
        world.text(nx, ny + 0.42, "nest", ha="center", va="bottom", fontsize=6, color="#08519c", zorder=1)
        self.food = world.scatter([], [], s=60, marker="o", color=FOOD_COLOUR, zorder=2)
        self.predators = world.scatter([], [], s=110, marker="X", color=PREDATOR_COLOUR, zorder=3)
        self.robot = world.scatter([], [], s=260, marker="o", edgecolors="black", linewidths=1.2, zorder=4)
        self.load = world.scatter([], [], s=45, marker="o", color=FOOD_COLOUR, edgecolors="black",
                                  linewidths=0.5, zorder=5)
        self.status = world.set_title("", fontsize=9, loc="left", family="monospace")
        handles = [Line2D([], [], marker="o", ls="", ms=10, mfc=c, mec="black", label=f"robot, {name} in control")
                   for name, c in zip(self.names, self.colours)]
        handles += [Line2D([], [], marker="o", ls="", ms=7, color=FOOD_COLOUR, label="food"),
                    Line2D([], [], marker="X", ls="", ms=8, color=PREDATOR_COLOUR, label="predator")]
        self.fig.legend(handles=handles, loc="outside lower center", ncols=3, fontsize=7)

        cmap = ListedColormap(self.colours).with_extremes(bad="white")
        self.history = np.full((1, self.total), np.nan)
        self.strip = strip.imshow(np.ma.masked_invalid(self.history), cmap=cmap, vmin=-0.5,
                                  vmax=len(self.colours) - 0.5, aspect="auto", interpolation="nearest",
                                  extent=(0.5, self.total + 0.5, 0, 1))
        strip.set_yticks([])
        strip.set_xlabel("test step: who was in control", fontsize=7)
        strip.tick_params(labelsize=7)

        self.moving = (self.food, self.predators, self.robot, self.load, self.status, self.strip)
        for artist in self.moving:
            artist.set_animated(True)  # left out of the background
        self.show(1, trace.frames[0])  # the layout makes room for a real status line
        canvas = self.fig.canvas
        canvas.draw()
        self.fig.set_layout_engine("none")  # laid out once: the frames only move artists
        below, above = strip.get_position(), world.get_position()
        strip.set_position([above.x0, below.y0, above.width, below.height])  # the strip under the torus
        canvas.draw()
        self.background = canvas.copy_from_bbox(self.fig.bbox)

    def frames(self, trace: Trace) -> Iterator[np.ndarray]:
        """Each frame of ``trace`` as an RGB image (height x width x 3)."""
        canvas = self.fig.canvas
        for t, frame in enumerate(trace.frames, 1):
            self.show(t, frame)
            canvas.restore_region(self.background)
            for artist in self.moving:
                self.fig.draw_artist(artist)
            yield np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def show(self, t: int, frame: Frame) -> None:
        """Move the artists to the world after test step ``t``."""
        food = [cell for cell in frame.food if cell is not None]
        self.food.set_offsets(np.array(food, dtype=float).reshape(-1, 2))
        self.predators.set_offsets(np.array(frame.predators, dtype=float).reshape(-1, 2))
        self.robot.set_offsets([frame.robot])
        who = len(self.job.agents) if frame.leader == COMPROMISE else frame.leader
        self.robot.set_facecolors([self.colours[who]])
        self.load.set_offsets(np.array([frame.robot] if frame.carrying else [], dtype=float).reshape(-1, 2))
        F, P = running_rates(self.job, t, frame.delivered, frame.encounters)
        self.status.set_text(
            f"step {t:>{len(str(self.total))}}/{self.total}  F {F:6.3f}  P {P:6.3f} ({self.units})\n"
            f"in control: {self.names[who]:<10} {'carrying food' if frame.carrying else 'not carrying'}"
            f"  delivered {frame.delivered}  encounters {frame.encounters}"
        )
        self.history[0, t - 1] = who
        self.strip.set_data(np.ma.masked_invalid(self.history))
