"""Frame reader: formats, bit depths, stacks, listing, layouts, bad files, real frames."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from photoelastic.io.decode import FrameError, count_pages, natural_key, read_image
from photoelastic.io.frames import Frame, FrameRef, load_frame
from photoelastic.io.listing import _safe_name, iter_frames, list_frames

H, W = 24, 32
SCALE = {np.uint8: 255.0, np.uint16: 65535.0, np.float32: 1.0}


# --------------------------------------------------------------------------------
# writers (test images are made on the fly; nothing binary is committed)
# --------------------------------------------------------------------------------

def random_image(dtype, colour: bool, seed: int = 0) -> np.ndarray:
    """(H, W) or (H, W, 3) RGB array covering the dtype's range."""
    rng = np.random.default_rng(seed)
    shape = (H, W, 3) if colour else (H, W)
    if dtype is np.float32:
        return rng.uniform(-0.25, 1.25, shape).astype(np.float32)  # floats are kept as given
    hi = np.iinfo(dtype).max
    img = rng.integers(0, hi, shape, endpoint=True).astype(dtype)
    img.flat[0], img.flat[-1] = 0, hi  # the extremes must map to exactly 0 and 1
    return img


def smooth_image(colour: bool) -> np.ndarray:
    """8-bit gradients of at most 2.5 levels/px: content JPEG represents well."""
    y, x = np.mgrid[0:H, 0:W]
    if colour:
        img = np.dstack([40 + 60 * x / W, 30 + 60 * y / H, 200 - 60 * (x + y) / (W + H)])
    else:
        img = 40 + 60 * x / W + 30 * y / H
    return img.round().astype(np.uint8)


def _bgr(img: np.ndarray) -> np.ndarray:
    if img.ndim == 3 and img.shape[2] >= 3:
        order = [2, 1, 0] + list(range(3, img.shape[2]))
        return np.ascontiguousarray(img[:, :, order])
    return img


def write(path: Path, img: np.ndarray, writer: str) -> Path:
    """Write an RGB(A) or grey array with one of the writers under test."""
    if writer == "tifffile":
        colour = img.ndim == 3 and img.shape[-1] in (3, 4)
        tifffile.imwrite(path, img, photometric="rgb" if colour else "minisblack")
    elif writer == "jpeg":
        assert cv2.imwrite(str(path), _bgr(img), [cv2.IMWRITE_JPEG_QUALITY, 95])
    else:  # "png", "cv2-tiff" (OpenCV writes LZW TIFFs, which tifffile cannot decode alone)
        assert cv2.imwrite(str(path), _bgr(img))
    return path


# (format writer, file suffix, dtype): every format x bit depth it can hold
LOSSLESS = [
    ("png", ".png", np.uint8), ("png", ".png", np.uint16),
    ("tifffile", ".tif", np.uint8), ("tifffile", ".tif", np.uint16),
    ("tifffile", ".tif", np.float32),
    ("cv2-tiff", ".tiff", np.uint8), ("cv2-tiff", ".tiff", np.uint16),
    ("cv2-tiff", ".tiff", np.float32),
]


def expected_float(img: np.ndarray) -> np.ndarray:
    """The documented mapping, computed independently in float64 then rounded once."""
    return (img.astype(np.float64) / SCALE[img.dtype.type]).astype(np.float32)


def one_ref(path: Path, **kw) -> FrameRef:
    refs = list_frames([path], **kw)
    assert len(refs) == 1
    return refs[0]


# --------------------------------------------------------------------------------
# formats x bit depths x grey / colour
# --------------------------------------------------------------------------------

@pytest.mark.parametrize("colour", [False, True], ids=["grey", "colour"])
@pytest.mark.parametrize("writer,suffix,dtype", LOSSLESS,
                         ids=[f"{w}-{np.dtype(d).name}" for w, _, d in LOSSLESS])
def test_lossless_round_trip_is_exact(tmp_path, writer, suffix, dtype, colour):
    img = random_image(dtype, colour)
    path = write(tmp_path / f"img{suffix}", img, writer)

    native = read_image(path)
    assert native.dtype == dtype
    np.testing.assert_array_equal(native, img)  # RGB order, not OpenCV's BGR

    want = expected_float(img)
    if colour:
        frame = load_frame(one_ref(path), layout="channels", particle_channel="red",
                           fringe_channel="blue")
        np.testing.assert_array_equal(frame.particle, want[:, :, 0])
        np.testing.assert_array_equal(frame.fringe, want[:, :, 2])
    else:
        frame = load_frame(one_ref(path), layout="single")
        np.testing.assert_array_equal(frame.particle, want)
        assert frame.fringe is frame.particle
    assert frame.particle.dtype == np.float32 and frame.particle.shape == (H, W)
    assert frame.meta["dtype"] == np.dtype(dtype).name
    assert frame.meta["bit_depth"] == np.dtype(dtype).itemsize * 8
    assert frame.meta["shape"] == list(img.shape)
    assert frame.meta["channels"] == (3 if colour else 1)
    assert frame.meta["has_nonfinite"] is False


@pytest.mark.parametrize("colour", [False, True], ids=["grey", "colour"])
def test_jpeg_round_trip_is_close(tmp_path, colour):
    img = smooth_image(colour)
    path = write(tmp_path / "img.jpg", img, "jpeg")
    native = read_image(path)
    assert native.dtype == np.uint8 and native.shape == img.shape
    err = np.abs(native.astype(int) - img)
    # JPEG is lossy: DCT quantisation (quality 95) and YCbCr rounding cost ~1 grey level
    # on smooth grey content; colour adds 4:2:0 chroma subsampling (2x2 chroma averages
    # on <= 2.5 levels/px gradients: about one gradient step). Mean stays below one level.
    assert err.max() <= (4 if colour else 2)
    assert err.mean() < 1.0
    frame = load_frame(one_ref(path), layout="single")
    assert frame.meta["format"] == "jpeg" and frame.meta["bit_depth"] == 8


JPEG_VARIANTS = {
    "baseline": [],
    "progressive": [cv2.IMWRITE_JPEG_PROGRESSIVE, 1],  # several scans, tables between them
    "restarts": [cv2.IMWRITE_JPEG_RST_INTERVAL, 1],  # RSTn markers inside the scan data
    "optimized": [cv2.IMWRITE_JPEG_OPTIMIZE, 1],
}


