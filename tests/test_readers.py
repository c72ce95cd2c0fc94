"""Readers: image folders (UBO2003, UTIA, ATRIUM), UBO2014 FMF files, ``.btfc`` containers.

Every input is written by the test itself (tiny: a few texels, a few
directions), read back and compared with an independent expectation: the
values written, the sRGB curve in closed form, or the documented FMF formula
evaluated by :mod:`fmf_writer`.  Every bad-input case must raise
:class:`BTFFormatError` naming the offending file.
"""
from __future__ import annotations

import os
import struct

import numpy as np
import pytest
from PIL import Image

from btfcore import parameterization as param
from btfcore.container import open_btf, save_btf, BTF
from btfcore.errors import BTFFormatError
from compressor.readers import detect, read_btf
from compressor.readers import fmf as fmf_reader
from compressor.readers.rgbe import read_rgbe, write_rgbe
from fmf_writer import expected_values, fmf_bytes, factorize, btf_matrix, write_fmf

# A tiny UBO-like direction set: (theta, phi) in UBO degrees.
VIEWS = [(0, 0), (30, 0), (30, 120), (60, 240)]
LIGHTS = [(0, 0), (15, 60), (45, 180)]
H, W = 3, 5


def _srgb_decode(c8):
    """IEC 61966-2-1 decoding, written out here in float64 (independent of btfcore.colour)."""
    v = np.asarray(c8, dtype=np.float64) / 255.0
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def _pixels(rng, shape=(H, W, 3)):
    return rng.integers(0, 256, size=shape, dtype=np.uint8)


def _ubo_name(i, light, view, ext, sep=" ", prefix=True):
    tl, pl = light
    tv, pv = view
    stem = sep.join([f"tl{tl:03d}", f"pl{pl:03d}", f"tv{tv:03d}", f"pv{pv:03d}"])
    return (f"{i:05d}{sep}" if prefix else "") + stem + ext


def _write_ubo2003(root, rng, ext=".png", quality=None):
    """UBO2003 layout: one folder per view, 'NNNNN tl.. pl.. tv.. pv...ext'. Returns the uint8 images."""
    images = {}
    i = 0
    for view in VIEWS:
        d = os.path.join(root, f"tv{view[0]:03d}_pv{view[1]:03d}")
        os.makedirs(d, exist_ok=True)
        for light in LIGHTS:
            px = _pixels(rng)
            kw = {"quality": quality, "subsampling": 0} if quality else {}
            Image.fromarray(px).save(os.path.join(d, _ubo_name(i, light, view, ext)), **kw)
            images[(view, light)] = px
            i += 1
    return images


def _expected_dirs(dirs):
    t, p = param.ubo_to_local(*np.array(sorted(dirs), dtype=float).T)
    return np.stack([t, p], -1)


# ----------------------------------------------------------------- image folders
def test01_ubo2003_png_folder_round_trip(tmp_path):
    images = _write_ubo2003(tmp_path, np.random.default_rng(1))
    btf = read_btf(tmp_path, progress=False)
    assert btf.kind == "measured" and not btf.hdr and btf.metadata["format"] == "ubo2003"
    assert btf.data.shape == (H, W, len(VIEWS), len(LIGHTS), 3)
    views, lights = sorted(VIEWS), sorted(LIGHTS)
    np.testing.assert_allclose(btf.views, _expected_dirs(VIEWS), atol=1e-12)
    np.testing.assert_allclose(btf.lights, _expected_dirs(LIGHTS), atol=1e-12)
    for v, view in enumerate(views):
        for l, light in enumerate(lights):
            np.testing.assert_allclose(btf.data[:, :, v, l], _srgb_decode(images[(view, light)]), atol=2e-7)


def test02_ubo2003_jpeg_is_srgb_decoded(tmp_path):
    # JPEG is lossy: flat images survive quality 100 within one code value.
    rng = np.random.default_rng(2)
    for i, light in enumerate(LIGHTS):
        d = tmp_path / "tv000_pv000"
        d.mkdir(exist_ok=True)
        px = np.broadcast_to(rng.integers(0, 256, 3, dtype=np.uint8), (8, 8, 3)).copy()
        Image.fromarray(px).save(d / _ubo_name(i, light, (0, 0), ".jpg"), quality=100, subsampling=0)
    btf = read_btf(tmp_path, progress=False)
    assert btf.metadata["format"] == "ubo2003"
    for l, light in enumerate(sorted(LIGHTS)):
        px = np.asarray(Image.open(d / _ubo_name(LIGHTS.index(light), light, (0, 0), ".jpg")))
        np.testing.assert_allclose(btf.data[:, :, 0, l], _srgb_decode(px), atol=2e-7)


