"""Headless OpenGL rendering of capsule figures on a checkerboard floor, through pyrender.

This module owns everything that touches OpenGL: choosing the platform, importing pyrender, the
scene (floor, lights, camera) and drawing posed bodies. What to draw and where (layout, colours,
camera track) is decided by :mod:`varimo.exporters.preview`.

Platform choice (no GPU, no display needed; Mesa's llvmpipe renders on the CPU):

- an explicit ``PYOPENGL_PLATFORM`` is honoured as it is;
- otherwise EGL is tried first, then OSMesa, each in a short-lived subprocess (PyOpenGL binds its
  platform once per process, at its first import, so a failed try cannot be undone in-process);
  pyrender reads the variable when an ``OffscreenRenderer`` is made, and its EGL backend rebinds
  PyOpenGL, so this works even when pyrender was imported first;
- when neither works a :class:`VarimoError` says which packages to install.

pyrender quirks handled here:

- pyrender 0.1.45 pins PyOpenGL 3.1.0, whose OSMesa binding lacks ``OSMesaCreateContextAttribs``
  (OSMesa needs PyOpenGL >= 3.1.4); EGL works with 3.1.0.
- pyrender's ``Mesh.bounds`` uses ``np.infty``, removed in NumPy 2: the alias is restored (to
  ``np.inf``) before pyrender is imported.
- ``OffscreenRenderer`` holds a GL context: :class:`FigureRenderer` deletes it in ``close()``.

Letters: F frames, V vertices, T triangles, N figures.
"""

from __future__ import annotations

import functools
import importlib.util
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from varimo.runtime.errors import VarimoError

PLATFORMS = ("egl", "osmesa")
INSTALL_HINT = (
    "install Mesa's EGL (Debian: apt-get install libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri) "
    "or OSMesa (apt-get install libosmesa6, and pip install 'PyOpenGL>=3.1.4'); "
    "the script .ci/install-render-deps.sh installs them"
)

_PROBE = "import sys; from varimo.exporters.render import _probe_main; _probe_main(sys.argv[1])"


def _probe_main(platform: str) -> None:
    """Body of the probe subprocess: import pyrender the way previews do and draw 8x8 pixels."""
    os.environ["PYOPENGL_PLATFORM"] = platform
    pr = _import_pyrender_module()
    r = pr.OffscreenRenderer(8, 8)
    s = pr.Scene()
    s.add(pr.PerspectiveCamera(yfov=1.0))
    r.render(s)
    r.delete()


