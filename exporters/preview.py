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

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from varimo.runtime.atomic import replacing
from varimo.runtime.errors import VarimoError
from varimo.runtime.kinematics import end_site_positions, forward_kinematics
from varimo.runtime.rotations import quat_apply, quat_from_yaw, quat_mul
from varimo.runtime.skeleton import Motion

from .mesh import Body, capsule_body, skin_normals, skin_vertices
from .render import FigureRenderer, View, look_at

__all__ = ["View", "body_for", "camera_poses", "contact_sheet", "label", "layout", "render_frames",
           "save_animation", "save_png"]

#: Colours of generated variants (saturated, so they stand apart from the grey floor).
VARIANT_COLORS = ((0.93, 0.49, 0.13), (0.18, 0.45, 0.85), (0.22, 0.66, 0.30), (0.60, 0.33, 0.80),
                  (0.86, 0.22, 0.24), (0.08, 0.64, 0.68), (0.90, 0.40, 0.65), (0.60, 0.62, 0.10))
#: Colour of training takes shown beside the variants (a muted sand tone).
TAKE_COLOR = (0.80, 0.66, 0.42)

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
        spacing: metres between neighbours along x; None for 0.55 x the tallest rest height.
        align: start each take at the origin facing its travel along +z; False keeps x and z.
    """
    if not motions:
        raise VarimoError("nothing to preview: no motions given")
    heights = [figure_height(m) for m in motions]
    spacing = 0.55 * max(heights) if spacing is None else float(spacing)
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
    idx = [np.array([_frame_of(m, t) for t in times]) for m in placed]
    tracks = [_smooth_track(m)[i] for m, i in zip(placed, idx, strict=True)]
    target = np.mean(tracks, axis=0)  # (T, 3)
    target[:, 1] = 0.5 * height
    back = np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])
    pose0 = look_at(back, np.zeros(3))
    right, up = pose0[:3, 0], pose0[:3, 1]
    # Fit every joint and end site of every figure at every time: a point at offset r from the
    # target, seen from target + d * back, is inside the frame when |r.right| + pad <=
    # tan_x (d - r.back) and |r.up| + pad <= tan_y (d - r.back); take the smallest such d.
    tan_y = 0.94 * np.tan(0.5 * yfov)
    tan_x = tan_y * aspect
    pad = 0.06 * height  # capsule radii reach past the joints
    d = 0.0
    for m, i in zip(placed, idx, strict=True):
        pos, wr = forward_kinematics(m.skeleton, m.rotations[i], m.root_translation[i])
        pts = np.concatenate([pos, end_site_positions(m.skeleton, wr, pos)], axis=1)
        rel = pts - target[:, None, :]
        need = rel @ back + np.maximum((np.abs(rel @ right) + pad) / tan_x,
                                       (np.abs(rel @ up) + pad) / tan_y)
        d = max(d, float(need.max()))
    d = max(d, 0.5 * height / tan_y)
    return np.stack([look_at(t + d * back, t) for t in target]), target


def _check_frames(frames: Sequence[int] | int, first: Motion) -> np.ndarray:
    f = np.atleast_1d(np.asarray(frames))
    if f.size == 0 or not np.issubdtype(f.dtype, np.integer):
        raise VarimoError(f"frames must be integer frame indices; got {frames!r}")
    if f.min() < 0 or f.max() >= first.n_frames:
        raise VarimoError(f"frame {int(f.max()) if f.max() >= first.n_frames else int(f.min())} "
                          f"is outside 0..{first.n_frames - 1} of {first.name or 'the motion'}")
    return f.astype(np.int64)


def _tints(variants: Sequence[Motion], training: Sequence[Motion],
           colors: Sequence[tuple[float, float, float]] | None) -> list:
    palette = list(colors) if colors is not None else [VARIANT_COLORS[i % len(VARIANT_COLORS)]
                                                       for i in range(len(variants))]
    if len(palette) < len(variants):
        raise VarimoError(f"{len(variants)} variants need {len(variants)} colours; "
                          f"got {len(palette)}")
    return [tuple(c) for c in palette[:len(variants)]] + [TAKE_COLOR] * len(training)


def _draw(renderer: FigureRenderer, placed: Sequence[Motion], tints: Sequence, times: np.ndarray,
          azimuth: float | None, elevation: float, progress: Callable[[int], None] | None = None
          ) -> tuple[list[np.ndarray], list[View]]:
    """Images and views of the placed figures at ``times`` (seconds) with one renderer;
    ``progress(1)`` is called after each frame."""
    poses, targets = camera_poses(placed, times, renderer.camera.yfov,
                                  renderer.width / renderer.height, azimuth, elevation)
    dist = float(np.linalg.norm(poses[0, :3, 3] - targets[0]))
    images, views = [], []
    chunk = 32  # frames skinned per call: one FK pass per figure per chunk, bounded memory
    for start in range(0, len(times), chunk):
        sl = slice(start, start + chunk)
        posed = []
        for m in placed:
            i = np.array([_frame_of(m, t) for t in times[sl]])
            body = body_for(m)
            posed.append((skin_vertices(body, m.skeleton, m.rotations[i], m.root_translation[i]),
                          skin_normals(body, m.skeleton, m.rotations[i]), body.faces))
        for k, (pose, target) in enumerate(zip(poses[sl], targets[sl], strict=True)):
            bodies = [(v[k], n[k], f, rgb) for (v, n, f), rgb in zip(posed, tints, strict=True)]
            ground = np.array([target[0], 0.0, target[2]])
            renderer.set_floor(np.round(ground), half=max(12.0, 3.0 * dist))
            renderer.set_lights_around(ground)
            img, view = renderer.render(bodies, pose)
            images.append(img)
            views.append(view)
            if progress is not None:
                progress(1)
    return images, views


def _split(motions: Motion | Sequence[Motion], training: Sequence[Motion]
           ) -> tuple[list[Motion], list[Motion]]:
    variants = [motions] if isinstance(motions, Motion) else list(motions)
    if not variants and not training:
        raise VarimoError("nothing to preview: no motions given")
    return variants, list(training)


def render_frames(motions: Motion | Sequence[Motion], frames: Sequence[int] | int, *,
                  size: tuple[int, int] = (640, 480),
                  colors: Sequence[tuple[float, float, float]] | None = None,
                  training: Sequence[Motion] = (), align: bool = True,
                  spacing: float | None = None,
                  azimuth: float | None = None, elevation: float = 12.0, shadows: bool = True,
                  return_views: bool = False, progress: Callable[[int], None] | None = None):
    """Render N figures walking side by side.

    Args:
        motions: the figures to draw (variants), coloured with :data:`VARIANT_COLORS`.
        frames: frame indices of the first figure to draw (see the module docstring).
        size: (width, height) in pixels.
        colors: one RGB in [0, 1] per variant instead of the palette.
        training: takes drawn beside the variants (after them, in :data:`TAKE_COLOR`).
        align, spacing, azimuth, elevation: see :func:`layout` and :func:`camera_poses`
            (``align=False, spacing=0``: the figures where they are, a crowd scene).
        shadows: cast each figure's shadow on the floor.
        return_views: also return the :class:`~varimo.exporters.render.View` of each frame and
            the placed motions (so callers can project forward-kinematics points).
        progress: called with 1 after each frame is rendered (a progress bar's update).

    Returns:
        images, a list of (H, W, 3) uint8; with ``return_views`` ``(images, views, placed)``.
    """
    variants, training = _split(motions, training)
    figures = variants + training
    tints = _tints(variants, training, colors)
    times = _check_frames(frames, figures[0]) / figures[0].fps
    placed = layout(figures, spacing=spacing, align=align)
    with FigureRenderer(int(size[0]), int(size[1]), shadows=shadows) as renderer:
        images, views = _draw(renderer, placed, tints, times, azimuth, elevation, progress)
    return (images, views, placed) if return_views else images


def label(image: np.ndarray, text: str) -> np.ndarray:
    """The image (H, W, 3) uint8 with ``text`` in its top-left corner on a pale box."""
    from PIL import Image, ImageDraw, ImageFont

    pil = Image.fromarray(np.asarray(image, dtype=np.uint8))
    draw = ImageDraw.Draw(pil, "RGBA")
    px = max(10, pil.height // 18)
    try:
        font = ImageFont.load_default(size=px)
    except TypeError:  # Pillow < 10.1 has only the small bitmap font
        font = ImageFont.load_default()
    box = draw.textbbox((6, 4), text, font=font)
    draw.rectangle((box[0] - 4, box[1] - 3, box[2] + 4, box[3] + 3), fill=(255, 255, 255, 170))
    draw.text((6, 4), text, fill=(20, 20, 25, 255), font=font)
    return np.asarray(pil)


def contact_sheet(motions: Motion | Sequence[Motion], frame: int, *,
                  tile: tuple[int, int] = (320, 240), columns: int | None = None,
                  labels: Sequence[str] | None = None, training: Sequence[Motion] = (),
                  colors: Sequence[tuple[float, float, float]] | None = None,
                  azimuth: float | None = None, elevation: float = 12.0) -> np.ndarray:
    """A grid of tiles, one figure per tile at the same time, each with its own camera.

    Args:
        motions: K variants; ``training`` takes follow them (in :data:`TAKE_COLOR`).
        frame: frame index of the first figure (the others are drawn at the same time).
        tile: (width, height) of each tile in pixels.
        columns: tiles per row; None for min(N, 4).
        labels: one text per figure; None for "variant k" and the takes' names; [] for none.

    Returns:
        (rows * tile height, columns * tile width, 3) uint8; unused tiles are background.
    """
    variants, training = _split(motions, training)
    figures = variants + training
    tints = _tints(variants, training, colors)
    t = _check_frames(frame, figures[0])[:1] / figures[0].fps
    n = len(figures)
    cols = min(n, 4) if columns is None else int(columns)
    if cols < 1:
        raise VarimoError(f"columns must be at least 1; got {columns}")
    rows = -(-n // cols)
    if labels is None:
        labels = [f"variant {k + 1}" for k in range(len(variants))] + \
            [f"take {m.name}" if m.name else "take" for m in training]
    w, h = int(tile[0]), int(tile[1])
    with FigureRenderer(w, h) as renderer:
        bg = (np.array(renderer.scene.bg_color[:3]) * 255).round().astype(np.uint8)
        sheet = np.empty((rows * h, cols * w, 3), dtype=np.uint8)
        sheet[:] = bg
        for k, (m, rgb) in enumerate(zip(figures, tints, strict=True)):
            img = _draw(renderer, layout([m]), [rgb], t, azimuth, elevation)[0][0]
            if k < len(labels) and labels[k]:
                img = label(img, labels[k])
            r, c = divmod(k, cols)
            sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = img
    return sheet


def save_animation(path: str | Path, motions: Motion | Sequence[Motion], *,
                   seconds: float | None = None, fps: float | None = None,
                   size: tuple[int, int] = (640, 480), training: Sequence[Motion] = (),
                   colors: Sequence[tuple[float, float, float]] | None = None,
                   azimuth: float | None = None, elevation: float = 12.0,
                   progress: Callable[[int], None] | None = None) -> int:
    """Write an animated GIF or MP4 (by the extension) of the figures walking side by side.

    Args:
        path: ``.gif`` or ``.mp4`` (MP4 needs the imageio-ffmpeg package).
        seconds: length; None for the first figure's duration, at most 10 s.
        fps: frames per second of the file; None for 25 (GIF timing is in 1/100 s) or 30 (MP4).
        size: (width, height); MP4 sizes are rounded up to even numbers (H.264 needs them).
        progress: called with 1 after each frame is rendered.

    Returns:
        the number of frames written. A GIF writer may merge identical consecutive frames.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in (".gif", ".mp4"):
        raise VarimoError(f"{path}: animations are written as .gif or .mp4, not {ext or '(none)'}")
    variants, training = _split(motions, training)
    first = (variants + training)[0]
    fps = (25.0 if ext == ".gif" else 30.0) if fps is None else float(fps)
    if not (np.isfinite(fps) and 1.0 <= fps <= 120.0):
        raise VarimoError(f"fps must be between 1 and 120; got {fps}")
    seconds = min(first.duration, 10.0) if seconds is None else float(seconds)
    if not (np.isfinite(seconds) and seconds > 0):
        raise VarimoError(f"seconds must be positive; got {seconds}")
    n = max(1, int(round(seconds * fps)))
    frames = np.minimum(np.round(np.arange(n) / fps * first.fps).astype(np.int64),
                        first.n_frames - 1)
    w, h = int(size[0]), int(size[1])
    if ext == ".mp4":
        w, h = w + w % 2, h + h % 2
    images = render_frames(variants, frames, size=(w, h), training=training, colors=colors,
                           azimuth=azimuth, elevation=elevation, progress=progress)
    if ext == ".gif":
        import imageio.v3 as iio

        with replacing(path) as tmp:  # complete or absent (atomic.py)
            iio.imwrite(tmp, np.stack(images), extension=".gif", duration=1000.0 / fps, loop=0)
    else:
        try:
            import imageio.v2 as iio2
            import imageio_ffmpeg  # noqa: F401
        except ImportError as exc:
            raise VarimoError("MP4 output needs imageio-ffmpeg: pip install imageio-ffmpeg; "
                              "or write a .gif") from exc
        with replacing(path) as tmp, iio2.get_writer(
                tmp, fps=fps, codec="libx264", macro_block_size=1, quality=7,
                ffmpeg_log_level="error") as writer:
            for img in images:
                writer.append_data(img)
    return n


def save_png(image: np.ndarray, path: str | Path) -> Path:
    """Write an (H, W, 3) uint8 image as PNG."""
    import imageio.v3 as iio

    path = Path(path)
    with replacing(path) as tmp:  # complete or absent (atomic.py)
        iio.imwrite(tmp, np.asarray(image, dtype=np.uint8), extension=".png")
    return path
