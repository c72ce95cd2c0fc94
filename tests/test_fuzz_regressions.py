"""Every input the fuzzers found failing, kept as a regression test (issue 18 item 3).

Two kinds:

* generated here, from a valid base and the mutation that broke the reader
  (each test names what the reader did before it was fixed);
* saved files under ``tests/data/fuzz/<reader>/<case>/`` (``input/`` plus a
  ``case.json`` with the mutation, the failure seen and the outcome expected
  now), written by ``bench/fuzz.py`` and checked here with the bench's judge.

Every one must now load finite or be refused with a ``BTFFormatError`` that
names the file and the field, without allocating what the header claims.
"""
from __future__ import annotations

import json
import os
import struct
import tracemalloc
import zlib

import numpy as np
import pytest

import fuzzing
from btfcore import container
from btfcore.errors import BTFFormatError
from btfcore.prefix import PREFIX
from fuzzing import btfc as fz_btfc
from fuzzing import images as fz_images
from fuzzing import mlvq as fz_mlvq

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "fuzz")


def _saved_cases():
    out = []
    if os.path.isdir(DATA):
        for reader in sorted(os.listdir(DATA)):
            for name in sorted(os.listdir(os.path.join(DATA, reader))):
                out.append((reader, name))
    return out


@pytest.mark.parametrize("reader,name", _saved_cases())
def test00_saved_case(tmp_path, reader, name):
    d = os.path.join(DATA, reader, name)
    meta = json.load(open(os.path.join(d, "case.json")))
    files = {}
    root = os.path.join(d, "input")
    for dirpath, dirnames, filenames in os.walk(root):
        for fn in filenames:
            p = os.path.join(dirpath, fn)
            files[os.path.relpath(p, root)] = open(p, "rb").read()
        for dn in dirnames:
            if not os.listdir(os.path.join(dirpath, dn)):
                files[os.path.relpath(os.path.join(dirpath, dn), root) + "/"] = b""
    case = fuzzing.Case(reader, meta.get("seed"), meta.get("base"), files, meta.get("how"))
    outcome = fuzzing.judge(reader, case.write(str(tmp_path / "case")))
    assert list(outcome) == meta["expect"], (meta["found"], outcome)


def _refused(path, field, *, peak_below=8 << 20):
    """Read with the bench's judge; must be refused naming ``field``, with a small allocation peak."""
    reader = {".mlvq": "mlvq", ".btfc": "btfc", ".png": "ubo2003", ".jpg": "ubo2003", ".hdr": "rgbe",
              ".exr": "exr"}[os.path.splitext(str(path))[1]]
    target = os.path.dirname(str(path)) if reader == "ubo2003" else str(path)
    tracemalloc.start()
    try:
        outcome = fuzzing.judge(reader, target)
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert outcome == ("refused", field), outcome
    assert peak < peak_below, peak


# ------------------------------------------------------------------ .mlvq
def _mlvq_base():
    return dict(fuzzing.bases("mlvq"))["s2-ldr-huff"]["case.mlvq"]


def test01_mlvq_texel_quantizer_beyond_float32(tmp_path):
    """Was: loaded, decoded to Inf and NaN (texel quantizer hi = 1e308, the case issue 18 reports)."""
    p = fz_mlvq.Parts(_mlvq_base())
    p.header["quantizers"]["texel"]["hi"] = 1e308
    (tmp_path / "a.mlvq").write_bytes(p.join())
    _refused(tmp_path / "a.mlvq", "header.quantizers.texel.hi")


def test02_mlvq_header_nested_too_deep(tmp_path):
    """Was: RecursionError out of json.loads (a header whose arrays nest 100,000 deep, CRC re-signed)."""
    blob = _mlvq_base()
    magic, version, reserved, hlen, _ = struct.unpack_from("<4sHHII", blob)
    raw = blob[16:16 + hlen].replace(b'"metadata":', b'"deep":' + b"[" * 100000 + b"]" * 100000 + b',"metadata":')
    (tmp_path / "a.mlvq").write_bytes(struct.pack("<4sHHII", magic, version, reserved, len(raw), zlib.crc32(raw))
                                      + raw + blob[16 + hlen:])
    _refused(tmp_path / "a.mlvq", "header")


# ------------------------------------------------------------------ .btfc
def _btfc(edit, base="measured-f16"):
    p = fz_btfc.Parts(dict(fuzzing.bases("btfc"))[base]["case.btfc"])
    edit(p.header)
    return p.join()


