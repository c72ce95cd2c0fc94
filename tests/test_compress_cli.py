"""`mlvq compress`: end to end, measured input, bad input, SIGTERM/SIGINT, checkpoints and --resume."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from btf_fixtures import synthetic_btf
from btfcore import parameterization as param
from compressor.cli import main
from btfcore.container import BTF, save_btf
from compressor.vq import EncoderSettings, compress
from btfcore.mlvq_format import quantize_mlvq, read_mlvq


def _same(a, b):
    assert a.codebook_sizes() == b.codebook_sizes()
    np.testing.assert_array_equal(a.texel_index, b.texel_index)
    np.testing.assert_array_equal(a.texel_scale, b.texel_scale)
    np.testing.assert_array_equal(a.lum_values, b.lum_values)
    np.testing.assert_array_equal(a.chroma_points, b.chroma_points)
    for d1, d2 in ((a.lum, b.lum), (a.upper, b.upper), (a.chroma, b.chroma)):
        for lv in d1:
            np.testing.assert_array_equal(d1[lv].index, d2[lv].index)
            if d1[lv].scale is not None:
                np.testing.assert_array_equal(d1[lv].scale, d2[lv].scale)


@pytest.fixture(scope="module")
def resampled(tmp_path_factory):
    p = tmp_path_factory.mktemp("cli") / "s.btfc"
    data = synthetic_btf(4, 4, seed=3)
    save_btf(p, BTF(data=data, kind="resampled"))
    return p, data


def test01_compress_writes_what_the_encoder_built(resampled, tmp_path, capsys):
    src, data = resampled
    out = tmp_path / "o.mlvq"
    assert main(["compress", str(src), "-o", str(out), "--backend", "numpy", "--scheme", "3d",
                   "--quality", "0.85", "--threshold", "chroma=0.03"]) == 0
    printed = capsys.readouterr().out
    assert "C.R.4 1:" in printed and "chroma: input noise" in printed
    got = read_mlvq(out)
    # the RMS tolerance: 4x the shift, or 1.5x the input's chroma noise where that is larger
    noise = got.metadata["chroma_noise"]
    assert got.metadata["thresholds"]["chroma_rms"] == pytest.approx(max(4 * 0.03, 1.5 * noise), rel=1e-6)
    ref = quantize_mlvq(compress(data, EncoderSettings(scheme=3, quality=0.85, thresholds={"chroma": 0.03}),
                                 backend="numpy", progress=False))
    _same(got, ref)
    assert got.metadata["quality"] == 0.85 and got.metadata["thresholds"]["chroma"] == 0.03
    assert not os.path.exists(str(out) + ".ckpt")


def test02_measured_input_is_resampled_first(tmp_path):
    dirs = param.direction_set("ubo2003")
    theta, phi = param.local_to_spherical(dirs[:, 0], dirs[:, 1], dirs[:, 2])
    ang = np.stack([theta, phi], 1)
    rng = np.random.default_rng(0)
    cos_l = np.clip(dirs[:, 2], 0, 1)
    vals = (rng.uniform(0.2, 0.8, (2, 2, 1, 1, 3)) * cos_l[None, None, None, :, None]
            * np.ones((1, 1, len(dirs), 1, 1))).astype(np.float32)
    src = tmp_path / "m.btfc"
    save_btf(src, BTF(data=vals, kind="measured", views=ang, lights=ang))
    out = tmp_path / "m.mlvq"
    assert main(["compress", str(src), "-o", str(out), "--backend", "numpy", "--quiet"]) == 0
    m = read_mlvq(out)
    assert (m.height, m.width) == (2, 2)


def test03_bad_input_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "junk.btfc"
    bad.write_bytes(b"not a btf at all")
    out = tmp_path / "o.mlvq"
    assert main(["compress", str(bad), "-o", str(out), "--backend", "numpy"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mlvq: error:") and "junk.btfc" in err and "Traceback" not in err
    assert main(["compress", str(bad), "-o", str(out), "--quality", "2"]) == 2
    assert "--quality" in capsys.readouterr().err
    assert main(["compress", str(bad), "-o", str(out), "--scheme", "7d"]) == 2
    assert main(["compress", str(tmp_path / "missing.btfc"), "-o", str(out)]) == 2
    nan = synthetic_btf(2, 2, seed=8)
    nan[1, 0, 3, 2, 1, 1, 0] = np.nan
    save_btf(tmp_path / "nan.btfc", BTF(data=nan, kind="resampled"))
    capsys.readouterr()
    assert main(["compress", str(tmp_path / "nan.btfc"), "-o", str(out), "--backend", "numpy", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "nan.btfc" in err and "NaN or Inf in texel 2 (row 1, column 0)" in err
    assert not out.exists()


def _slow_input(tmp_path):
    """16 clean texels (one quick batch) then 4 noisy ones (a slow batch)."""
    data = np.concatenate([synthetic_btf(4, 4, seed=4), synthetic_btf(1, 4, seed=5, noise=0.02)], axis=0)
    p = tmp_path / "slow.btfc"
    save_btf(p, BTF(data=data, kind="resampled"))
    return p, data


def _spawn(args):
    env = dict(os.environ, POCL_MAX_PTHREAD_COUNT="1")
    return subprocess.Popen([sys.executable, "-m", "compressor.cli", "compress", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)


def _wait_for(path, proc, timeout=60):
    t0 = time.monotonic()
    while not os.path.exists(path):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout
        time.sleep(0.05)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test04_signal_leaves_no_partial_file_and_resume_matches(tmp_path, sig):
    src, data = _slow_input(tmp_path)
    out = tmp_path / "o.mlvq"
    ckpt = str(out) + ".ckpt"
    proc = _spawn([src, "-o", out, "--backend", "numpy", "--checkpoint-every", "0", "--scheme", "2d"])
    _wait_for(ckpt, proc)                   # the first batch is done, the slow one is running
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert not out.exists()
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".o.mlvq")]   # no temporary left either
    assert os.path.exists(ckpt)
    if sig == signal.SIGINT:                # resuming once is enough
        assert main(["compress", str(src), "-o", str(out), "--backend", "numpy", "--checkpoint-every", "0",
                     "--scheme", "2d", "--resume", "--quiet"]) == 0
        ref = quantize_mlvq(compress(data, EncoderSettings(scheme=2), backend="numpy", progress=False))
        _same(read_mlvq(out), ref)
        assert not os.path.exists(ckpt)


def test05_bands_on_several_processes(resampled, tmp_path, capsys):
    """--jobs/--bands through the CLI: the file is the encoder's merged bands; bad counts are clear errors."""
    src, data = resampled
    out = tmp_path / "b.mlvq"
    assert main(["compress", str(src), "-o", str(out), "--backend", "numpy", "--jobs", "2", "--bands", "3",
                 "--quiet"]) == 0
    got = read_mlvq(out)
    _same(got, quantize_mlvq(compress(data, EncoderSettings(scheme=2, bands=3),
                                      backend="numpy", progress=False, jobs=1)))
    assert got.metadata["bands"] == 3 and got.metadata["jobs"] == 2
    assert not [p for p in os.listdir(tmp_path) if ".ckpt" in p]
    for bad, msg in ((["--jobs", "0"], "--jobs and --bands >= 1"), (["--bands", "0"], "--jobs and --bands >= 1"),
                     (["--preselect", "-1"], "--preselect must be >= 0"),
                     (["--scheme", "best", "--jobs", "2"], "use --jobs/--bands with one scheme")):
        capsys.readouterr()
        assert main(["compress", str(src), "-o", str(tmp_path / "x.mlvq"), *bad]) == 2
        assert msg in capsys.readouterr().err


def test20_a_default_compression_is_tagged_for_the_evaluation(resampled, tmp_path):
    """`mlvq compress` at the evaluation's settings records the evaluation's key, so `mlvq evaluate` reuses
    the file (cache.reusable) instead of compressing again; any other setting leaves it untagged."""
    from compressor.evaluate import cache

    src, _ = resampled
    out = tmp_path / "d.mlvq"
    assert main(["compress", str(src), "-o", str(out), "--scheme", "2d", "--quiet"]) == 0
    got = cache.reusable(src, 2, None, out)
    assert got is not None and got[1] > 0
    assert cache.reusable(src, 4, None, out) is None  # another scheme
    other = tmp_path / "p.mlvq"
    assert main(["compress", str(src), "-o", str(other), "--scheme", "2d", "--quiet", "--preselect", "4"]) == 0
    assert "evaluate" not in read_mlvq(other).metadata
