"""Headless previews: lit capsule figures on a checkerboard floor, as PNG, contact sheet, GIF, MP4.

Figures are the capsule body of :mod:`varimo.exporters.mesh` (``capsule_body`` +
``skin_vertices``), drawn by :mod:`varimo.exporters.render` (pyrender, EGL or OSMesa, no display).

Layout (:func:`layout`): each take is levelled so its lowest body point over the take touches the
floor (y = 0; takes from one capture can sit on different origins), started at the origin, turned
about +y so that its overall travel points along +z, and shifted along x so that N figures walk
side by side, ``spacing`` metres apart. The camera follows the group's smoothed root track from a
three-quarter view, at a distance that fits the whole group for every frame drawn.

Timing: ``frames`` index the first figure's frames; the other figures are drawn at the same time
(their nearest frame at their own fps), holding their last pose once they end.

Letters: F frames, J joints, N figures, V vertices.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from varimo.runtime.errors import VarimoError
from varimo.runtime.rotations import quat_apply, quat_from_yaw, quat_mul
from varimo.runtime.skeleton import Motion

from .mesh import Body, capsule_body, skin_normals, skin_vertices
from .render import FigureRenderer, View, look_at

__all__ = ["View", "layout", "camera_poses", "render_frames", "save_png", "body_for"]

#: Colours of generated variants (saturated, so they stand apart from the grey floor).
VARIANT_COLORS = ((0.93, 0.49, 0.13), (0.18, 0.45, 0.85), (0.22, 0.66, 0.30), (0.60, 0.33, 0.80),
                  (0.86, 0.22, 0.24), (0.08, 0.64, 0.68), (0.90, 0.40, 0.65), (0.60, 0.62, 0.10))
#: Colour of training takes shown beside the variants (a muted sand tone).
TAKE_COLOR = (0.78, 0.68, 0.50)

_BODIES: dict[int, tuple[object, Body]] = {}


def body_for(motion: Motion) -> Body:
    """The capsule body of ``motion.skeleton`` (cached per skeleton object)."""
    key = id(motion.skeleton)
    hit = _BODIES.get(key)
    if hit is None or hit[0] is not motion.skeleton:
        hit = (motion.skeleton, capsule_body(motion.skeleton))
        _BODIES[key] = hit
    return hit[1]


def figure_height(motion: Motion) -> float:
    """Rest height of the figure (metres), at least 0.1."""
    return max(float(motion.skeleton.height()), 0.1)


def layout(motions: Sequence[Motion], spacing: float | None = None,
           align: bool = True) -> list[Motion]:
    """Motions placed for a shared view (see the module docstring).

    Args:
        motions: N takes (any skeletons).
        spacing: metres between neighbours along x; None for 0.45 x the tallest rest height.
        align: start each take at the origin facing its travel along +z; False keeps x and z.
    """
    if not motions:
        raise VarimoError("nothing to preview: no motions given")
    heights = [figure_height(m) for m in motions]
    spacing = 0.45 * max(heights) if spacing is None else float(spacing)
    out = []
    n = len(motions)
    for k, m in enumerate(motions):
        if m.n_frames == 0:
            raise VarimoError(f"motion {m.name or k} has no frames")
        root = m.root_translation.copy()
        rot = m.rotations
        if align:
            travel = root[-1] - root[0]
            yaw = np.arctan2(travel[0], travel[2]) if np.hypot(travel[0], travel[2]) > 0.05 * \
                heights[k] else 0.0
            q = quat_from_yaw(np.asarray(-yaw))
            root = quat_apply(q, root - root[0] * np.array([1.0, 0.0, 1.0]))
            rot = rot.copy()
            rot[:, 0] = quat_mul(q, rot[:, 0])
        step = max(1, m.n_frames // 120)  # the lowest point over about 120 frames
        low = skin_vertices(body_for(m), m.skeleton, rot[::step], root[::step])[..., 1].min()
        root = root - np.array([0.0, low, 0.0])
        root[:, 0] += (k - 0.5 * (n - 1)) * spacing
        out.append(replace(m, root_translation=root, rotations=rot))
    return out


def _frame_of(m: Motion, t: float) -> int:
    return int(min(max(round(t * m.fps), 0), m.n_frames - 1))


def _smooth_track(m: Motion, seconds: float = 1.0) -> np.ndarray:
    """Root track (F, 3) smoothed by a moving average over ``seconds`` (edges held)."""
    w = max(1, int(round(seconds * m.fps)) // 2)
    pad = np.concatenate([np.repeat(m.root_translation[:1], w, 0), m.root_translation,
                          np.repeat(m.root_translation[-1:], w, 0)])
    c = np.cumsum(np.concatenate([np.zeros((1, 3)), pad]), axis=0)
    return (c[2 * w + 1:] - c[:-2 * w - 1]) / (2 * w + 1)


def camera_poses(placed: Sequence[Motion], times: np.ndarray, yfov: float, aspect: float,
                 azimuth: float | None = None, elevation: float = 12.0
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Camera-to-world poses (T, 4, 4) following the group of placed figures, and the points
    (T, 3) they look at, for T = len(times) times in seconds.

    ``azimuth`` (degrees) is measured from +z (the travel direction, camera in front) towards +x;
    None picks 65 for one figure (a walk reads best from the side) and 35 for a group (so the
    figures side by side do not hide one another). ``elevation`` is degrees above the horizon.
    """
    az = np.radians((65.0 if len(placed) == 1 else 35.0) if azimuth is None else azimuth)
    el = np.radians(elevation)
    height = max(figure_height(m) for m in placed)
    tracks = [_smooth_track(m) for m in placed]
    roots = np.stack([[tr[_frame_of(m, t)] for t in times] for m, tr in zip(placed, tracks,
                                                                               strict=True)])
    target = roots.mean(axis=0)  # (T, 3)
    target[:, 1] = 0.5 * height
    # fit the group: its spread around the target seen across the view, plus a body's width
    rel = roots - target[None]
    across = np.abs(rel[..., 0] * np.cos(az) - rel[..., 2] * np.sin(az)).max() + 0.35 * height
    tan_y = np.tan(0.5 * yfov)
    dist = 1.08 * max(0.62 * height / tan_y, across / (tan_y * aspect)) + \
        0.5 * np.abs(rel[..., 0] * np.sin(az) + rel[..., 2] * np.cos(az)).max()
    direction = np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])
    return np.stack([look_at(t + dist * direction, t) for t in target]), target