@pytest.mark.parametrize("views,was", [([[0.0, 1.0], [2.0], [0.5, 0.5]], "ValueError: inhomogeneous shape"),
                                       ([["mlvq", 1.0], [0, 0], [1, 1]], "ValueError: could not convert string"),
                                       ([[0, 0], {"a": 1}, [1, 1]], "TypeError"),
                                       ([[0, True], [0, 0], [1, 1]], "accepted true as an angle")])
def test03_btfc_direction_lists_not_pairs_of_numbers(tmp_path, views, was):
    (tmp_path / "a.btfc").write_bytes(_btfc(lambda h: h.update(views=views)))
    _refused(tmp_path / "a.btfc", "header.views")


def test04_btfc_shape_whose_product_wraps_int64(tmp_path):
    """Was: np.prod(shape, int64) wrapped to the true size, so the size check passed and np.memmap raised.

    The base holds 2 x 2 texels; ``(2**62 + 1) x 4`` texels wraps to 4 modulo 2**64.
    """
    (tmp_path / "a.btfc").write_bytes(_btfc(lambda h: h.update(shape=[2 ** 62 + 1, 4, *h["shape"][2:]])))
    _refused(tmp_path / "a.btfc", "file size")
    (tmp_path / "b.btfc").write_bytes(_btfc(lambda h: h.update(shape=[1, 2 ** 63, *h["shape"][2:]])))
    _refused(tmp_path / "b.btfc", "file size")     # was: OverflowError (Python int too large to convert to C long)


def test05_btfc_header_nested_too_deep_and_metadata_not_an_object(tmp_path):
    blob = dict(fuzzing.bases("btfc"))["measured-f16"]["case.btfc"]
    (tmp_path / "a.btfc").write_bytes(_header_text_nest(blob, 100000))
    _refused(tmp_path / "a.btfc", "header")        # was: RecursionError
    (tmp_path / "b.btfc").write_bytes(_btfc(lambda h: h.update(metadata=[1, 2])))
    _refused(tmp_path / "b.btfc", "header.metadata")


def _header_text_nest(blob, depth):
    """A ``.btfc`` whose header nests ``depth`` arrays (CRC re-signed, data realigned)."""
    magic, version, reserved, hlen, _ = PREFIX.unpack_from(blob)
    start = 16 + hlen
    start += (-start) % 64
    raw = blob[16:16 + hlen].replace(b'"metadata":', b'"deep":' + b"[" * depth + b"]" * depth + b',"metadata":')
    head = PREFIX.pack(magic, version, reserved, len(raw), zlib.crc32(raw)) + raw
    return head + b"\0" * ((-len(head)) % 64) + blob[start:]


def test06_btfc_nan_in_the_data(tmp_path):
    """The container has no data checksum: NaN in the data is refused by check_data, naming the texel row."""
    p = fz_btfc.Parts(dict(fuzzing.bases("btfc"))["measured-f16"]["case.btfc"])
    a = np.frombuffer(bytes(p.data), dtype="<f2").copy()
    a[-1] = np.nan
    p.data[:] = a.tobytes()
    (tmp_path / "a.btfc").write_bytes(p.join())
    with pytest.raises(BTFFormatError, match="texel row 1"):
        container.check_data(container.open_btf(tmp_path / "a.btfc"))


# ------------------------------------------------------------------ images
def _png_folder(tmp_path, edit):
    files = dict(fuzzing.bases("ubo2003"))["utia-png"]
    for k, v in files.items():
        (tmp_path / k).write_bytes(v)
    key = sorted(files)[0]
    chunks = fz_images.png_chunks(files[key])
    edit(next(d for t, d in chunks if t == b"IHDR"))
    (tmp_path / key).write_bytes(fz_images.png_join(chunks))
    return tmp_path / key


@pytest.mark.parametrize("width,height,field", [(2 ** 32 - 1, 3, "image"), (10000, 10000, "image size"),
                                                (4096, 4096, "image size")])
def test07_png_claiming_more_pixels_than_it_holds(tmp_path, width, height, field):
    """Was: Pillow's DecompressionBombError escaped the reader (2**32 - 1 x 3 pixels, IHDR CRC re-signed).

    Now Pillow's error is caught, and a size within Pillow's limit but beyond ours (16 M pixels, and
    8 x 1032 per byte of a PNG) is refused from the header, before Pillow allocates the pixel buffer.
    """
    p = _png_folder(tmp_path, lambda ih: struct.pack_into(">II", ih, 0, width, height))
    tracemalloc.start()
    try:
        with pytest.raises(BTFFormatError) as e:
            fuzzing.FORMATS["ubo2003"].load(str(tmp_path))
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert e.value.path == str(p) and e.value.field == field, str(e.value)
    assert peak < 8 << 20