def test03_utia_exr_folder_is_linear_hdr(tmp_path):
    import OpenEXR

    rng = np.random.default_rng(3)
    want = {}
    for view in VIEWS:
        for light in LIGHTS:
            rgb = (rng.random((H, W, 3)) * 50).astype(np.float32)
            OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                         {"RGB": rgb}).write(str(tmp_path / _ubo_name(0, light, view, ".exr", "_", False)))
            want[(view, light)] = rgb
    out = tmp_path / "m.btfc"
    btf = read_btf(tmp_path, out, progress=False)         # streamed into a container
    assert btf.hdr and btf.metadata["format"] == "utia" and isinstance(btf.data, np.memmap)
    for v, view in enumerate(sorted(VIEWS)):
        for l, light in enumerate(sorted(LIGHTS)):
            np.testing.assert_array_equal(btf.data[:, :, v, l], want[(view, light)])
    assert detect(out) == "btfc"
    np.testing.assert_array_equal(read_btf(out).data, btf.data)


def test04_atrium_hdr_is_flipped_and_rgbe_decoded(tmp_path):
    # One flat (width < 8, no RLE) RGBE image built byte by byte: pixel (r, g, b, e) = (c + 0.5) 2^(e - 136).
    h, w = 2, 3
    pix = np.zeros((h, w, 4), np.uint8)
    pix[0] = (128, 64, 32, 129)                             # stored first = bottom row for ATRIUM
    pix[1] = (200, 10, 0, 140)
    blob = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n" + f"-Y {h} +X {w}\n".encode() + pix.tobytes()
    for i, light in enumerate(LIGHTS):
        (tmp_path / _ubo_name(i, light, (0, 0), ".hdr", "_", False)).write_bytes(blob)
    btf = read_btf(tmp_path, progress=False)
    assert btf.hdr and btf.metadata["format"] == "atrium"
    expect = (pix[..., :3].astype(np.float64) + 0.5) * 2.0 ** (pix[..., 3:].astype(np.float64) - 136)
    np.testing.assert_allclose(btf.data[:, :, 0, 0], expect[::-1], rtol=1e-7)


def test05_rgbe_rle_round_trip_within_mantissa_precision(tmp_path):
    rgb = np.random.default_rng(5).random((4, 40, 3)) * 1000
    rgb[0, :20] = 3.0                                        # runs for the RLE path
    for rle in (True, False):
        write_rgbe(tmp_path / "a.hdr", rgb, rle=rle)
        back = read_rgbe(tmp_path / "a.hdr")
        # 8-bit shared-exponent mantissa: error below 1/256 of the pixel's largest channel.
        assert np.all(np.abs(back - rgb) <= rgb.max(-1, keepdims=True) / 256 + 1e-12)


def _bad_folder(tmp_path, rng, n_lights=len(LIGHTS)):
    for i, light in enumerate(LIGHTS[:n_lights]):
        for view in VIEWS[:2]:
            Image.fromarray(_pixels(rng)).save(tmp_path / _ubo_name(i, light, view, ".png", "_", False))


def test06_missing_direction_image(tmp_path):
    _bad_folder(tmp_path, np.random.default_rng(6))
    victim = tmp_path / _ubo_name(0, LIGHTS[1], VIEWS[1], ".png", "_", False)
    victim.unlink()
    with pytest.raises(BTFFormatError, match=r"1 missing: view tv030 pv000 light tl015 pl060") as e:
        read_btf(tmp_path, progress=False)
    assert str(tmp_path) in str(e.value)


def test07_duplicate_direction_image(tmp_path):
    _bad_folder(tmp_path, np.random.default_rng(7))
    # pl360 is pl000: the same direction under a second name.
    Image.fromarray(_pixels(np.random.default_rng(0))).save(tmp_path / "tl000_pl360_tv000_pv000.png")
    with pytest.raises(BTFFormatError, match="duplicate") as e:
        read_btf(tmp_path, progress=False)
    assert "tl000_pl" in str(e.value)