def _check_frames(frames: Sequence[int] | int, first: Motion) -> np.ndarray:
    f = np.atleast_1d(np.asarray(frames))
    if f.size == 0 or not np.issubdtype(f.dtype, np.integer):
        raise VarimoError(f"frames must be integer frame indices; got {frames!r}")
    if f.min() < 0 or f.max() >= first.n_frames:
        raise VarimoError(f"frame {int(f.max()) if f.max() >= first.n_frames else int(f.min())} "
                          f"is outside 0..{first.n_frames - 1} of {first.name or 'the motion'}")
    return f.astype(np.int64)


def render_frames(motions: Motion | Sequence[Motion], frames: Sequence[int] | int, *,
                  size: tuple[int, int] = (640, 480),
                  colors: Sequence[tuple[float, float, float]] | None = None,
                  training: Sequence[Motion] = (), align: bool = True,
                  azimuth: float | None = None, elevation: float = 12.0, shadows: bool = True,
                  return_views: bool = False):
    """Render N figures walking side by side.

    Args:
        motions: the figures to draw (variants), coloured with :data:`VARIANT_COLORS`.
        frames: frame indices of the first figure to draw (see the module docstring).
        size: (width, height) in pixels.
        colors: one RGB in [0, 1] per variant instead of the palette.
        training: takes drawn beside the variants (after them, in :data:`TAKE_COLOR`).
        align, azimuth, elevation: see :func:`layout` and :func:`camera_poses`.
        shadows: cast the key light's shadows on the floor.
        return_views: also return the :class:`~varimo.exporters.render.View` of each frame and
            the placed motions (so callers can project forward-kinematics points).

    Returns:
        images, a list of (H, W, 3) uint8; with ``return_views`` ``(images, views, placed)``.
    """
    variants = [motions] if isinstance(motions, Motion) else list(motions)
    figures = variants + list(training)
    if not figures:
        raise VarimoError("nothing to preview: no motions given")
    palette = list(colors) if colors is not None else [VARIANT_COLORS[i % len(VARIANT_COLORS)]
                                                       for i in range(len(variants))]
    if len(palette) < len(variants):
        raise VarimoError(f"{len(variants)} variants need {len(variants)} colours; "
                          f"got {len(palette)}")
    tints = palette[:len(variants)] + [TAKE_COLOR] * len(training)
    w, h = (int(s) for s in size)
    f0 = _check_frames(frames, figures[0])
    placed = layout(figures, align=align)
    times = f0 / figures[0].fps
    renderer = FigureRenderer(w, h, shadows=shadows)
    poses, targets = camera_poses(placed, times, renderer.camera.yfov, w / h, azimuth, elevation)
    dist = float(np.linalg.norm(poses[0, :3, 3] - targets[0]))
    images, views = [], []
    try:
        for t, pose, target in zip(times, poses, targets, strict=True):
            bodies = []
            for m, rgb in zip(placed, tints, strict=True):
                i = _frame_of(m, t)
                body = body_for(m)
                verts = skin_vertices(body, m.skeleton, m.rotations[i], m.root_translation[i])
                norms = skin_normals(body, m.skeleton, m.rotations[i])
                bodies.append((verts, norms, body.faces, rgb))
            ground = np.array([target[0], 0.0, target[2]])
            renderer.set_floor(np.round(ground), half=max(12.0, 3.0 * dist))
            renderer.set_lights_around(ground)
            img, view = renderer.render(bodies, pose)
            images.append(img)
            views.append(view)
    finally:
        renderer.close()
    return (images, views, placed) if return_views else images


def save_png(image: np.ndarray, path: str | Path) -> Path:
    """Write an (H, W, 3) uint8 image as PNG."""
    import imageio.v3 as iio

    path = Path(path)
    iio.imwrite(path, np.asarray(image, dtype=np.uint8), extension=".png")
    return path