def test08_rgbe_resolution_beyond_what_the_file_holds(tmp_path):
    """Was: 32768 x 32768 x 4 bytes (4 GiB) allocated before the rows were found missing."""
    blob = dict(fuzzing.bases("rgbe"))["rle-32x4"]["case.hdr"]
    lines, res, data = fz_images._rgbe_split(blob)
    p = tmp_path / "a.hdr"
    p.write_bytes(b"\n".join(lines) + b"\n\n-Y 32768 +X 32767\n" + data + bytes(400_000))
    _refused(p, "pixel data")


def test09_exr_data_window_beyond_the_bound(tmp_path):
    """A data window of 2**20 x 2**20 pixels in a 1 kB file: refused from the header, naming the size.

    Defensive, not a fix: OpenEXR itself refuses this file (its chunk table is too short for the
    window), but a file whose chunk table matches a window beyond 16 M pixels would be decoded.
    """
    blob = bytearray(dict(fuzzing.bases("exr"))["half-zip-16x12"]["case.exr"])
    attrs, _, _, _ = fz_images._exr_parse(bytes(blob))
    start = next(a[2] for a in attrs if a[0] == b"dataWindow")
    struct.pack_into("<4i", blob, start, 0, 0, 2 ** 20 - 1, 2 ** 20 - 1)
    (tmp_path / "a.exr").write_bytes(bytes(blob))
    _refused(tmp_path / "a.exr", "image size")


def test10_resampling_a_container_with_nan_refuses(tmp_path):
    """Was: ``mlvq resample`` of a measured ``.btfc`` with a NaN wrote NaN into the resampled file
    (its peak check ``peak > limit`` is false for NaN); the error surfaced only at compression."""
    from compressor.resample import resample_file

    rng = np.random.default_rng(0)
    theta = np.radians([0, 20, 40, 60, 75])
    dirs = np.array([[t, p] for t in theta for p in np.radians([0, 90, 180, 270])])
    data = rng.random((1, 2, len(dirs), len(dirs), 3)).astype(np.float32)
    data[0, 1, :, :, 1] = np.nan
    src = tmp_path / "m.btfc"
    container.save_btf(src, container.BTF(data=data, kind="measured", views=dirs, lights=dirs))
    with pytest.raises(BTFFormatError, match="finite values"):
        resample_file(src, tmp_path / "r.btfc", progress=False)
    assert not (tmp_path / "r.btfc").exists()


def test11_mlvq_header_claiming_2_to_the_40_texels(tmp_path):
    """Refused from the header before any allocation, naming height and width (the count check behind it
    named only the texel section before)."""
    p = fz_mlvq.Parts(_mlvq_base())
    p.header.update(height=2 ** 20, width=2 ** 20)
    (tmp_path / "a.mlvq").write_bytes(p.join())
    _refused(tmp_path / "a.mlvq", "header.height x header.width", peak_below=1 << 20)


def test12_png_whose_rows_end_early(tmp_path):
    """Was: loaded, the missing rows padded with black by Pillow (IHDR height 16 -> 19, CRC re-signed):
    a silent wrong image that only looking at the pixels shows. Found by tracing the fuzz bench's
    largest memory peaks (a 65,536-row claim decoded to 65,533 black rows)."""
    p = _png_folder(tmp_path, lambda ih: struct.pack_into(">I", ih, 4, struct.unpack_from(">I", ih, 4)[0] + 3))
    with pytest.raises(BTFFormatError) as e:
        fuzzing.FORMATS["ubo2003"].load(str(tmp_path))
    assert e.value.path == str(p) and e.value.field == "pixel data" and "padded" in str(e.value)


@pytest.mark.parametrize("h,w", [(16, 13), (1, 1), (3, 9), (9, 2)])
def test13_interlaced_png_still_loads(tmp_path, h, w):
    """The row count check follows Adam7: an interlaced PNG (written here pass by pass) loads, equal to its pixels."""
    from PIL import Image

    from compressor.readers.ubo2003 import read_image

    img = (np.random.default_rng(h * w).random((h, w, 3)) * 255).astype(np.uint8)
    passes = ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2), (0, 1, 1, 2))
    raw = b"".join(b"\0" + row.tobytes() for x0, y0, dx, dy in passes for row in img[y0::dy, x0::dx] if row.size)
    ihdr = bytearray(struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 1))
    p = tmp_path / "i.png"
    p.write_bytes(fz_images.png_join([[b"IHDR", ihdr], [b"IDAT", bytearray(zlib.compress(raw))], [b"IEND", b""]]))
    np.testing.assert_array_equal(np.asarray(Image.open(p).convert("RGB")), img)
    assert read_image(p).shape == (h, w, 3)
