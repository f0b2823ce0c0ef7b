"""Animations of a trajectory: the module edges as a 3-D wireframe, one frame per sample.

GIF through matplotlib's Pillow writer (Pillow is a matplotlib dependency; declared in
setup.py); MP4 through matplotlib's ffmpeg writer when an ``ffmpeg`` executable is on PATH,
otherwise :func:`write_animation` says so and writes nothing. Frames are picked evenly over the
samples (``frames``), so the cost is independent of the run's length: ~40 frames take a few
seconds. Used by ``trussbot simulate --animate FILE`` and ``trussbot reproduce``.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: Frames of an animation unless told otherwise, and its frame rate (1/s).
FRAMES = 40
FPS = 10
FORMATS = (".gif", ".mp4")


class AnimationUnavailable(RuntimeError):
    """The requested format cannot be written on this machine (e.g. MP4 without ffmpeg)."""


def ffmpeg_available() -> bool:
    """True if matplotlib can write MP4 here (an ``ffmpeg`` executable on PATH)."""
    return shutil.which("ffmpeg") is not None


def frame_indices(n_samples: int, frames: int = FRAMES) -> np.ndarray:
    """(≤ frames,) sample indices spread evenly from the first to the last sample."""
    if n_samples <= 0:
        return np.zeros(0, np.int64)
    return np.unique(np.linspace(0, n_samples - 1, max(min(frames, n_samples), 1)).round().astype(np.int64))


def write_animation(
    qs: np.ndarray,
    edges: np.ndarray,
    path: str | Path,
    frames: int = FRAMES,
    fps: int = FPS,
    titles: Sequence[str] | None = None,
    view: tuple[float, float] = (28.0, -60.0),
    size_px: int = 360,
) -> Path:
    """Write an animation of samples ``qs`` (S, V, 3) m, drawing ``edges`` (E, 2) vertex pairs,
    to ``path`` (.gif, or .mp4 with ffmpeg). ``titles``: one per sample (e.g. the time). The
    axes are fixed to the bounding box of all drawn samples, equal on x, y, z. Returns the path.
    Raises ValueError for an unknown extension or no samples, AnimationUnavailable for MP4
    without ffmpeg."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib import animation
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    p = Path(path)
    ext = p.suffix.lower()
    if ext not in FORMATS:
        raise ValueError(f"{p}: unknown animation extension {ext or '(none)'!r}; allowed: {', '.join(FORMATS)}")
    if ext == ".mp4" and not ffmpeg_available():
        raise AnimationUnavailable(f"{p}: MP4 needs ffmpeg on PATH (not found); write a .gif instead")
    qs = np.asarray(qs, dtype=float)
    idx = frame_indices(len(qs), frames)
    if not len(idx):
        raise ValueError(f"{p}: no samples to animate")
    pts = qs[idx]
    lo, hi = pts.reshape(-1, 3).min(axis=0), pts.reshape(-1, 3).max(axis=0)
    # each axis spans its own range (a flat ring leaves no empty cube), drawn to one scale
    mid = 0.5 * (lo + hi)
    spans = np.maximum(hi - lo, 0.15 * float((hi - lo).max()) + 1e-9) * 1.05
    dpi = 80
    fig = plt.figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    ax = fig.add_subplot(projection="3d")
    ax.view_init(*view)
    for setter, c, span in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid, spans, strict=True):
        setter(c - 0.5 * span, c + 0.5 * span)
    ax.set_box_aspect(tuple(spans.tolist()), zoom=1.35)
    ax.set_axis_off()
    lines = Line3DCollection(pts[0][edges], colors="#335c99", linewidths=0.9)
    ax.add_collection3d(lines)
    title = ax.set_title("", fontsize=8)
    ax.set_position((0.0, 0.0, 1.0, 0.94))

    def draw(k: int) -> list[Any]:
        lines.set_segments(pts[k][edges])
        title.set_text(titles[int(idx[k])] if titles is not None else f"sample {int(idx[k])}")
        return [lines, title]

    anim = animation.FuncAnimation(fig, draw, frames=len(idx), blit=False)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.stem + ".tmp" + ext)  # atomic: a half-written file never has the name
    try:
        writer = animation.PillowWriter(fps=fps) if ext == ".gif" else animation.FFMpegWriter(fps=fps)
        anim.save(str(tmp), writer=writer, dpi=dpi)
        tmp.replace(p)
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)
    return p


def write_animations(qs: np.ndarray, edges: np.ndarray, stem: str | Path, **kwargs: object) -> dict[str, str]:
    """GIF at ``stem``.gif and, where ffmpeg is present, MP4 at ``stem``.mp4. Returns
    {format: path written, or the reason it was not}."""
    out: dict[str, str] = {}
    for ext in FORMATS:
        target = Path(str(stem) + ext)
        try:
            out[ext[1:]] = str(write_animation(qs, edges, target, **kwargs))  # type: ignore[arg-type]
        except AnimationUnavailable as exc:
            out[ext[1:]] = f"skipped: {exc}"
    return out
