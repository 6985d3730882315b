"""Headless previews: real takes rendered with pyrender, checked against forward kinematics.

The figure is told from the floor and the sky by colour: the variant palette is saturated while
the floor, the sky and the shadows are near-grey (HSV saturation under 0.1), so a saturation
threshold of 0.3 separates them with margin on both sides, whatever the shading.
"""

from __future__ import annotations

import importlib.util
import os

import numpy as np
import pytest

from tests.conftest import mocap_path
from varimo.runtime.errors import VarimoError

render = pytest.importorskip("varimo.exporters.render")


@pytest.fixture(scope="module")
def gl():
    """Skips (fails under CI=true, which installs the packages) when no GL platform renders."""
    if importlib.util.find_spec("pyrender") is None:  # not importorskip: no import before
        pytest.skip("pyrender is not installed (pip install 'varimo[preview]')")  # the probe
    try:
        return render.gl_platform()
    except VarimoError as exc:
        if os.environ.get("CI"):
            pytest.fail(f"CI must render previews: {exc}")
        pytest.skip(f"no headless OpenGL platform: {exc}")


@pytest.fixture(scope="module")
def walk():
    from varimo.trainer.takes import load_take

    return load_take(mocap_path("cmu-daz-bvh", "07", "07_01.bvh"))


@pytest.fixture(scope="module")
def walk2():
    from varimo.trainer.takes import load_take

    return load_take(mocap_path("cmu-daz-bvh", "07", "07_12.bvh"))


def saturated(img: np.ndarray, threshold: float = 0.3) -> np.ndarray:
    """Boolean (H, W): pixels whose HSV saturation exceeds ``threshold``."""
    x = img.astype(float)
    mx, mn = x.max(axis=-1), x.min(axis=-1)
    return (mx - mn) > threshold * np.maximum(mx, 1.0)


def warm(img: np.ndarray, levels: int = 15) -> np.ndarray:
    """Boolean (H, W): pixels whose red exceeds their blue by ``levels``."""
    return img[..., 0].astype(int) - img[..., 2].astype(int) >= levels


def near(mask: np.ndarray, px: np.ndarray, radius: int = 4) -> int:
    """Number of mask pixels within ``radius`` pixels (a square) of pixel ``px`` (col, row)."""
    c, r = int(round(px[0])), int(round(px[1]))
    h, w = mask.shape
    if not (0 <= c < w and 0 <= r < h):
        return 0
    return int(mask[max(r - radius, 0):min(r + radius + 1, h),
                    max(c - radius, 0):min(c + radius + 1, w)].sum())


# --- pure geometry: no GL needed -------------------------------------------------------------

def test_look_at_is_a_rigid_pose_looking_at_the_target():
    pose = render.look_at([3.0, 2.0, 4.0], [0.0, 1.0, 0.0])
    r = pose[:3, :3]
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)  # orthonormal to rounding
    assert np.linalg.det(r) == pytest.approx(1.0)
    forward = -r[:, 2]
    to_target = np.array([-3.0, -1.0, -4.0]) / np.sqrt(26.0)
    np.testing.assert_allclose(forward, to_target, atol=1e-12)
    assert r[1, 1] > 0  # screen up has a positive world-y component


def test_view_projects_the_target_to_the_centre_and_up_to_smaller_rows():
    pose = render.look_at([0.0, 1.0, 5.0], [0.0, 1.0, 0.0])
    proj = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, -1.0, -0.1], [0, 0, -1.0, 0]])
    view = render.View(pose=pose, projection=proj, width=200, height=100)
    px = view.project(np.array([[0.0, 1.0, 0.0], [0.0, 2.0, 0.0], [1.0, 1.0, 0.0],
                                [0.0, 1.0, 10.0]]))
    np.testing.assert_allclose(px[0], [100.0, 50.0], atol=1e-9)
    # naive pinhole reference: 1 m off-axis at depth 5 m with focal 1 (NDC) -> 0.2 NDC
    np.testing.assert_allclose(px[1], [100.0, 50.0 - 0.2 * 50.0], atol=1e-9)
    np.testing.assert_allclose(px[2], [100.0 + 0.2 * 100.0, 50.0], atol=1e-9)
    assert np.isnan(px[3]).all()  # behind the camera