@pytest.mark.parametrize("variant", sorted(JPEG_VARIANTS) + ["trailer", "exif-thumbnail"])
def test_jpeg_structure_variants_read(tmp_path, variant):
    img = smooth_image(True)
    path = tmp_path / f"{variant}.jpg"
    if variant == "exif-thumbnail":  # a second SOI..EOI inside APP1 must not end the walk
        thumb = tmp_path / "thumb.jpg"
        assert cv2.imwrite(str(thumb), _bgr(img[:8, :8]))
        t = thumb.read_bytes()
        app1 = b"Exif\x00\x00" + t
        assert cv2.imwrite(str(path), _bgr(img))
        body = path.read_bytes()
        path.write_bytes(body[:2] + b"\xff\xe1" + (len(app1) + 2).to_bytes(2, "big") + app1
                         + body[2:])
    else:
        params = [cv2.IMWRITE_JPEG_QUALITY, 95] + JPEG_VARIANTS.get(variant, [])
        assert cv2.imwrite(str(path), _bgr(img), params)
        if variant == "trailer":  # data appended after EOI (e.g. camera motion photos)
            path.write_bytes(path.read_bytes() + b"MOTION-PHOTO-TRAILER" * 10)
    native = read_image(path)
    assert native.shape == img.shape
    assert np.abs(native.astype(int) - img).mean() < 1.0  # as in the JPEG round trip
    cut = tmp_path / f"cut_{variant}.jpg"
    # keep 3/4 of the file; with a trailer, drop it and the last 100 bytes of the JPEG
    cut.write_bytes(path.read_bytes()[: path.stat().st_size * 3 // 4]
                    if variant != "trailer" else path.read_bytes()[:-(200 + 100)])
    with pytest.raises(FrameError, match="truncated"):
        read_image(cut)


@pytest.mark.parametrize("writer,suffix", [("png", ".png"), ("jpeg", ".jpg"),
                                           ("tifffile", ".tif"), ("cv2-tiff", ".tiff")])
@pytest.mark.parametrize("pure", ["red", "green", "blue"])
def test_channel_names_follow_rgb(tmp_path, writer, suffix, pure):
    img = np.zeros((H, W, 3), np.uint8)
    img[:, :, ["red", "green", "blue"].index(pure)] = 255
    path = write(tmp_path / f"pure{suffix}", img, writer)
    others = [c for c in ("red", "green", "blue") if c != pure]
    frame = load_frame(one_ref(path), layout="channels", particle_channel=pure,
                       fringe_channel=others[0])
    # JPEG's colour conversion of a saturated primary is off by at most 1-2 levels
    tol = 2.5 / 255 if writer == "jpeg" else 0.0
    np.testing.assert_allclose(frame.particle, 1.0, atol=tol)
    np.testing.assert_allclose(frame.fringe, 0.0, atol=tol)


def test_alpha_is_ignored(tmp_path):
    rgb = random_image(np.uint8, True, seed=1)
    alpha = np.full((H, W, 1), 7, np.uint8)
    rgba = np.concatenate([rgb, alpha], axis=2)
    png = write(tmp_path / "rgba.png", rgba, "png")
    tif = write(tmp_path / "rgba.tif", rgba, "tifffile")
    la = tmp_path / "la.png"
    Image.fromarray(np.dstack([rgb[:, :, 0], alpha[:, :, 0]]), "LA").save(la)
    np.testing.assert_array_equal(read_image(png), rgb)
    np.testing.assert_array_equal(read_image(tif), rgb)
    grey = read_image(la)  # OpenCV expands grey+alpha to 4 channels; it stays grey here
    assert grey.shape == (H, W)
    np.testing.assert_array_equal(grey, rgb[:, :, 0])


@pytest.mark.parametrize("mode", ["cmyk-jpeg", "palette-png", "1bit-png"])
def test_other_pillow_modes(tmp_path, mode):
    red = np.zeros((H, W, 3), np.uint8)
    red[:, : W // 2, 0] = 255
    if mode == "cmyk-jpeg":
        path = tmp_path / "cmyk.jpg"
        Image.fromarray(red).convert("CMYK").save(path, quality=95)
    elif mode == "palette-png":
        path = tmp_path / "pal.png"
        Image.fromarray(red).convert("P").save(path)
    else:
        path = tmp_path / "bits.png"
        Image.fromarray(red[:, :, 0] > 0).save(path)
    frame = load_frame(one_ref(path), layout="single")
    assert frame.meta["bit_depth"] == (1 if mode == "1bit-png" else 8)
    want = expected_float(red[:, :, 0])
    if mode != "1bit-png":
        want = want * np.float32(0.299)  # luma of pure red
    # CMYK JPEG: lossy conversion and compression, a couple of levels; PNG modes exact
    tol = 3 / 255 if mode == "cmyk-jpeg" else 1e-7
    np.testing.assert_allclose(frame.particle, want, rtol=0, atol=tol)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_float_nonfinite_kept_and_recorded(tmp_path, value):
    img = random_image(np.float32, False)
    img[3, 4] = value
    path = write(tmp_path / "f.tif", img, "tifffile")
    frame = load_frame(one_ref(path))
    assert frame.meta["has_nonfinite"] is True
    np.testing.assert_array_equal(frame.particle, img)  # NaN == NaN in assert_array_equal


def test_tiff_stack_gives_one_frame_per_page(tmp_path):
    pages = np.stack([random_image(np.uint16, False, seed=s) for s in range(3)])
    path = tmp_path / "stack.tif"
    tifffile.imwrite(path, pages, photometric="minisblack")
    assert count_pages(path) == 3
    refs = list_frames([path])
    assert [r.page for r in refs] == [0, 1, 2]
    assert [r.index for r in refs] == [0, 1, 2]
    assert [r.name for r in refs] == ["stack_p0000", "stack_p0001", "stack_p0002"]
    for ref in refs:
        frame = load_frame(ref)
        np.testing.assert_array_equal(frame.particle, expected_float(pages[ref.page]))
        assert frame.meta["page"] == ref.page
    with pytest.raises(FrameError, match="page 3 out of range"):
        read_image(path, page=3)


def test_colour_tiff_stack_pages(tmp_path):
    pages = np.stack([random_image(np.uint8, True, seed=s) for s in range(2)])
    path = tmp_path / "cstack.tif"
    tifffile.imwrite(path, pages, photometric="rgb")
    refs = list_frames([path], layout="channels")
    assert [r.page for r in refs] == [0, 1]
    frame = load_frame(refs[1], layout="channels", particle_channel="green",
                       fringe_channel="red")
    np.testing.assert_array_equal(frame.particle, expected_float(pages[1][:, :, 1]))


def test_format_is_detected_by_content_not_extension(tmp_path):
    img = random_image(np.uint8, True)
    tif_named_jpg = write(tmp_path / "Step09-0001.jpg", img, "tifffile")
    png_named_tif = write(tmp_path / "other.png", img, "png").rename(tmp_path / "other.tif")
    no_suffix = write(tmp_path / "bare.png", img, "png").rename(tmp_path / "bare")
    for path, fmt in ((tif_named_jpg, "tiff"), (png_named_tif, "png"), (no_suffix, "png")):
        np.testing.assert_array_equal(read_image(path), img)
        assert load_frame(one_ref(path), layout="channels").meta["format"] == fmt


def test_page_of_a_single_image_file(tmp_path):
    path = write(tmp_path / "a.png", random_image(np.uint8, False), "png")
    assert count_pages(path) == 1
    read_image(path, page=0)
    with pytest.raises(FrameError, match="a.png"):
        read_image(path, page=1)


# --------------------------------------------------------------------------------
# listing: sort, folders, globs, duplicates, names
# --------------------------------------------------------------------------------

def test_natural_key_orders_numbers():
    names = ["frame_10.png", "frame_2.png", "Frame_1.png", "frame_1b.png", "frame_100.png"]
    assert sorted(names, key=natural_key) == ["Frame_1.png", "frame_1b.png", "frame_2.png",
                                              "frame_10.png", "frame_100.png"]


@settings(deadline=None, derandomize=True, max_examples=60)
@given(st.integers(0, 10**6), st.integers(0, 10**6), st.sampled_from(["f_", "", "run3_t"]))
def test_natural_key_is_numeric(a, b, prefix):
    ka, kb = natural_key(f"{prefix}{a}.png"), natural_key(f"{prefix}{b}.png")
    assert (ka < kb) == (a < b) and (ka == kb) == (a == b)


def _folder_scene(root: Path) -> list[str]:
    """Images, non-images and a truth/ subfolder with its own image."""
    img = random_image(np.uint8, False)
    for n in (10, 2, 1):
        write(root / f"frame_{n}.png", img, "png")
    (root / "truth").mkdir()
    write(root / "truth" / "frame_0.png", img, "png")
    (root / "notes.txt").write_text("not an image\n")
    (root / "disks.csv").write_text("id,x,y,r\n")
    write(root / ".hidden.png", img, "png")
    return ["frame_1", "frame_2", "frame_10"]


def test_folder_lists_images_directly_inside_sorted_naturally(tmp_path):
    want = _folder_scene(tmp_path)
    refs = list_frames(tmp_path)
    assert [r.name for r in refs] == want
    assert [r.index for r in refs] == [0, 1, 2]
    assert all(r.path.parent == tmp_path and r.pair is None for r in refs)


def test_folder_lists_a_broken_image_and_it_fails_alone(tmp_path):
    _folder_scene(tmp_path)
    (tmp_path / "frame_5.png").write_bytes(b"")  # image by name, broken by content
    refs = list_frames(tmp_path)  # listing does not decode, so it does not fail
    assert [r.name for r in refs] == ["frame_1", "frame_2", "frame_5", "frame_10"]
    loaded = []
    for ref in refs:
        try:
            loaded.append(load_frame(ref).ref.name)
        except FrameError as exc:
            assert "frame_5.png" in str(exc)
    assert loaded == ["frame_1", "frame_2", "frame_10"]


def test_globs_and_duplicates(tmp_path):
    _folder_scene(tmp_path)
    assert [r.name for r in list_frames(str(tmp_path / "frame_*.png"))] == [
        "frame_1", "frame_2", "frame_10"]
    assert [r.name for r in list_frames([str(tmp_path / "frame_1?.png")])] == ["frame_10"]
    # the same file through a folder, a glob, an explicit path and a "../" detour: once
    detour = tmp_path / "truth" / ".." / "frame_2.png"
    refs = list_frames([tmp_path, str(tmp_path / "*.png"), tmp_path / "frame_2.png", detour])
    assert [r.name for r in refs] == ["frame_1", "frame_2", "frame_10"]
    # a recursive glob reaches truth/ only because the user asked for it
    assert len(list_frames(str(tmp_path / "**" / "frame_*.png"))) == 4


@pytest.mark.parametrize("what", ["missing file", "missing folder", "empty glob", "empty folder"])
def test_input_matching_nothing_is_named(tmp_path, what):
    target = {"missing file": tmp_path / "nope.png", "missing folder": tmp_path / "nodir",
              "empty glob": tmp_path / "zz_*.png", "empty folder": tmp_path / "empty"}[what]
    if what == "empty folder":
        target.mkdir()
        (target / "readme.txt").write_text("x")
    with pytest.raises(FrameError) as info:
        list_frames([str(target)])
    msg = str(info.value)
    assert target.name in msg and "\n" not in msg


def test_names_are_unique_and_safe(tmp_path):
    img = random_image(np.uint8, False)
    for sub in ("run_a", "run_b"):
        (tmp_path / sub).mkdir()
        write(tmp_path / sub / "img.png", img, "png")
    write(tmp_path / "run_a" / "img.tif", img, "tifffile")  # same stem, same folder
    write(tmp_path / "my frame (1).png", img, "png")
    refs = list_frames([tmp_path / "run_a", tmp_path / "run_b", tmp_path / "my frame (1).png"])
    names = [r.name for r in refs]
    assert len(set(n.casefold() for n in names)) == len(names)
    assert all(os.sep not in n and "/" not in n and "\\" not in n and n for n in names)
    assert "my_frame_1" in names
    by_path = {(r.path.parent.name, r.path.name): r.name for r in refs}
    # two stems in one folder cannot be told apart by the folder: numeric suffix
    assert {by_path[("run_a", "img.png")], by_path[("run_a", "img.tif")]} == {"img", "img_2"}
    assert by_path[("run_b", "img.png")] == "img_3"


@settings(deadline=None, derandomize=True, max_examples=100)
@given(st.text(max_size=40))
def test_safe_name_is_a_plain_folder_name(text):
    name = _safe_name(text)
    assert name and name not in (".", "..") and not name.startswith(".")
    assert not any(c in name for c in '/\\:*?"<>|') and name.isprintable()
    assert " " not in name and not name.endswith(".")


def test_safe_name_keeps_readable_names():
    assert _safe_name("Step09-0001") == "Step09-0001"
    assert _safe_name("my frame (1)") == "my_frame_1"
    assert _safe_name("é_ü.2") == "é_ü.2"
    assert _safe_name("../..") == "frame"


def test_names_use_parent_folder_when_it_separates(tmp_path):
    img = random_image(np.uint8, False)
    for sub in ("run_a", "run_b"):
        (tmp_path / sub).mkdir()
        write(tmp_path / sub / "img.png", img, "png")
    names = [r.name for r in list_frames([tmp_path / "run_a", tmp_path / "run_b"])]
    assert names == ["run_a_img", "run_b_img"]


# --------------------------------------------------------------------------------
# layouts
# --------------------------------------------------------------------------------

def test_single_layout_converts_colour_to_luma(tmp_path):
    img = random_image(np.uint16, True, seed=3)
    path = write(tmp_path / "c.png", img, "png")
    frame = load_frame(one_ref(path), layout="single")
    f = img.astype(np.float64) / 65535
    want = 0.299 * f[:, :, 0] + 0.587 * f[:, :, 1] + 0.114 * f[:, :, 2]
    # float32 weighted sum of values <= 1: a few ulp of 1.0 (1.2e-7 each)
    np.testing.assert_allclose(frame.particle, want, rtol=0, atol=5e-7)
    assert frame.fringe is frame.particle


@pytest.mark.parametrize("crosstalk", [0.0, 0.25, 1.0])
@pytest.mark.parametrize("particle_channel,fringe_channel",
                         [("red", "green"), ("blue", "red"), ("green", "grey")])
def test_channels_layout_with_crosstalk(tmp_path, crosstalk, particle_channel, fringe_channel):
    img = random_image(np.uint8, True, seed=4)
    img[0, 0] = 0
    img[0, 0, ["red", "green", "blue"].index(particle_channel)] = 255  # a pixel to clip
    path = write(tmp_path / "c.png", img, "png")
    frame = load_frame(one_ref(path), layout="channels", particle_channel=particle_channel,
                       fringe_channel=fringe_channel, crosstalk=crosstalk)
    f = img.astype(np.float64) / 255
    chans = {"red": f[:, :, 0], "green": f[:, :, 1], "blue": f[:, :, 2],
             "grey": 0.299 * f[:, :, 0] + 0.587 * f[:, :, 1] + 0.114 * f[:, :, 2]}
    particle = chans[particle_channel]
    fringe = chans[fringe_channel] - crosstalk * particle
    if crosstalk > 0:
        fringe = np.maximum(fringe, 0.0)
        # the planted pixel is clipped (its luma, 0.587 for pure green, survives 0.25)
        assert fringe[0, 0] == 0 or (fringe_channel == "grey" and crosstalk < 0.587)
    # float32 arithmetic on values <= 1: a few ulp
    np.testing.assert_allclose(frame.particle, particle, rtol=0, atol=5e-7)
    np.testing.assert_allclose(frame.fringe, fringe, rtol=0, atol=5e-7)
    assert frame.fringe.min() >= 0.0


def test_channels_layout_rejects_grey_image(tmp_path):
    path = write(tmp_path / "grey_frame.png", random_image(np.uint8, False), "png")
    with pytest.raises(FrameError, match="grey_frame.png") as info:
        load_frame(one_ref(path), layout="channels")
    assert "colour" in str(info.value) and "\n" not in str(info.value)


def _paired_scene(root: Path) -> dict[str, np.ndarray]:
    imgs = {}
    for k, stem in enumerate(["a_unpol", "a_pol", "b_unpol", "b_pol", "c_pol"]):
        imgs[stem] = random_image(np.uint8, stem.startswith("b"), seed=10 + k)
        write(root / f"{stem}.png", imgs[stem], "png")
    return imgs


def test_paired_layout(tmp_path, caplog):
    imgs = _paired_scene(tmp_path)
    with caplog.at_level(logging.WARNING, logger="photoelastic.frames"):
        refs = list_frames(tmp_path, layout="paired")
    assert [r.path.name for r in refs] == ["a_unpol.png", "b_unpol.png"]
    assert [r.pair.name for r in refs] == ["a_pol.png", "b_pol.png"]
    assert any("c_pol.png" in rec.getMessage() for rec in caplog.records)
    a = load_frame(refs[0], layout="paired")
    np.testing.assert_array_equal(a.particle, expected_float(imgs["a_unpol"]))
    np.testing.assert_array_equal(a.fringe, expected_float(imgs["a_pol"]))
    assert a.meta["fringe_source"]["channels"] == 1
    b = load_frame(refs[1], layout="paired")  # colour pair: each side to luma
    f = imgs["b_pol"].astype(np.float64) / 255
    np.testing.assert_allclose(b.fringe, f @ [0.299, 0.587, 0.114], rtol=0, atol=5e-7)


def test_paired_layout_finds_partner_outside_the_inputs(tmp_path):
    _paired_scene(tmp_path)
    refs = list_frames(str(tmp_path / "*_unpol.png"), layout="paired",
                       particle_token="_unpol", fringe_token="_pol")
    assert [r.pair.name for r in refs] == ["a_pol.png", "b_pol.png"]


def test_paired_layout_missing_partner_fails_its_own_frame(tmp_path):
    _paired_scene(tmp_path)
    write(tmp_path / "d_unpol.png", random_image(np.uint8, False), "png")
    refs = list_frames(tmp_path, layout="paired")  # the listing does not fail
    assert [r.path.name for r in refs] == ["a_unpol.png", "b_unpol.png", "d_unpol.png"]
    d = refs[2]
    assert d.pair is None and d.missing_pair == tmp_path / "d_pol.png"
    with pytest.raises(FrameError) as info:
        load_frame(d, layout="paired")
    msg = str(info.value)
    assert msg.startswith(str(tmp_path / "d_unpol.png"))
    assert "d_pol.png is missing" in msg and "\n" not in msg
    for ref in refs[:2]:  # the other frames go on
        assert load_frame(ref, layout="paired").fringe.shape == (H, W)
    # a partner removed after listing fails with the same one message
    (tmp_path / "a_pol.png").unlink()
    with pytest.raises(FrameError) as info2:
        load_frame(refs[0], layout="paired")
    assert str(info2.value) == msg.replace("d_unpol", "a_unpol").replace("d_pol", "a_pol")


def test_paired_layout_shape_mismatch(tmp_path):
    write(tmp_path / "x_unpol.png", random_image(np.uint8, False), "png")
    write(tmp_path / "x_pol.png", np.zeros((H + 1, W), np.uint8), "png")
    (ref,) = list_frames(tmp_path, layout="paired")
    with pytest.raises(FrameError, match="x_unpol.png.*x_pol.png"):
        load_frame(ref, layout="paired")


@pytest.mark.parametrize("polarity", ["dark", "bright"])
def test_polarity_is_stored_not_applied(tmp_path, polarity):
    img = random_image(np.uint8, False)
    path = write(tmp_path / "p.png", img, "png")
    frame = load_frame(one_ref(path), polarity=polarity)
    assert frame.polarity == polarity
    np.testing.assert_array_equal(frame.fringe, expected_float(img))


@pytest.mark.parametrize("kw", [{"layout": "triple"}, {"particle_channel": "alpha"},
                                {"crosstalk": 1.5}, {"polarity": "grey"}])
def test_bad_options_raise(tmp_path, kw):
    path = write(tmp_path / "p.png", random_image(np.uint8, True), "png")
    with pytest.raises(ValueError, match=next(iter(kw))):
        load_frame(one_ref(path), **kw)


def test_iter_frames_takes_all_input_options(tmp_path):
    _folder_scene(tmp_path)
    opts = dict(layout="single", particle_channel="red", fringe_channel="green", crosstalk=0.0,
                particle_token="_unpol", fringe_token="_pol", polarity="bright", px_per_mm=None)
    frames = list(iter_frames(tmp_path, **opts))
    assert [f.ref.name for f in frames] == ["frame_1", "frame_2", "frame_10"]
    assert [f.name for f in frames] == ["frame_1", "frame_2", "frame_10"]  # a loop can say
    assert all(isinstance(f, Frame) and f.polarity == "bright" for f in frames)


# --------------------------------------------------------------------------------
# bad files
# --------------------------------------------------------------------------------

def _make_bad(tmp_path: Path, kind: str) -> Path:
    if kind == "empty":
        path = tmp_path / "empty.png"
        path.write_bytes(b"")
    elif kind == "random-bytes":
        path = tmp_path / "noise.png"
        path.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, np.uint8).tobytes())
    elif kind == "text":
        path = tmp_path / "notes.txt"
        path.write_text("x,y,r\n1,2,3\n")
    elif kind == "missing":
        path = tmp_path / "ghost.tif"
    else:
        fmt, cut = kind.split("-", 1)
        suffix = {"jpeg": ".jpg", "png": ".png", "tiff": ".tif"}[fmt]
        writer = {"jpeg": "jpeg", "png": "png", "tiff": "tifffile"}[fmt]
        good = write(tmp_path / f"good{suffix}", smooth_image(True), writer).read_bytes()
        # "half": the data stops mid-stream; "end": only the closing marker / chunk is lost
        n = len(good) // 2 if cut == "half" else len(good) - {"jpeg": 2, "png": 12}[fmt]
        path = tmp_path / f"cut_{kind}{suffix}"
        path.write_bytes(good[:n])
    return path