def test08_images_of_different_sizes(tmp_path):
    _bad_folder(tmp_path, np.random.default_rng(8))
    name = tmp_path / _ubo_name(2, LIGHTS[2], VIEWS[1], ".png", "_", False)
    Image.fromarray(_pixels(np.random.default_rng(0), (H + 1, W, 3))).save(name)
    with pytest.raises(BTFFormatError, match="image size") as e:
        read_btf(tmp_path, progress=False)
    assert str(name) in str(e.value)


@pytest.mark.parametrize("bad, what", [(np.nan, "finite"), (np.inf, "finite"), (-0.5, "non-negative")])
def test09_nan_inf_negative_radiance(tmp_path, bad, what):
    import OpenEXR

    for i, light in enumerate(LIGHTS):
        rgb = np.ones((H, W, 3), np.float32)
        if i == 1:
            rgb[2, 3, 1] = bad
        OpenEXR.File({"compression": OpenEXR.NO_COMPRESSION, "type": OpenEXR.scanlineimage},
                     {"RGB": rgb}).write(str(tmp_path / _ubo_name(i, light, (0, 0), ".exr", "_", False)))
    with pytest.raises(BTFFormatError, match=f"{what} radiance.*row 2, column 3") as e:
        read_btf(tmp_path, progress=False)
    assert _ubo_name(1, LIGHTS[1], (0, 0), ".exr", "_", False) in str(e.value)


def test10_folder_errors(tmp_path):
    with pytest.raises(BTFFormatError, match="images named") as e:
        read_btf(tmp_path, progress=False)                  # empty folder
    assert str(tmp_path) in str(e.value)
    _bad_folder(tmp_path, np.random.default_rng(10))
    corrupt = tmp_path / _ubo_name(0, LIGHTS[0], VIEWS[1], ".png", "_", False)
    corrupt.write_bytes(corrupt.read_bytes()[:40])           # truncated PNG
    with pytest.raises(BTFFormatError, match="readable PNG") as e:
        read_btf(tmp_path, progress=False)
    assert str(corrupt) in str(e.value)
    Image.fromarray(_pixels(np.random.default_rng(0))).save(tmp_path / "tl075_pl000_tv000_pv000.jpg")
    with pytest.raises(BTFFormatError, match="one image format"):
        read_btf(tmp_path, progress=False)
    wrong = tmp_path / "tv030_pv000"
    wrong.mkdir()
    Image.fromarray(_pixels(np.random.default_rng(0))).save(wrong / "00001 tl000 pl000 tv045 pv000.jpg")
    with pytest.raises(BTFFormatError, match="view folder"):
        read_btf(wrong, progress=False)


# ----------------------------------------------------------------------- FMF
FMF_VIEWS = np.array([[0.0, 0.0], [0.4, 1.0], [0.8, 2.5], [1.2, 4.0]])
FMF_LIGHTS = np.array([[0.0, 0.0], [0.3, 0.5], [0.9, 3.0]])
FMF_SHAPE = (4, 3, len(FMF_VIEWS), len(FMF_LIGHTS), 3)


def _fmf_data(seed=0):
    return np.random.default_rng(seed).random(FMF_SHAPE) + 0.05


@pytest.mark.parametrize("scalar", [2, 4, 8])
@pytest.mark.parametrize("drr", [False, True])
def test11_fmf_round_trip(tmp_path, scalar, drr):
    data = _fmf_data(scalar)
    path = tmp_path / "a.btf"
    u, sv = write_fmf(path, data, FMF_VIEWS, FMF_LIGHTS, scalar_size=scalar, drr=drr)
    assert detect(path) == "fmf"
    btf = read_btf(path, progress=False)
    assert btf.kind == "measured" and btf.hdr and btf.data.shape == FMF_SHAPE
    assert btf.metadata["dynamic_range_reduction"] == drr and btf.metadata["scalar_size"] == scalar
    np.testing.assert_allclose(btf.views, FMF_VIEWS, atol=1e-7)
    np.testing.assert_allclose(btf.lights, FMF_LIGHTS, atol=1e-7)
    # Against the documented formula on the stored factors (float32 output) ...
    np.testing.assert_allclose(btf.data, np.maximum(expected_values(u, sv, FMF_SHAPE, drr), 0), rtol=2e-6,
                               atol=2e-6)
    # ... and against the original data: full-rank factors lose only their stored precision.
    tol = {2: 3e-3, 4: 2e-6, 8: 2e-6}[scalar] * (20 if drr else 1)
    np.testing.assert_allclose(btf.data, data, rtol=tol, atol=tol)