def test_checkerboard_tiles_alternate_and_cover_the_area():
    v, f, c = render.checkerboard(np.zeros(3), half=1.0, tile=0.5, colors=((0, 0, 0), (1, 1, 1)))
    assert v.shape == (64, 3) and f.shape == (32, 3) and c.shape == (64, 3)
    assert v[:, 1].max() == 0.0 and v[:, 0].min() == -1.0 and v[:, 0].max() == 1.0
    tile_colour = c[::4, 0].reshape(4, 4)
    assert np.all(tile_colour[1:] != tile_colour[:-1]) and np.all(
        tile_colour[:, 1:] != tile_colour[:, :-1])
    # faces wind counter-clockwise seen from above: normals point +y
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert np.all(n[:, 1] > 0)


def test_explicit_platform_is_honoured(monkeypatch):
    monkeypatch.setenv("PYOPENGL_PLATFORM", "osmesa")
    render.gl_platform.cache_clear()
    try:
        assert render.gl_platform() == "osmesa"
    finally:
        render.gl_platform.cache_clear()


def test_no_platform_says_what_to_install(monkeypatch):
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.setattr(render, "_probe", lambda name: f"{name} context failed")
    render.gl_platform.cache_clear()
    try:
        with pytest.raises(VarimoError, match="libegl-mesa0.*libosmesa6") as info:
            render.gl_platform()
        assert "egl: egl context failed" in str(info.value)
    finally:
        render.gl_platform.cache_clear()


def test_layout_levels_aligns_and_spaces(walk, walk2):
    from varimo.exporters import preview
    from varimo.exporters.mesh import skin_vertices

    placed = preview.layout([walk, walk2, walk], spacing=0.8)
    for m in placed:
        low = skin_vertices(preview.body_for(m), m.skeleton, m.rotations,
                            m.root_translation)[..., 1].min()
        # levelled on every 2nd frame, so other frames may dip by a frame's motion (< 1 cm)
        assert -0.01 < low <= 1e-9
        travel = m.root_translation[-1] - m.root_translation[0]
        assert travel[2] > 1.0 and abs(travel[0]) < 0.05 * travel[2]  # walks along +z
    # 07_12 sits ~97 cm lower in its file; after levelling both hips are at walking height
    # (a brisk walk carries its hips ~10 cm lower and 07_01 climbs ~9 cm: 0.25 m separates
    # that from the 0.97 m origin offset)
    assert abs(placed[0].root_translation[:, 1].mean()
               - placed[1].root_translation[:, 1].mean()) < 0.25
    np.testing.assert_allclose(placed[2].root_translation[:, 0] - placed[0].root_translation[:, 0],
                               1.6, atol=1e-9)


# --- rendering ----------------------------------------------------------------------------

def test_rendered_figure_is_where_forward_kinematics_says(gl, walk):
    from varimo.exporters import preview
    from varimo.runtime.kinematics import forward_kinematics

    frames = [40, 200]
    images, views, placed = preview.render_frames(walk, frames, size=(320, 240),
                                                  return_views=True)
    m = placed[0]
    sk = m.skeleton
    joints = [sk.index("head"), sk.index("lFoot"), sk.index("rFoot"), sk.index("lHand")]
    for img, view, f in zip(images, views, frames, strict=True):
        assert img.shape == (240, 320, 3) and img.dtype == np.uint8
        assert img.std() > 10  # not blank
        mask = saturated(img)
        assert 1500 < mask.sum() < 0.3 * mask.size  # a figure, not the whole image
        pos, _ = forward_kinematics(sk, m.rotations[f], m.root_translation[f])
        for j in joints:
            px = view.project(pos[j])
            assert 0 <= px[0] < 320 and 0 <= px[1] < 240
            assert near(mask, px) > 0, f"no figure pixel at {sk.names[j]} (frame {f}) {px}"
        # negative controls: half a metre across the view from the head, 0.8 m from the hip,
        # still inside the image, there is no figure
        across = view.pose[:3, 0]
        for miss in (pos[sk.index("head")] + 0.5 * across, pos[0] - 0.8 * across):
            px = view.project(miss)
            assert 0 <= px[0] < 320 and 0 <= px[1] < 240
            assert near(mask, px) == 0
        # and the figure's colour is the first variant colour (orange: red > green > blue)
        mean = img[mask].astype(float).mean(axis=0)
        assert mean[0] > mean[1] > mean[2]


