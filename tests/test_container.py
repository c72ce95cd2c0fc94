"""The ``.btfc`` container: round trips, memory maps, atomic writes, corrupt headers."""
from __future__ import annotations

import json
import os
import struct
import zlib

import numpy as np
import pytest

from btfcore import parameterization as param
from btfcore.container import BTF, BTFWriter, GRID_NAME, open_btf, save_btf
from btfcore.errors import BTFFormatError


def _measured(dtype=np.float32, seed=0):
    rng = np.random.default_rng(seed)
    return BTF(data=rng.random((3, 4, 2, 5, 3)).astype(dtype), kind="measured", hdr=True,
               views=rng.random((2, 2)), lights=rng.random((5, 2)), metadata={"material": "m", "seed": 3})


def _resampled(dtype=np.float16):
    data = np.random.default_rng(1).random((2, 1, *param.GRID_SHAPE, 3)).astype(dtype)
    return BTF(data=data, kind="resampled", hdr=False, metadata={"resampling": "x"})


@pytest.mark.parametrize("make, dtype", [(_measured, np.float32), (_measured, np.float16),
                                         (_resampled, np.float16), (_resampled, np.float32)])
def test01_round_trip_is_a_memory_map(tmp_path, make, dtype):
    src = make(dtype)
    path = tmp_path / "a.btfc"
    out = save_btf(path, src, chunk_texels=2)                # several chunks
    back = open_btf(path)
    assert isinstance(back.data, np.memmap) and back.data.dtype == np.dtype(dtype)
    np.testing.assert_array_equal(back.data, src.data)
    assert (back.kind, back.hdr, back.metadata, back.path) == (src.kind, src.hdr, src.metadata, str(path))
    if src.kind == "measured":
        np.testing.assert_array_equal(back.views, src.views)
        np.testing.assert_array_equal(back.lights, src.lights)
    np.testing.assert_array_equal(out.data, src.data)
    # The data starts 64-byte aligned, right after the header, and nothing follows it.
    assert back.data.offset % 64 == 0
    assert os.path.getsize(path) == back.data.offset + src.data.nbytes


def test02_memory_map_modes(tmp_path):
    path = tmp_path / "a.btfc"
    save_btf(path, _measured())
    rw = open_btf(path, mode="r+")
    rw.data[0, 0, 0, 0] = 7.0
    rw.data.flush()
    del rw
    assert open_btf(path).data[0, 0, 0, 0, 1] == 7.0
    ro = open_btf(path)
    with pytest.raises(ValueError):
        ro.data[0, 0, 0, 0, 0] = 1.0


def test03_writer_is_atomic(tmp_path):
    path = tmp_path / "a.btfc"
    with pytest.raises(RuntimeError):
        with BTFWriter(path, _measured()) as w:
            w.data[0] = 1.0
            raise RuntimeError("interrupted")
    assert os.listdir(tmp_path) == []                        # no target, no temporary left
    save_btf(path, _measured(seed=1))
    before = open_btf(path).data.copy()
    with pytest.raises(KeyboardInterrupt):
        with BTFWriter(path, _measured(seed=2)) as w:
            w.data[:] = 0
            raise KeyboardInterrupt
    np.testing.assert_array_equal(open_btf(path).data, before)  # the old file is untouched
    assert os.listdir(tmp_path) == ["a.btfc"]


def _file_with_header(tmp_path, header: dict, data_bytes: int | None = None, magic=b"BTFC", version=1,
                      crc=None, name="bad.btfc"):
    raw = json.dumps(header).encode()
    off = 16 + len(raw)
    off += (-off) % 64
    if data_bytes is None:
        data_bytes = int(np.prod(header.get("shape", [0]))) * 4
    blob = struct.pack("<4sHHII", magic, version, 0, len(raw), zlib.crc32(raw) if crc is None else crc) + raw
    blob += b"\0" * (off - len(blob)) + b"\0" * data_bytes
    path = tmp_path / name
    path.write_bytes(blob)
    return path


def _good_header():
    return {"kind": "measured", "shape": [1, 2, 2, 3, 3], "dtype": "float32", "hdr": False,
            "views": [[0, 0], [0.1, 0.2]], "lights": [[0, 0], [0.5, 1], [1, 2]], "metadata": {}}


def test04_handmade_file_opens(tmp_path):
    # A file assembled here from the documented layout opens: the expectations below are independent.
    b = open_btf(_file_with_header(tmp_path, _good_header()))
    assert b.data.shape == (1, 2, 2, 3, 3) and not b.data.any()


@pytest.mark.parametrize("case, match", [
    ("magic", "magic"), ("version", "version"), ("crc", "header checksum"), ("truncated", "file size"),
    ("longer", "file size"), ("tiny", "file size"), ("hlen", "header length"), ("json", "JSON"),
    ("kind", "header.kind"), ("dtype", "header.dtype"), ("shape", "header.shape"), ("views", "header.views"),
    ("nan", "finite angles"), ("grid", "header.parameterization"), ("missing", "header.hdr"),
    ("notdict", "a JSON object")])
def test05_corrupt_files_name_the_file_and_field(tmp_path, case, match):
    h = _good_header()
    kw = {}
    if case == "magic":
        kw["magic"] = b"BTFX"
    elif case == "version":
        kw["version"] = 2
    elif case == "crc":
        kw["crc"] = 12345
    elif case == "truncated":
        kw["data_bytes"] = 1 * 2 * 2 * 3 * 3 * 4 - 1
    elif case == "longer":
        kw["data_bytes"] = 1 * 2 * 2 * 3 * 3 * 4 + 64
    elif case == "kind":
        h["kind"] = "compressed"
    elif case == "dtype":
        h["dtype"] = "float64"
    elif case == "shape":
        h["shape"] = [1, 2, 2, 3, 4]
    elif case == "views":
        h["views"] = [[0, 0]]
    elif case == "nan":
        h["lights"][1][0] = float("nan")
    elif case == "grid":
        h = {"kind": "resampled", "shape": [1, 1, *param.GRID_SHAPE, 3], "dtype": "float16", "hdr": False,
             "parameterization": "other-grid"}
    elif case == "missing":
        del h["hdr"]
    path = _file_with_header(tmp_path, h, **kw)
    if case == "tiny":
        path.write_bytes(b"BTFC\x01\x00")
    elif case == "hlen":
        blob = bytearray(path.read_bytes())
        blob[8:12] = struct.pack("<I", 1 << 30)
        path.write_bytes(bytes(blob))
    elif case in ("json", "notdict"):
        raw = b"{not json" if case == "json" else b"[1, 2]"
        path.write_bytes(struct.pack("<4sHHII", b"BTFC", 1, 0, len(raw), zlib.crc32(raw)) + raw)
    with pytest.raises(BTFFormatError, match=match) as e:
        open_btf(path)
    assert str(path) in str(e.value)


def test06_resampled_header_records_the_grid(tmp_path):
    path = tmp_path / "r.btfc"
    save_btf(path, _resampled())
    with open(path, "rb") as f:
        _, _, _, n, _ = struct.unpack("<4sHHII", f.read(16))
        header = json.loads(f.read(n))
    assert header["parameterization"] == GRID_NAME and header["shape"][2:] == [16, 7, 11, 11, 3]