BAD = ["empty", "random-bytes", "text", "missing", "jpeg-half", "jpeg-end", "png-half",
       "png-end", "tiff-half"]


@pytest.mark.parametrize("kind", BAD)
def test_bad_file_raises_one_line_frame_error(tmp_path, kind):
    path = _make_bad(tmp_path, kind)
    with pytest.raises(FrameError) as info:
        read_image(path)
    msg = str(info.value)
    assert path.name in msg and "\n" not in msg
    assert isinstance(info.value, ValueError)
    if "-" in kind and kind != "random-bytes":
        # found by the structure check, not left to what the decoder makes of it
        assert "truncated" in msg
    # the same failure through the frame API, for a ref built without listing
    with pytest.raises(FrameError, match=path.name.replace(".", r"\.")):
        load_frame(FrameRef(path=path, page=0, index=0, name="x"))


@pytest.mark.parametrize("kind", ["empty", "random-bytes", "jpeg-half", "png-end", "tiff-half"])
def test_bad_file_lists_but_fails_its_own_frame(tmp_path, kind):
    path = _make_bad(tmp_path, kind)
    (ref,) = list_frames([path])
    with pytest.raises(FrameError, match=path.name.replace(".", r"\.")):
        load_frame(ref)


def test_folder_is_not_an_image(tmp_path):
    with pytest.raises(FrameError, match="folder"):
        read_image(tmp_path)