def test_contact_sheet_has_one_tile_per_figure(gl, walk, walk2):
    from varimo.exporters import preview

    sheet = preview.contact_sheet([walk, walk2], 60, tile=(96, 72), columns=2, training=[walk],
                                  labels=[])
    assert sheet.shape == (144, 192, 3)
    tiles = [sheet[:72, :96], sheet[:72, 96:], sheet[72:, :96], sheet[72:, 96:]]
    assert saturated(tiles[0]).sum() > 100 and saturated(tiles[1]).sum() > 100
    # the training take's muted sand colour is told from the bluish-grey floor, sky and shadows
    # (all with blue >= red) by warmth: red exceeds blue by 15 levels or more
    assert warm(tiles[2]).sum() > 100 and saturated(tiles[2]).sum() < warm(tiles[2]).sum()
    assert warm(tiles[3]).sum() == 0 and saturated(tiles[3], 0.1).sum() == 0  # unused: background
    orange, blue = (tiles[k][saturated(tiles[k])].astype(float).mean(axis=0) for k in (0, 1))
    assert orange[0] > orange[2] and blue[2] > blue[0]


def test_gif_has_the_requested_frame_count(gl, walk, tmp_path):
    import imageio.v3 as iio

    from varimo.exporters import preview

    out = tmp_path / "walk.gif"
    ticks = []  # the progress callback hears of every frame (varimo preview's bar)
    n = preview.save_animation(out, [walk, walk], seconds=0.6, fps=10, size=(96, 72),
                               progress=ticks.append)
    assert n == 6 and ticks == [1] * 6
    frames = iio.imread(out, index=None)
    assert frames.shape[:3] == (6, 72, 96)
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 0.5  # it moves


def test_mp4_has_the_requested_frame_count(gl, walk, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v2 as iio2

    from varimo.exporters import preview

    out = tmp_path / "walk.mp4"
    n = preview.save_animation(out, walk, seconds=0.5, fps=10, size=(95, 71))
    assert n == 5
    reader = iio2.get_reader(out)
    try:
        assert reader.count_frames() == 5
        assert reader.get_data(0).shape == (72, 96, 3)  # rounded up to even for H.264
    finally:
        reader.close()


def test_cli_writes_png_and_gif(gl, tmp_path, capsys):
    from varimo.cli import main

    take = str(mocap_path("cmu-daz-bvh", "07", "07_01.bvh"))
    assert main(["preview", take, "-o", str(tmp_path / "a.png"), "--size", "64x48"]) == 0
    import imageio.v3 as iio

    assert iio.imread(tmp_path / "a.png").shape == (48, 64, 3)
    assert main(["preview", take, "-o", str(tmp_path / "a.gif"), "--size", "48x32",
                 "--seconds", "0.2", "--fps", "10"]) == 0
    assert iio.imread(tmp_path / "a.gif", index=None).shape[0] == 2
    assert "wrote" in capsys.readouterr().out


def test_cli_errors_are_one_clear_line(tmp_path, capsys):
    from varimo.cli import main

    take = str(mocap_path("cmu-daz-bvh", "07", "07_01.bvh"))
    assert main(["preview", take, "-o", str(tmp_path / "a.jpg")]) == 2
    assert "must end in .png, .gif or .mp4" in capsys.readouterr().err
    assert main(["preview", take, "-o", str(tmp_path / "a.png"), "--size", "big"]) == 2
    assert "--size must look like 640x480" in capsys.readouterr().err
    assert main(["preview", str(tmp_path / "none.npz"), "-o", str(tmp_path / "a.png")]) == 2
    assert "no such model file" in capsys.readouterr().err


def test_model_branch_uses_runtime_load(monkeypatch, tmp_path, walk):
    """The model branch against the documented API, with a stand-in model."""
    import varimo.runtime as rt
    from varimo.commands import preview as cmd

    class Model:
        skeleton = walk.skeleton
        fps = 120.0

        def sample(self, n_variants, n_frames, seed=0):
            rng = np.random.default_rng(seed)
            start = rng.integers(0, walk.n_frames - n_frames, n_variants)
            root = np.stack([walk.root_translation[s:s + n_frames] for s in start])
            rot = np.stack([walk.rotations[s:s + n_frames] for s in start])
            return root, rot

    path = tmp_path / "m.npz"
    path.write_bytes(b"")
    monkeypatch.setattr(rt, "load", lambda p: Model(), raising=False)
    motions = cmd.load_model_variants(path, 3, 0.5, seed=1)
    assert len(motions) == 3 and all(m.n_frames == 60 for m in motions)
    assert motions[0].skeleton is walk.skeleton and motions[0].fps == 120.0
    monkeypatch.delattr(rt, "load")
    if cmd._runtime_load() is None:
        with pytest.raises(VarimoError, match="varimo.runtime.load is missing"):
            cmd.load_model_variants(path, 3, 0.5, seed=1)