@pytest.mark.parametrize("version, ext", [(1, 0), (2, 1), (3, 2), (4, 2)])
def test12_fmf_header_versions_rotations_height_map(tmp_path, version, ext):
    data = _fmf_data(version)
    sigma, u, sv = factorize(btf_matrix(data), 2)            # truncated: rank 2
    rot = np.eye(3)[None].repeat(2, 0) if version % 2 else None
    hm = np.arange(6, dtype=np.float16).reshape(2, 3) if ext >= 2 else None
    path = tmp_path / "b.btf"
    path.write_bytes(fmf_bytes(FMF_VIEWS, FMF_LIGHTS, 3, 4, u, sv, sigma=sigma, version=version,
                               extension_version=ext, rotations=rot, height_map=hm))
    h = fmf_reader.read_header(path)
    assert (h.version, h.extension_version, h.n_components) == (version, ext, 2)
    assert (h.rotations is not None) == (rot is not None)
    if hm is not None:
        np.testing.assert_array_equal(h.height_map, hm)
    btf = read_btf(path, tmp_path / "b.btfc", progress=False)  # streamed
    np.testing.assert_allclose(btf.data, np.maximum(expected_values(u, sv, FMF_SHAPE), 0), rtol=1e-5, atol=1e-6)


def test13_fmf_row_order_is_bottom_first(tmp_path):
    # Texel (y, x) = y * 10 + x in every direction and channel: rank 1, so the order is easy to see.
    data = np.zeros(FMF_SHAPE)
    data += (np.arange(4)[:, None] * 10 + np.arange(3)[None])[:, :, None, None, None]
    rows = FMF_SHAPE[2] * FMF_SHAPE[3] * 3
    u = np.ones((rows, 1))
    sv = np.array([[(3 - j) * 10 + x] for j in range(4) for x in range(3)], float)  # stored row j = bottom first
    path = tmp_path / "c.btf"
    path.write_bytes(fmf_bytes(FMF_VIEWS, FMF_LIGHTS, 3, 4, u, sv, scalar_size=8))
    np.testing.assert_array_equal(read_btf(path, progress=False).data, data)


def _fmf_ok(tmp_path, **kw):
    data = _fmf_data()
    sigma, u, sv = factorize(btf_matrix(data), 3)
    return fmf_bytes(FMF_VIEWS, FMF_LIGHTS, 3, 4, u, sv, sigma=sigma, **kw), u, sv


def _raises(tmp_path, blob, match, name="bad.btf"):
    path = tmp_path / name
    path.write_bytes(blob)
    with pytest.raises(BTFFormatError, match=match) as e:
        read_btf(path, progress=False)
    assert str(path) in str(e.value)
    return e.value