def _probe(platform: str) -> str | None:
    """None when pyrender can render with ``platform`` in a fresh process, else the error line."""
    try:
        # run from a neutral folder: from a source checkout the working directory would
        # shadow an installed varimo on sys.path
        out = subprocess.run([sys.executable, "-c", _PROBE, platform], capture_output=True,
                             cwd=tempfile.gettempdir(),
                             text=True, timeout=120, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return str(exc)
    if out.returncode == 0:
        return None
    lines = [ln for ln in out.stderr.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else f"exit code {out.returncode}"


@functools.lru_cache(maxsize=1)
def gl_platform() -> str:
    """The PyOpenGL platform to render with: ``PYOPENGL_PLATFORM`` if set, else the first of
    EGL and OSMesa that renders. Raises :class:`VarimoError` (what to install) when none does."""
    explicit = os.environ.get("PYOPENGL_PLATFORM", "").strip()
    if explicit:
        return explicit
    errors = []
    for name in PLATFORMS:
        err = _probe(name)
        if err is None:
            return name
        errors.append(f"{name}: {err}")
    raise VarimoError("no headless OpenGL platform works (" + "; ".join(errors) + "); "
                      + INSTALL_HINT)


class _NoViewer:
    """Stands in for ``pyrender.Viewer``, which headless previews never open."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        raise VarimoError("pyrender's interactive Viewer is disabled by varimo's headless renderer "
                          "(import pyrender before varimo.exporters.render to use it)")


def _import_pyrender_module() -> ModuleType:
    """Import pyrender for offscreen use (``PYOPENGL_PLATFORM`` must already be set).

    - ``np.infty``: pyrender 0.1.45's mesh bounds use it and NumPy 2 removed it; the alias is put
      back (``np.inf``) when missing.
    - ``pyrender/__init__`` imports its interactive Viewer, a pyglet window class; importing
      pyglet's window system loads X11 libraries (libXrender ...) that a headless machine lacks.
      Unless pyrender is already imported, a placeholder module takes ``pyrender.viewer``'s place.
    """
    if not hasattr(np, "infty"):  # setattr, so that ruff's NumPy 2 fix (NPY201) leaves it alone
        setattr(np, "infty", np.inf)  # noqa: B010
    if "pyrender" not in sys.modules and "pyrender.viewer" not in sys.modules:
        stub = ModuleType("pyrender.viewer")
        stub.Viewer = _NoViewer  # type: ignore[attr-defined]
        sys.modules["pyrender.viewer"] = stub
    import pyrender

    return pyrender


@functools.lru_cache(maxsize=1)
def import_pyrender() -> ModuleType:
    """pyrender, imported after choosing the platform (see the module docstring)."""
    if importlib.util.find_spec("pyrender") is None:  # tell a missing package from a GL problem
        raise VarimoError("previews need pyrender: pip install 'varimo[preview]'")
    os.environ["PYOPENGL_PLATFORM"] = gl_platform()
    return _import_pyrender_module()


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """Camera-to-world pose (4, 4) at ``eye`` looking at ``target`` (OpenGL: camera looks down -z,
    +y up on screen)."""
    eye = np.asarray(eye, dtype=float)
    up = np.array([0.0, 1.0, 0.0]) if up is None else np.asarray(up, dtype=float)
    back = eye - np.asarray(target, dtype=float)
    back /= np.linalg.norm(back)
    right = np.cross(up, back)
    if np.linalg.norm(right) < 1e-9:  # looking straight down or up
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, np.cross(back, right), back, eye
    return pose


@dataclass(frozen=True)
class View:
    """One frame's camera: ``pose`` camera-to-world (4, 4), ``projection`` (4, 4) (OpenGL clip
    space), image ``width`` x ``height`` pixels."""

    pose: np.ndarray
    projection: np.ndarray
    width: int
    height: int

    @property
    def view_matrix(self) -> np.ndarray:
        """World-to-camera (4, 4)."""
        return np.linalg.inv(self.pose)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates ``[..., 2]`` (column, row; row 0 at the top) of world ``[..., 3]``
        points; points behind the camera get NaN."""
        p = np.asarray(points, dtype=float)
        h = np.concatenate([p, np.ones(p.shape[:-1] + (1,))], axis=-1)
        clip = h @ (self.projection @ self.view_matrix).T
        w = clip[..., 3:4]
        ndc = np.where(w > 1e-9, clip[..., :2] / np.where(w > 1e-9, w, 1.0), np.nan)
        col = (ndc[..., 0] + 1.0) * 0.5 * self.width
        row = (1.0 - ndc[..., 1]) * 0.5 * self.height
        return np.stack([col, row], axis=-1)


def checkerboard(center: np.ndarray, half: float, tile: float,
                 colors: tuple[tuple[float, float, float], tuple[float, float, float]]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A floor at y=0: square tiles of side ``tile`` covering ``center +- half`` (x, z).

    Returns vertices (V, 3), faces (T, 3) counter-clockwise seen from above, vertex colours (V, 3);
    each tile has its own four vertices so its colour does not bleed into its neighbours.
    """
    n = max(1, int(np.ceil(2 * half / tile)))
    x0 = np.floor((center[0] - half) / tile) * tile
    z0 = np.floor((center[2] - half) / tile) * tile
    i, k = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    i, k = i.ravel(), k.ravel()
    corners = np.array([[0, 0], [0, 1], [1, 1], [1, 0]], dtype=float)  # (x, z) steps
    xs = x0 + (i[:, None] + corners[None, :, 0]) * tile
    zs = z0 + (k[:, None] + corners[None, :, 1]) * tile
    verts = np.stack([xs, np.zeros_like(xs), zs], axis=-1).reshape(-1, 3)
    base = 4 * np.arange(i.size)[:, None]
    faces = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]], axis=0)
    parity = ((np.floor(x0 / tile).astype(int) + i + np.floor(z0 / tile).astype(int) + k) % 2)
    col = np.asarray(colors, dtype=float)[np.repeat(parity, 4)]
    return verts, faces.astype(np.int64), col


class FigureRenderer:
    """An offscreen renderer with a lit floor; draws posed bodies under a moving camera.

    Args:
        width, height: image size in pixels.
        yfov: vertical field of view, radians.
        background: RGB in [0, 1].
        shadows: draw each figure's shadow from the key light on the floor.
    """

    def __init__(self, width: int, height: int, yfov: float = np.radians(40.0),
                 background: tuple[float, float, float] = (0.86, 0.89, 0.93),
                 shadows: bool = True) -> None:
        if int(width) < 8 or int(height) < 8 or int(width) > 8192 or int(height) > 8192:
            raise VarimoError(f"image size must be 8 to 8192 pixels a side; got {width}x{height}")
        self.pyrender = pr = import_pyrender()
        self.width, self.height, self.shadows = int(width), int(height), bool(shadows)
        self.scene = pr.Scene(bg_color=[*background, 1.0], ambient_light=[0.30, 0.30, 0.32])
        self.camera = pr.PerspectiveCamera(yfov=float(yfov), znear=0.05, zfar=200.0)
        self.camera_node = self.scene.add(self.camera, pose=np.eye(4))
        key = pr.DirectionalLight(color=np.ones(3), intensity=2.4)
        fill = pr.DirectionalLight(color=np.array([0.85, 0.9, 1.0]), intensity=0.8)
        self.key_node = self.scene.add(key, pose=look_at([1.5, 4.0, 2.5], [0.0, 0.0, 0.0]))
        self.fill_node = self.scene.add(fill, pose=look_at([-3.0, 2.0, -1.0], [0.0, 0.0, 0.0]))
        self.floor_node = None
        self.figure_nodes: list = []
        try:
            self.renderer = pr.OffscreenRenderer(self.width, self.height)
        except Exception as exc:  # context creation fails with many exception types
            raise VarimoError(f"could not create an OpenGL context with PYOPENGL_PLATFORM="
                              f"{os.environ.get('PYOPENGL_PLATFORM', '')!r}: "
                              f"{type(exc).__name__}: {exc}; {INSTALL_HINT}") from exc

    def set_floor(self, center: np.ndarray, half: float, tile: float = 0.5,
                  colors: tuple = ((0.50, 0.50, 0.52), (0.64, 0.64, 0.66))) -> None:
        """Put a checkerboard floor (y=0) around ``center`` (3,), ``half`` metres each way."""
        pr = self.pyrender
        if self.floor_node is not None:
            self.scene.remove_node(self.floor_node)
        v, f, c = checkerboard(np.asarray(center, dtype=float), half, tile, colors)
        normals = np.tile([0.0, 1.0, 0.0], (v.shape[0], 1))
        mat = pr.MetallicRoughnessMaterial(baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=0.0,
                                           roughnessFactor=0.95)
        prim = pr.Primitive(positions=v, normals=normals, indices=f, color_0=c, material=mat)
        self.floor_node = self.scene.add(pr.Mesh([prim]))

    def set_lights_around(self, target: np.ndarray) -> None:
        """Aim the lights at ``target`` (3,) so the shadow map covers the figures."""
        t = np.asarray(target, dtype=float)
        self.scene.set_pose(self.key_node, look_at(t + [1.5, 4.0, 2.5], t))
        self.scene.set_pose(self.fill_node, look_at(t + [-3.0, 2.0, -1.0], t))

    def _shadow(self, verts: np.ndarray, faces: np.ndarray):
        """A planar shadow of a body: its vertices (V, 3) pushed along the key light's direction
        onto the floor (a hair above y=0, so that it is drawn over the floor), as a dark mesh.

        Far cheaper on a software renderer than pyrender's shadow maps, which draw every mesh,
        the floor included, into a 2048 x 2048 depth texture per directional light.
        """
        pr = self.pyrender
        d = -self.scene.get_pose(self.key_node)[:3, 2]  # travel direction of the light, d_y < 0
        lift = 0.002
        t = (verts[:, 1] - lift) / max(-d[1], 1e-3)
        flat = verts + t[:, None] * d[None, :]
        flat[:, 1] = lift
        normals = np.tile(np.array([0.0, 1.0, 0.0], dtype=np.float32), (verts.shape[0], 1))
        mat = pr.MetallicRoughnessMaterial(baseColorFactor=[0.16, 0.16, 0.17, 1.0],
                                           metallicFactor=0.0, roughnessFactor=1.0)
        return pr.Mesh([pr.Primitive(positions=flat.astype(np.float32), normals=normals,
                                     indices=faces, material=mat)])

    def render(self, bodies: list[tuple[np.ndarray, np.ndarray, np.ndarray,
                                        tuple[float, float, float]]],
               camera_pose: np.ndarray) -> tuple[np.ndarray, View]:
        """Draw posed bodies, each ``(vertices (V,3), normals (V,3), faces (T,3), rgb)``.

        Returns the image (H, W, 3) uint8 and the :class:`View` it was drawn with.
        """
        pr = self.pyrender
        for node in self.figure_nodes:  # pyrender frees removed meshes' buffers on the next draw
            self.scene.remove_node(node)
        self.figure_nodes = []
        for verts, norms, faces, rgb in bodies:
            verts = np.asarray(verts, dtype=float)
            faces = np.asarray(faces)
            mat = pr.MetallicRoughnessMaterial(baseColorFactor=[*rgb, 1.0], metallicFactor=0.0,
                                               roughnessFactor=0.6)
            prim = pr.Primitive(positions=verts.astype(np.float32),
                                normals=np.asarray(norms, dtype=np.float32),
                                indices=faces, material=mat)
            self.figure_nodes.append(self.scene.add(pr.Mesh([prim])))
            if self.shadows:
                self.figure_nodes.append(self.scene.add(self._shadow(verts, faces)))
        self.scene.set_pose(self.camera_node, np.asarray(camera_pose, dtype=float))
        color, _ = self.renderer.render(self.scene)
        view = View(pose=np.array(camera_pose, dtype=float),
                    projection=self.camera.get_projection_matrix(self.width, self.height),
                    width=self.width, height=self.height)
        return np.ascontiguousarray(color[..., :3]), view

    def close(self) -> None:
        """Release the GL context (safe to call twice)."""
        if getattr(self, "renderer", None) is not None:
            self.renderer.delete()
            self.renderer = None

    def __enter__(self) -> FigureRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