def _cut_stack(tmp_path: Path, **kw) -> tuple[Path, np.ndarray]:
    pages = np.stack([random_image(np.uint16, False, seed=s) for s in range(3)])
    good = tmp_path / "good_stack.tif"
    tifffile.imwrite(good, pages, photometric="minisblack", **kw)
    return good, pages


def test_truncated_tiff_stack_fails_naming_the_file(tmp_path, caplog):
    good, _ = _cut_stack(tmp_path)
    buf = good.read_bytes()
    path = tmp_path / "cut_stack.tif"
    path.write_bytes(buf[: len(buf) // 2])  # the page chain now points past the end
    with caplog.at_level(logging.DEBUG):
        with pytest.raises(FrameError) as info:
            count_pages(path)
        refs = list_frames([path])  # listed (once), so the file fails as its own frame
        assert refs
        for ref in refs:
            with pytest.raises(FrameError) as load_info:
                load_frame(ref)
            assert str(load_info.value) == str(info.value)
    msg = str(info.value)
    assert msg.startswith(str(path)) and "truncated" in msg and "\n" not in msg
    assert "<tifffile" not in msg
    # tifffile's own "invalid page offset" record does not leak as an anonymous ERROR
    assert not [r for r in caplog.records if r.name == "tifffile"]
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]


def test_truncated_last_page_of_a_stack_fails_alone(tmp_path):
    good, pages = _cut_stack(tmp_path, compression="zlib")
    with tifffile.TiffFile(good) as tif:
        last = tif.pages[2]
        ifd, start, count = last.offset, last.dataoffsets[0], last.databytecounts[0]
    assert ifd < start  # the IFD chain stays whole; only the last page's data is cut
    path = tmp_path / "cut_stack.tif"
    path.write_bytes(good.read_bytes()[: start + count // 2])
    refs = list_frames([path])
    assert [r.page for r in refs] == [0, 1, 2]
    for ref in refs[:2]:
        np.testing.assert_array_equal(load_frame(ref).particle,
                                      expected_float(pages[ref.page]))
    with pytest.raises(FrameError, match=r"cut_stack\.tif: truncated TIFF \(page 2"):
        load_frame(refs[2])


def test_frame_names_never_take_a_run_level_file_name(tmp_path):
    run_level = {"summary.csv", "summary.parquet", "run.json", "report.html"}
    for text in ("summary.csv", "Summary.CSV", "run.json", "report.html", "summary.parquet",
                 " run.json. "):
        assert _safe_name(text).casefold() not in run_level
    assert _safe_name("summary.csv") == "summary.csv_"
    img = random_image(np.uint8, False)
    for stem in ("summary.csv", "run.json", "REPORT.html", "summary.parquet", "summary.csv_"):
        write(tmp_path / f"{stem}.png", img, "png")
    names = [r.name for r in list_frames(tmp_path)]
    assert len(names) == 5 and len({n.casefold() for n in names}) == 5
    assert not {n.casefold() for n in names} & run_level


def test_unreadable_folder_is_a_one_line_frame_error(tmp_path, monkeypatch):
    folder = tmp_path / "frames"
    folder.mkdir()
    write(folder / "a.png", random_image(np.uint8, False), "png")

    def denied(self):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "iterdir", denied)
    with pytest.raises(FrameError) as info:
        list_frames(folder)
    msg = str(info.value)
    assert msg == f"{folder}: cannot read the folder (Permission denied)"


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0,
                    reason="root ignores file permissions")
def test_permissions_give_one_line_errors_naming_the_path(tmp_path):
    img = random_image(np.uint8, False)
    locked = tmp_path / "locked"
    locked.mkdir()
    inside = write(locked / "a.png", img, "png")
    (tmp_path / "open").mkdir()
    unreadable = write(tmp_path / "open" / "b.png", img, "png")
    write(tmp_path / "open" / "c.png", img, "png")
    os.chmod(unreadable, 0)
    os.chmod(locked, 0)
    try:
        for item, named in ((locked, locked), (inside, inside),
                            (str(locked / "*.png"), locked / "*.png")):
            with pytest.raises(FrameError) as info:
                list_frames(item)
            msg = str(info.value)
            assert msg.startswith(str(named)) and "Permission denied" in msg
            assert "\n" not in msg
        for fn in (read_image, count_pages):
            with pytest.raises(FrameError, match=r"b\.png: cannot read \(Permission denied\)"):
                fn(unreadable)
        # in a readable folder the unreadable file is listed and fails alone
        refs = list_frames(tmp_path / "open")
        assert [r.path.name for r in refs] == ["b.png", "c.png"]
        with pytest.raises(FrameError, match=r"b\.png: cannot read"):
            load_frame(refs[0])
        load_frame(refs[1])
    finally:
        os.chmod(locked, 0o755)
        os.chmod(unreadable, 0o644)


# --------------------------------------------------------------------------------
# real frames
# --------------------------------------------------------------------------------

REAL = {  # folder: (number of frames, (H, W), channels in the file)
    "pegs-step09": (2, None, 3),
    "incline-flow": (1, (1000, 1000), 1),
    "brightfield-box": (1, (721, 712), 3),
    "bar-descent": (11, (2160, 3840), 3),
}


@pytest.mark.real
@pytest.mark.parametrize("folder", sorted(REAL))
def test_real_frames_read(real_dir, folder):
    n, shape, channels = REAL[folder]
    refs = list_frames(real_dir / folder)
    assert len(refs) == n
    assert len({r.name for r in refs}) == n
    for ref in refs:
        frame = load_frame(ref, layout="single")
        assert frame.particle.dtype == np.float32
        assert frame.meta["dtype"] == "uint8" and frame.meta["channels"] == channels
        if shape is not None:
            assert frame.particle.shape == shape
        assert 0.0 <= frame.particle.min() < frame.particle.max() <= 1.0


@pytest.mark.real
def test_real_pegs_tiff_and_jpeg(real_dir):
    d = real_dir / "pegs-step09"
    tif = load_frame(one_ref(d / "pegs2-Step09-0001.tif"), layout="channels")
    jpg = load_frame(one_ref(d / "pegs-Step09-0001.jpg"), layout="channels")
    assert tif.meta["format"] == "tiff" and jpg.meta["format"] == "jpeg"
    assert tif.particle.shape == (840, 900)  # README: 900x840 (W x H)
    assert jpg.particle.shape == (800, 900)  # README: 900x800 (W x H)
    # two-colour light: the red (particle) and green (fringe) channels carry different images
    for frame in (tif, jpg):
        assert np.abs(frame.particle - frame.fringe).mean() > 0.05


def test_chroma_channel_separates_coloured_disks_from_a_white_background(tmp_path):
    import cv2
    rgb = np.full((20, 30, 3), 240, np.uint8)      # neutral back-light
    rgb[5:15, 5:15] = (40, 160, 120)               # a green disk: saturated colour
    cv2.imwrite(str(tmp_path / "bf.png"), rgb[..., ::-1])
    ref = list_frames([tmp_path / "bf.png"], layout="channels")[0]
    fr = load_frame(ref, layout="channels", particle_channel="chroma", fringe_channel="grey")
    assert fr.particle[0, 0] == 0.0
    assert abs(fr.particle[10, 10] - 120 / 255) < 1e-6


# --------------------------------------------------------------------------------
# colourdev: colour distance from the frame's unstressed colours
# --------------------------------------------------------------------------------

BACKLIGHT = np.array([212, 210, 195]) / 255   # beige back-light (bright field)
DISK = np.array([76, 108, 99]) / 255          # unloaded green disk


def colour_scene(noise: float, seed: int = 0):
    """(60, 80, 3) float RGB: back-light, two unloaded disks and a stressed disk whose pixels
    run through a continuum of colours (no colour holds more than ~0.3 % of the frame)."""
    rng = np.random.default_rng(seed)
    h, w = 60, 80
    yy, xx = np.mgrid[0:h, 0:w]
    rgb = np.broadcast_to(BACKLIGHT, (h, w, 3)).copy()
    unloaded = ((xx - 15) ** 2 + (yy - 15) ** 2 <= 12 ** 2) | \
               ((xx - 15) ** 2 + (yy - 44) ** 2 <= 12 ** 2)
    rgb[unloaded] = DISK
    stressed = (xx - 55) ** 2 + (yy - 30) ** 2 <= 16 ** 2
    # white-light isochromatics: the disk colour times cos^2 of the order scaled per
    # wavelength (R, G, B ~ 650, 550, 450 nm); the order falls off as 1/rho from a
    # contact on the disk's left edge, like a Flamant field
    rho = np.hypot(xx[stressed] - 39, yy[stressed] - 30)
    order = 40.0 / (rho + 2.0)
    lam = np.array([550 / 650, 1.0, 550 / 450])
    rgb[stressed] = DISK * np.cos(np.pi * order[:, None] * lam) ** 2
    rgb = rgb + noise * rng.standard_normal(rgb.shape)
    return rgb.astype(np.float32), unloaded, stressed


@pytest.mark.parametrize("noise", [0.0, 0.01, 0.03])
def test_unstressed_colours_are_the_backlight_and_the_unloaded_disk(noise):
    from photoelastic.io.signals import unstressed_colours

    rgb, _, _ = colour_scene(noise)
    found = unstressed_colours(rgb)
    assert len(found) == 2, found
    # the back-light holds the most pixels; the mean of a mode's pixels is unbiased by noise
    # (to a few sigma / sqrt(n) with n > 400 pixels) up to the bin cube's clipping: 0.01
    np.testing.assert_allclose(found[0], BACKLIGHT, atol=0.01)
    np.testing.assert_allclose(found[1], DISK, atol=0.01)


def test_a_darker_shade_of_a_disk_colour_is_a_dark_fringe_not_unstressed():
    # a dyed disk's first extinction band is a darker copy of the dye's hue over a large
    # area (the whitelight rung: 0.55 x the disk colour); as an "unstressed" mode it made
    # colourdev dark at every loaded contact (contact F1 0.25 -> 0.98 without it)
    from photoelastic.io.signals import unstressed_colours

    rgb, unloaded, _ = colour_scene(0.01)
    yy, xx = np.mgrid[0:rgb.shape[0], 0:rgb.shape[1]]
    band = (xx - 15) ** 2 + (yy - 44) ** 2 <= 12 ** 2
    rgb[band] = 0.55 * np.asarray(DISK, np.float32)
    found = unstressed_colours(rgb)
    assert len(found) == 2, found
    np.testing.assert_allclose(found[1], DISK, atol=0.01)


@pytest.mark.parametrize("lamp, disk", [
    ((0.9, 0.9, 0.9), (0.55, 0.55, 0.55)),       # grey disks on a white lamp
    ((0.95, 0.85, 0.70), (0.60, 0.52, 0.45)),    # brown disks on a beige lamp
])
def test_a_material_of_the_lamps_hue_stays_unstressed(lamp, disk):
    # the shade rule reads darker copies of a *disk* colour as its dark fringe; a disk of
    # the back-light's hue is a material, and dropping it lit every unloaded disk
    from photoelastic.io.signals import colour_deviation, unstressed_colours

    rgb = np.broadcast_to(np.array(lamp, np.float32), (60, 80, 3)).copy()
    yy, xx = np.mgrid[0:60, 0:80]
    disk_px = (xx - 40) ** 2 + (yy - 30) ** 2 <= 20 ** 2
    rgb[disk_px] = disk
    rgb += 0.01 * np.random.default_rng(0).standard_normal(rgb.shape).astype(np.float32)
    assert len(unstressed_colours(rgb)) == 2
    assert float(np.median(colour_deviation(rgb)[disk_px])) < 0.02


def test_backlight_distance_sees_plain_and_fringed_disks_alike():
    # bright field, beige lamp: an unloaded green disk and one covered in dark fringes both
    # stand well above the lamp (chroma drops to the lamp's level on the dark fringes)
    from photoelastic.io.signals import backlight_distance

    rgb, unloaded, stressed = colour_scene(0.01)
    bd = backlight_distance(rgb)
    lamp = ~(unloaded | stressed)
    assert float(np.median(bd[lamp])) < 0.02
    assert float(np.percentile(bd[unloaded], 5)) > 0.2
    assert float(np.percentile(bd[stressed], 5)) > 0.2
    chroma = rgb.max(axis=2) - rgb.min(axis=2)
    assert float(np.percentile(chroma[stressed], 5)) < float(np.median(chroma[lamp])) + 0.03


def test_colour_deviation_is_the_distance_to_the_nearest_reference():
    from photoelastic.io.signals import colour_deviation

    rgb, unloaded, stressed = colour_scene(0.0)
    dev = colour_deviation(rgb)
    assert dev.shape == rgb.shape[:2] and dev.dtype == np.float32
    # noiseless: exactly the reference colours, so zero deviation off the stressed disk
    assert np.abs(dev[~stressed]).max() < 1e-6
    ref = np.array([BACKLIGHT, DISK])
    dist = np.linalg.norm(rgb[stressed][:, None, :] - ref[None], axis=2)
    want = dist.min(axis=1) / np.sqrt(3)
    np.testing.assert_allclose(dev[stressed], want, atol=1e-6)
    # a dark fringe (order 1/2 at green) lies far from both references
    assert dev[stressed].max() > 0.15


@pytest.mark.parametrize("hue", ["green", "purple"])
def test_colourdev_makes_stress_bright_whatever_the_disk_colour(tmp_path, hue):
    from photoelastic.io.signals import colour_deviation

    rgb, unloaded, stressed = colour_scene(0.01, seed=3)
    if hue == "purple":  # the same frame with another disk dye: channels permuted
        rgb = rgb[:, :, [1, 2, 0]]
    img = np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8)
    path = write(tmp_path / "bf.png", img, "png")
    fr = load_frame(one_ref(path), layout="channels", particle_channel="chroma",
                    fringe_channel="colourdev", polarity="bright")
    np.testing.assert_allclose(fr.fringe, colour_deviation(img.astype(np.float32) / 255),
                               atol=1e-6)
    # stressed pixels stand out: their median is above every unloaded pixel but a few
    assert np.median(fr.fringe[stressed]) > np.quantile(fr.fringe[unloaded], 0.99)
    assert np.median(fr.fringe[unloaded]) < 0.03  # noise 0.01 per channel, 8-bit