def test14_fmf_bad_input(tmp_path):
    good, u, sv = _fmf_ok(tmp_path)
    _raises(tmp_path, b"!FMF12XXX" + good[9:], "signature")           # detected as nothing we know
    _raises(tmp_path, good[:-1], "file size")                           # truncated factor data
    _raises(tmp_path, good + b"\0" * 4, "file size")                    # trailing bytes
    _raises(tmp_path, good[:30], "truncated")                           # truncated header
    hdr = 9
    _raises(tmp_path, good[:hdr] + struct.pack("<I", 999) + good[hdr + 4:], "header.size")
    _raises(tmp_path, good[:hdr + 4] + struct.pack("<I", 7) + good[hdr + 8:], "header.version")
    # Sizes that disagree: rows, cols, scalar size, component counts.
    tail = 4 * 3 * (1 + u.shape[0] + sv.shape[0])         # factor bytes: f4, 3 components
    sizes = len(good) - tail - 17                        # u32 nc, u8 scalar, u32 nc, u32 rows, u32 cols
    nc, scalar, nc2, rows, cols = struct.unpack("<IBIII", good[sizes:sizes + 17])
    assert (nc, scalar, rows, cols) == (3, 4, u.shape[0], 12)

    def with_sizes(*v):
        return good[:sizes] + struct.pack("<IBIII", *v) + good[sizes + 17:]

    _raises(tmp_path, with_sizes(nc, scalar, nc, rows + 3, cols), "rows")
    _raises(tmp_path, with_sizes(nc, scalar, nc, rows, cols - 1), "cols")
    _raises(tmp_path, with_sizes(nc, 3, nc, rows, cols), "scalar size")
    _raises(tmp_path, with_sizes(nc, scalar, nc + 1, rows, cols), "components")
    _raises(tmp_path, with_sizes(nc + 1, scalar, nc + 1, rows, cols), "file size")
    # A view whose light list differs from view 0's.
    lights2 = FMF_LIGHTS.copy()
    lights2[1, 0] = 0.31
    blob = bytearray(good)
    first = bytes(struct.pack("<I", len(FMF_LIGHTS)) + FMF_LIGHTS.astype("<f4").tobytes())
    second_at = good.find(first, good.find(first) + 1)
    blob[second_at + 4:second_at + 4 + len(first) - 4] = lights2.astype("<f4").tobytes()
    _raises(tmp_path, bytes(blob), "view 1 lights")


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test15_fmf_nonfinite_values(tmp_path, bad):
    data = _fmf_data()
    sigma, u, sv = factorize(btf_matrix(data), 3)
    u2, sv2 = u.copy(), sv.copy()
    u2[5, 1] = bad
    _raises(tmp_path, fmf_bytes(FMF_VIEWS, FMF_LIGHTS, 3, 4, u2, sv, sigma=sigma), "U", "u.btf")
    sv2[7, 0] = bad
    _raises(tmp_path, fmf_bytes(FMF_VIEWS, FMF_LIGHTS, 3, 4, u, sv2, sigma=sigma), "S.V", "sv.btf")
    # Dynamic range reduction: exp of a large stored value overflows.
    sv3 = sv.copy()
    sv3[:] = 1e6
    _raises(tmp_path, fmf_bytes(FMF_VIEWS, FMF_LIGHTS, 3, 4, u, sv3, sigma=sigma, drr=True), "finite", "d.btf")


def test16_fmf_negative_ringing_is_clamped_and_counted(tmp_path):
    u = np.ones((FMF_SHAPE[2] * FMF_SHAPE[3] * 3, 1))
    sv = np.linspace(-1, 1, 12)[:, None]                     # half the texels reconstruct negative
    path = tmp_path / "n.btf"
    path.write_bytes(fmf_bytes(FMF_VIEWS, FMF_LIGHTS, 3, 4, u, sv, scalar_size=8))
    btf = read_btf(path, progress=False)
    assert btf.data.min() == 0 and btf.metadata["clamped_negative"] == 6 * u.shape[0]


# ---------------------------------------------------------------- container and detect
def test17_btfc_through_read_btf_and_unknown_signature(tmp_path):
    data = np.random.default_rng(17).random((2, 2, 2, 3, 3)).astype(np.float32)
    src = BTF(data=data, kind="measured", views=np.zeros((2, 2)), lights=np.ones((3, 2)), metadata={"a": 1})
    save_btf(tmp_path / "x.btfc", src)
    btf = read_btf(tmp_path / "x.btfc")
    np.testing.assert_array_equal(btf.data, data)
    copy = read_btf(tmp_path / "x.btfc", tmp_path / "y.btfc")
    np.testing.assert_array_equal(open_btf(tmp_path / "y.btfc").data, data)
    assert copy.metadata == {"a": 1}
    _raises(tmp_path, b"GIF89a" + b"\0" * 20, "signature", "z.btf")
    with pytest.raises(FileNotFoundError):
        read_btf(tmp_path / "nothing.btf")