def test_dark_field_colour_deviation_is_the_distance_from_extinction():
    from photoelastic.io.signals import colour_deviation, unstressed_colours

    rgb, unloaded, stressed = colour_scene(0.0)
    # dark field: everything unstressed is extinct; stress shows the complementary colours
    dark = np.zeros_like(rgb)
    dark[stressed] = DISK - rgb[stressed]
    # (the mode's mean takes in the few stressed pixels within 2 bins of black)
    np.testing.assert_allclose(unstressed_colours(dark, polarity="dark"), [[0, 0, 0]],
                               atol=1e-3)
    np.testing.assert_allclose(colour_deviation(dark, polarity="dark"),
                               np.linalg.norm(dark, axis=2) / np.sqrt(3), atol=1e-3)
    with pytest.raises(ValueError, match="polarity"):
        unstressed_colours(dark, polarity="grey")


def test_colour_deviation_keeps_non_finite_pixels_and_checks_shapes():
    from photoelastic.io.signals import colour_deviation, unstressed_colours

    rgb, _, _ = colour_scene(0.0)
    rgb[3, 4, 1] = np.nan
    dev = colour_deviation(rgb)
    assert np.isnan(dev[3, 4]) and np.isfinite(np.delete(dev.ravel(), 3 * 80 + 4)).all()
    with pytest.raises(ValueError, match="RGB"):
        colour_deviation(rgb[:, :, 0])
    with pytest.raises(ValueError, match="colours"):
        colour_deviation(rgb, colours=np.zeros((2, 4)))
    assert unstressed_colours(np.full((4, 4, 3), np.nan)).shape == (0, 3)
    # a frame with no dominant colour falls back to its median colour
    rng = np.random.default_rng(0)
    spread = rng.uniform(0, 1, (40, 40, 3)).astype(np.float32)
    one = unstressed_colours(spread)
    assert one.shape == (1, 3)
    np.testing.assert_allclose(one[0], np.median(spread.reshape(-1, 3), axis=0))


@pytest.mark.real
def test_real_brightfield_colourdev_separates_loaded_from_unloaded_disks(real_dir):
    fr = load_frame(one_ref(real_dir / "brightfield-box" / "image.jpg"), layout="channels",
                    particle_channel="chroma", fringe_channel="colourdev", polarity="bright")
    yy, xx = np.mgrid[0:fr.fringe.shape[0], 0:fr.fringe.shape[1]]

    def disc(x, y):  # mean over a 25 px disc (disks have r ~ 33 px)
        return fr.fringe[(xx - x) ** 2 + (yy - y) ** 2 <= 25 ** 2].mean()
    # disk centres (rounded) of fringe-free disks of the upper left and of disks with
    # dense fringes (right half, bottom row), as seen on the frame
    unloaded = [disc(x, y) for x, y in [(103, 439), (172, 440), (362, 452), (135, 498),
                                        (204, 504), (84, 544), (121, 601), (257, 605)]]
    loaded = [disc(x, y) for x, y in [(609, 458), (671, 476), (673, 544), (478, 613),
                                      (670, 610), (43, 670), (174, 671), (654, 677)]]
    # measured: unloaded 0.03-0.08 (surface texture), loaded 0.13-0.20
    assert max(unloaded) < min(loaded)
    assert np.median(loaded) > 2.5 * np.median(unloaded)