# -------------------------------------------------------------------------- mlvq info
def test18_cli_info_text_and_json(tmp_path, capsys):
    import json

    from compressor.cli import main

    data = np.random.default_rng(18).random((2, 3, 2, 3, 3)).astype(np.float32)
    t, p = param.ubo_to_local([0, 30], [0, 90])
    src = BTF(data=data, kind="measured", views=np.stack([t, p], -1), lights=np.stack([t[[0, 1, 1]], p[[0, 1, 0]]], -1))
    save_btf(tmp_path / "m.btfc", src)
    assert main(["info", str(tmp_path / "m.btfc"), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "measured BTF" in text and "2 x 3 texels" in text and "2 views (theta 0, 30 deg)" in text
    assert main(["info", str(tmp_path / "m.btfc"), "--json", "--no-progress"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["kind"] == "measured" and d["shape"] == [2, 3, 2, 3, 3] and d["hdr"] is False
    assert d["values"]["min"] == pytest.approx(float(data.min()))
    assert d["values"]["max"] == pytest.approx(float(data.max()))
    assert d["values"]["mean"] == pytest.approx(float(data.mean(dtype=np.float64)), rel=1e-6)
    assert d["bytes"] == os.path.getsize(tmp_path / "m.btfc")
    # FMF and an image folder.
    path = tmp_path / "f.btf"
    write_fmf(path, _fmf_data(), FMF_VIEWS, FMF_LIGHTS, scalar_size=8)
    assert main(["info", str(path), "--json", "--no-progress"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["source"] == "fmf" and d["shape"] == list(FMF_SHAPE)
    assert d["values"]["max"] == pytest.approx(_fmf_data().max(), rel=1e-9)
    folder = tmp_path / "imgs"
    images = _write_ubo2003(folder, np.random.default_rng(3))
    assert main(["info", str(folder), "--json", "--no-progress"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["metadata"] == {"format": "ubo2003", "files": 12}        # one folder per view
    lin = np.stack([_srgb_decode(v) for v in images.values()])
    assert d["values"]["max"] == pytest.approx(lin.max(), abs=1e-6)
    assert main(["info", str(folder), "--no-range"]) == 0
    assert "values" not in capsys.readouterr().out


def test19_cli_info_bad_and_mlvq_files(tmp_path, capsys):
    from compressor.cli import main

    bad = tmp_path / "x.btf"
    bad.write_bytes(b"!FMF12FCE" + b"\1" * 30)
    assert main(["info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mlvq: error: ") and str(bad) in err and "Traceback" not in err
    junk = tmp_path / "y.mlvq"
    junk.write_bytes(b"MLVQ" + b"\0" * 60)
    assert main(["info", str(junk)]) == 2                    # handed to mlvq_format, which rejects it
    assert str(junk) in capsys.readouterr().err
    # A real .mlvq (the committed regression file): text and JSON from btfcore.mlvq_format.
    import json

    real = os.path.join(os.path.dirname(__file__), "data", "regression_wool.mlvq")
    assert main(["info", real, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["file_bytes"] == os.path.getsize(real) and d["scheme"] in (1, 2, 3, 4)
    assert main(["info", real]) == 0
    assert "C.R.4" in capsys.readouterr().out


# ---------------------------------------------------------- fuzz: RGBE and .btfc headers
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_SMALL_FUZZ = settings(max_examples=120, deadline=2000, derandomize=True, database=None,
                       suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def _mutate(blob: bytes, data) -> bytes:
    b = bytearray(blob)
    for pos, x in data.draw(st.lists(st.tuples(st.integers(0, len(b) - 1), st.integers(1, 255)), max_size=4)):
        b[pos] ^= x
    return bytes(b[:data.draw(st.integers(0, len(b)))]) if data.draw(st.booleans()) else bytes(b)


@_SMALL_FUZZ
@given(data=st.data())
def test20_fuzz_rgbe(tmp_path, data):
    src = tmp_path / "src.hdr"
    if not src.exists():
        write_rgbe(src, np.random.default_rng(0).random((3, 9, 3)) * 5, rle=True)
    path = tmp_path / "case.hdr"
    path.write_bytes(_mutate(src.read_bytes(), data))
    try:
        img = read_rgbe(path)
    except BTFFormatError as e:
        assert str(path) in str(e)
        return
    assert img.ndim == 3 and img.shape[2] == 3 and np.all(np.isfinite(img)) and img.min() >= 0


@_SMALL_FUZZ
@given(data=st.data())
def test21_fuzz_btfc_header(tmp_path, data):
    src = tmp_path / "src.btfc"
    if not src.exists():
        save_btf(src, BTF(data=np.ones((1, 2, 2, 2, 3), np.float16), kind="measured", views=np.zeros((2, 2)),
                          lights=np.ones((2, 2))))
    path = tmp_path / "case.btfc"
    path.write_bytes(_mutate(src.read_bytes(), data))       # 240 bytes: mostly prefix and JSON header
    try:
        b = open_btf(path)
    except BTFFormatError as e:
        assert str(path) in str(e)
        return
    assert b.data.shape[-1] == 3