def test_a_non_image_input_is_named_without_its_bytes(tmp_path):
    # a symlink input to a private file: the error names the file, never its content
    secret = tmp_path / "secret.txt"
    secret.write_text("SECRET-TOKEN-abc123")
    link = tmp_path / "a.png"
    link.symlink_to(secret)
    with pytest.raises(FrameError) as info:
        read_image(link)
    assert "SECRET" not in str(info.value) and "not a PNG, JPEG or TIFF" in str(info.value)


def test_hidden_images_of_a_folder_are_skipped_and_said(tmp_path, caplog):
    # "..png" and ".a.png" are hidden files (skipped as such) but plainly images someone put
    # there: the listing says so; macOS "._x.png" resource forks are skipped without a word
    import logging

    img = np.zeros((8, 8), np.uint8)
    for name in ("a.png", "..png", ".b.png", "._a.png"):
        cv2.imwrite(str(tmp_path / name), img)
    with caplog.at_level(logging.WARNING, logger="photoelastic.io.listing"):
        refs = list_frames([tmp_path])
    assert [r.path.name for r in refs] == ["a.png"]
    msg = " ".join(r.getMessage() for r in caplog.records)
    assert "2 hidden image file(s) skipped" in msg and "..png" in msg and ".b.png" in msg
    assert "._a.png" not in msg
    # listed explicitly, a hidden file is a frame like any other
    assert [r.path.name for r in list_frames([tmp_path / "..png"])] == ["..png"]
