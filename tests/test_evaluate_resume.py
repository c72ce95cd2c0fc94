"""A stopped evaluation resumes where it was, and never reuses work made by another encoder.

The run under test is the production path at a tiny size: the real encoder
(:func:`compressor.vq.compress`), the real ``.mlvq`` writer, real renders of
the sphere (llvm_ad_rgb), the real tensor errors; only the material comes
from the analytic BTF instead of ``mlvq synth`` (minutes at any size).  The
interruption is real: a child process running the evaluation is killed with
SIGKILL (no handler, no cleanup) as soon as its first ``.mlvq`` is on disk.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from compressor.evaluate import cache as C
from compressor.evaluate import pipeline as P
from compressor.evaluate.progress import Plan

ROOT = Path(__file__).resolve().parents[1]

# The child: one evaluation; it logs every compression and render it really
# does (cached ones are not logged), one line each, flushed at once.
SCRIPT = textwrap.dedent('''
    import functools, json, sys
    from pathlib import Path
    import compressor.vq as vq
    from compressor.evaluate import pipeline as P

    out, cache_dir, log = sys.argv[1:4]
    logf = open(log, "a")

    def note(*words):
        logf.write(" ".join(map(str, words)) + "\\n"); logf.flush()

    real = vq.compress

    @functools.wraps(real)
    def counted(btf, settings, **kw):
        note("compress", settings.scheme, settings.quality)
        return real(btf, settings, **kw)

    vq.compress = counted  # what compress_btf finds; the stage itself stays the default one

    def synth(name, out_path, *, texels, spp, seed):
        from mitsuba_btf.batch import analytic_btf
        note("synth", name)
        return analytic_btf(texels, texels, seed=7, hdr=False)

    def render(scene, path, **kw):
        note("render", Path(path).name, scene, kw["light"], kw["seed"], kw.get("tile_u", ""))  # tile_u: close-up
        return P.render_image(scene, path, **kw)

    cfg = P.EvalConfig(materials=["analytic"], texels=2, spp=4, resolution=24, seed=3, schemes=(2, 4),
                       quality=[0.95, 0.6], scenes=("sphere",), lights=("point",), baselines=False,
                       cache_dir=cache_dir, variant="llvm_ad_rgb", jobs=1)
    P.evaluate(cfg, out, P.Stages(synth=synth, render=render))
    note("finished")
''')


def _child(tmp: Path, out: Path, cache_dir: Path, log: Path) -> subprocess.Popen:
    script = tmp / "run_eval.py"
    script.write_text(SCRIPT)
    return subprocess.Popen([sys.executable, os.fspath(script), os.fspath(out), os.fspath(cache_dir), os.fspath(log)],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _lines(log: Path) -> list[str]:
    return log.read_text().splitlines() if log.exists() else []


def _table(out: Path) -> list[dict]:
    """Table rows and rate-distortion points, without the times (each sitting's own) and file paths."""
    doc = json.loads((out / "table1.json").read_text())
    flat = []
    for r in doc["rows"] + doc["rate_quality"]:
        flat.append({k: v for k, v in _flatten(r).items() if not (k == "t" or "time" in k or k in ("file", "figure"))})
    return flat


def _flatten(d: dict, pre: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{pre}{k}."))
        else:
            out[pre + k] = v
    return out


FILES = ["analytic-2d-q0.95.mlvq", "analytic-4d-q0.95.mlvq", "analytic-2d-q0.6.mlvq", "analytic-4d-q0.6.mlvq"]


def test01_killed_run_resumes_without_redoing_work(tmp_path):
    out, cache_dir, log = tmp_path / "out", tmp_path / "cache", tmp_path / "log.txt"
    child = _child(tmp_path, out, cache_dir, log)
    deadline = time.monotonic() + 300
    while not (out / "files" / FILES[0]).exists():
        assert child.poll() is None, child.stderr.read().decode()[-2000:]
        assert time.monotonic() < deadline, "the first compression never appeared"
        time.sleep(0.005)
    child.send_signal(signal.SIGKILL)
    child.wait()
    child.stderr.close()
    assert child.returncode == -signal.SIGKILL
    killed = _lines(log)
    assert "finished" not in killed and not (out / "table1.json").exists()  # really stopped part way
    on_disk = {f: os.stat(out / "files" / f) for f in FILES if (out / "files" / f).exists()}
    assert FILES[0] in on_disk

    # resume: the same command
    log2 = tmp_path / "log2.txt"
    child = _child(tmp_path, out, cache_dir, log2)
    _, err = child.communicate(timeout=600)
    assert child.returncode == 0, err.decode()[-3000:]
    resumed = _lines(log2)
    assert resumed[-1] == "finished"
    assert not any(line.startswith("synth") for line in resumed)  # the material came from the cache
    redone = {tuple(line.split()[1:]) for line in resumed if line.startswith("compress")}
    for f, st in on_disk.items():  # files finished before the kill: neither recompressed nor rewritten
        k, q = f.split("-")[1][0], f.split("-q")[1][:-len(".mlvq")]
        assert (k, q) not in redone
        now = os.stat(out / "files" / f)
        assert (now.st_ino, now.st_mtime_ns) == (st.st_ino, st.st_mtime_ns)
    assert len(redone) == len(FILES) - len(on_disk)
    renders_before = {line for line in killed if line.startswith("render")}
    assert renders_before and not renders_before & {line for line in resumed if line.startswith("render")}

    # an uninterrupted run from an empty cache writes the same table
    out3, log3 = tmp_path / "out3", tmp_path / "log3.txt"
    child = _child(tmp_path, out3, tmp_path / "cache3", log3)
    _, err = child.communicate(timeout=600)
    assert child.returncode == 0, err.decode()[-3000:]
    # Equal to the renders' round-off: Dr.Jit's LLVM backend sums a pixel's
    # samples in a thread order that varies between processes (1 ulp of
    # float32 in some pixels), which the float ΔE sees at 1e-8 (and the
    # 8-bit MSSIM could, rarely); the ratios and the tensor errors, which no
    # render enters, are identical.  A 95th percentile is one pixel's ΔE, and
    # ΔE00 amplifies a last-bit change of a dark pixel (seen: 1.1e-6 relative),
    # so percentiles get 1e-4 ΔE, far below a visible difference (1.0).
    a, b = _table(out), _table(out3)
    assert [r.keys() for r in a] == [r.keys() for r in b]
    for ra, rb in zip(a, b):
        for k, v in ra.items():
            if isinstance(v, float):
                assert v == pytest.approx(rb[k], rel=1e-6, abs=1e-4 if "_p95" in k else 1e-9), k
                if not k.startswith(("de_", "mssim", "noise_floor", "close_")):  # render measures
                    assert v == rb[k], k
            else:
                assert v == rb[k], k

    # and a third sitting finds everything done: no compression, no render
    log4 = tmp_path / "log4.txt"
    child = _child(tmp_path, out, cache_dir, log4)
    _, err = child.communicate(timeout=600)
    assert child.returncode == 0, err.decode()[-3000:]
    assert _lines(log4) == ["finished"]


# ----------------------------------------------------------------- the encoder's key
def _copy_tree(dst: Path) -> Path:
    for pkg in ("btfcore", "compressor", "mitsuba_btf", "scenes"):
        shutil.copytree(ROOT / pkg, dst / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return dst


def test02_encoder_digest_follows_the_encoder_source(tmp_path):
    root = _copy_tree(tmp_path)
    files = {p.relative_to(root).as_posix() for p in C.encoder_files(root)}
    # the engine, what it imports (colour model, codebooks, quantizers, SSIM), the kernels, the writer
    assert {"compressor/vq/walk.py", "compressor/vq/thresholds.py", "btfcore/colour.py",
            "btfcore/codebooks.py", "btfcore/quantize.py", "compressor/ssim.py",
            "compressor/kernels/pairs.cl", "btfcore/mlvq_format.py"} <= files
    assert not any(f.startswith("compressor/evaluate/") or f.startswith("mitsuba_btf/") for f in files)
    base = C.digest_files(C.encoder_files(root), root)
    assert base == C.encoder_digest()  # a copy of the same sources has the same digest
    for rel, changed in (("compressor/vq/walk.py", True), ("btfcore/colour.py", True),
                         ("compressor/kernels/pairs.cl", True), ("compressor/evaluate/table.py", False)):
        p = root / rel
        text = p.read_text()
        p.write_text(text + "\n// x\n" if rel.endswith(".cl") else text + "\n# a changed line\n")
        assert (C.digest_files(C.encoder_files(root), root) != base) is changed, rel
        p.write_text(text)
    # a module the encoder starts importing joins the closure
    (root / "compressor" / "newpart.py").write_text("X = 1\n")
    walk = root / "compressor" / "vq" / "walk.py"
    walk.write_text("from ..newpart import X\n" + walk.read_text())
    assert "compressor/newpart.py" in {p.relative_to(root).as_posix() for p in C.encoder_files(root)}


def test02b_renders_and_materials_do_not_follow_the_encoder(tmp_path):
    # nothing the plugin or the material renderer imports reaches the encoder (the mip pyramid's
    # encoding is compressor.vq.compress_mip), so an encoder change must not re-render a material or
    # a reference image of a long Table 1 run; the walk has no exclusions, so this holds by the imports
    root = _copy_tree(tmp_path)
    render = {p.relative_to(root).as_posix() for p in C.render_files(root)}
    synth = {p.relative_to(root).as_posix() for p in C.synth_files(root)}
    assert {"mitsuba_btf/bsdf.py", "btfcore/mlvq_format.py", "btfcore/mip.py",
            "btfcore/colour.py", "btfcore/parameterization.py"} <= render
    assert {"compressor/synth/capture.py", "compressor/resample.py", "btfcore/container.py",
            "btfcore/parameterization.py"} <= synth
    assert not any(f.startswith("compressor/vq/") for f in render | synth)
    digests = lambda: (C.digest_files(C.render_files(root), root), C.digest_files(C.synth_files(root), root))
    base = digests()
    assert base == (C.render_digest(), C.synth_digest())  # a copy of the same sources
    for rel, changed in (("compressor/vq/walk.py", (False, False)), ("mitsuba_btf/interpolate.py", (True, False)),
                         ("compressor/synth/materials.py", (False, True)),
                         ("btfcore/parameterization.py", (True, True))):
        p = root / rel
        text = p.read_text()
        p.write_text(text + "\n# a changed line\n")
        now = digests()
        assert (now[0] != base[0], now[1] != base[1]) == changed, rel
        p.write_text(text)
    # a module newly imported by the plugin joins
    (root / "compressor" / "newpart.py").write_text("X = 1\n")
    dec = root / "mitsuba_btf" / "interpolate.py"
    dec.write_text("from compressor.newpart import X\n" + dec.read_text())
    assert "compressor/newpart.py" in {p.relative_to(root).as_posix() for p in C.render_files(root)}
    # and were the file format to import the encoder, the renders would follow it (no cut hides it)
    fmt = root / "btfcore" / "mlvq_format.py"
    fmt.write_text("from compressor.vq import walk as _walk\n" + fmt.read_text())
    assert "compressor/vq/walk.py" in {p.relative_to(root).as_posix() for p in C.render_files(root)}


@pytest.fixture()
def tagged(tmp_path):
    """A real compression of a tiny resampled file, written and tagged as the evaluation does."""
    from mitsuba_btf.batch import analytic_btf
    from btfcore.container import save_btf

    res_path = tmp_path / "a.resampled.btfc"
    save_btf(res_path, analytic_btf(2, 2, seed=1, hdr=False))
    path = tmp_path / "a-2d-q0.8.mlvq"
    m, t = P._compress_job((os.fspath(res_path), 2, 0.8, os.fspath(path)))
    assert not (tmp_path / ".checkpoints").exists() or not any((tmp_path / ".checkpoints").iterdir())
    return res_path, path, m


def test03_stale_compressions_are_not_reused(tagged, monkeypatch):
    from btfcore import mlvq_format
    from compressor.vq import thresholds

    res_path, path, m = tagged
    got = C.reusable(res_path, 2, 0.8, path)
    assert got is not None and np.array_equal(got[0].texel_index, m.texel_index)
    assert C.reusable(res_path, 2, 0.7, path) is None  # another quality
    assert C.reusable(res_path, 4, 0.8, path) is None  # another scheme
    # another encoder source
    monkeypatch.setattr(C, "encoder_digest", lambda root=C.ROOT: "0" * 64)
    assert C.reusable(res_path, 2, 0.8, path) is None
    monkeypatch.undo()
    assert C.reusable(res_path, 2, 0.8, path) is not None
    # another threshold rule for the same quality
    monkeypatch.setattr(thresholds, "CHROMA_PER_Q", thresholds.CHROMA_PER_Q * 0.5)
    assert C.reusable(res_path, 2, 0.8, path) is None
    monkeypatch.undo()
    # a file tagged before the key held the encoder (the old tag): redone
    old = mlvq_format.read_mlvq(path)
    del old.metadata["evaluate"]["encoder"]
    mlvq_format.write_mlvq(path, old)
    assert C.reusable(res_path, 2, 0.8, path) is None
    # the source rewritten (same content, new identity): redone
    os.utime(res_path, ns=(time.time_ns(), time.time_ns()))
    assert C.reusable(res_path, 2, 0.8, path) is None


def test03c_a_file_not_reused_says_why(tagged, capsys):
    """A resumed run that redoes a compression names the file and the reason (here: the file was made by
    an older checkout's encoder, its tag rewritten on disk as that checkout wrote it), so resuming after a
    code change does not look like a cache that was ignored."""
    from btfcore import mlvq_format
    from btfcore.container import open_btf

    res_path, path, _ = tagged
    assert C.reuse(res_path, 2, 0.8, path)[1] is None
    assert C.reuse(res_path, 2, 0.8, path.with_name("absent.mlvq")) == (None, None)
    assert "quality 0.8" in C.reuse(res_path, 2, 0.7, path)[1]
    old = mlvq_format.read_mlvq(path)
    old.metadata["evaluate"]["encoder"]["source"] = "ab" * 32
    mlvq_format.write_mlvq(path, old)
    found, why = C.reuse(res_path, 2, 0.8, path)
    assert found is None
    assert why == f"made by another encoder source ({'ab' * 6}; this checkout: {C.encoder_digest()[:12]})"
    old.metadata["evaluate"]["encoder"]["source"] = C.encoder_digest()
    old.metadata["evaluate"]["encoder"]["settings"]["preselect"] = 4
    mlvq_format.write_mlvq(path, old)
    want = C.encoder_settings(2, 0.8)["preselect"]
    assert C.reuse(res_path, 2, 0.8, path)[1] == f"made with other encoder settings (preselect 4 -> {want!r})"
    path.write_bytes(b"not an mlvq file")
    assert C.reuse(res_path, 2, 0.8, path)[1].startswith("unreadable (")
    # the pipeline says it, above the bar or on stderr, and compresses the file again
    capsys.readouterr()
    jobs = [(0, 0.8, 2, path)]
    out = P._compress_all(P.Stages(), P.EvalConfig(jobs=1), open_btf(res_path), res_path, jobs, "a",
                          Plan(enabled=False))
    err = capsys.readouterr().err
    assert f"{path} is there but not reused: unreadable (" in err and "compressing it again" in err
    assert out[0] is not None and C.reuse(res_path, 2, 0.8, path)[1] is None


def test03d_a_material_rendered_by_another_renderer_source_is_named(tmp_path, capsys):
    """A cached material whose stem carries another renderer digest is named before the material is
    rendered again; a stem of another key (here another spp) is not."""
    cfg = P.EvalConfig(texels=2, cache_dir=tmp_path)
    d = tmp_path / "materials"
    d.mkdir()
    base = P.cache_key("wool", 2, None, 0)
    (d / f"{base}-0123456789.resampled.btfc").write_bytes(b"")
    (d / f"{P.cache_key('wool', 2, 64, 0)}-0123456789.resampled.btfc").write_bytes(b"")  # another spp
    stem = P.material_stem(P.Stages(), cfg, "wool")
    assert stem == f"{base}-{C.synth_digest()[:10]}"

    capsys.readouterr()
    P._say_stale_materials(d, base, stem[len(base) + 1:], "wool", None)
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"{d / (base + '-0123456789.resampled.btfc')} is there but not reused: made by another "
                   f"material renderer or resampler source (0123456789; this checkout: {C.synth_digest()[:10]}); "
                   "rendering wool again"]


def test03b_the_default_quality_given_or_not_is_one_compression(tmp_path):
    """A rate-quality sweep starting at the default (``--quality 0.875 0.7``) reuses the files of a run
    without ``--quality``: same file name, and the file tagged with ``None`` is reusable for the number."""
    from mitsuba_btf.batch import analytic_btf
    from btfcore.container import save_btf
    from compressor.vq import DEFAULT_QUALITY

    cfg_default = P.EvalConfig(quality=[None], schemes=[2])
    cfg_sweep = P.EvalConfig(quality=[DEFAULT_QUALITY, 0.7], schemes=[2])
    a = P._jobs(cfg_default, tmp_path, "m")
    b = P._jobs(cfg_sweep, tmp_path, "m")
    assert a[0][3] == b[0][3] == tmp_path / "m-2d.mlvq"
    assert b[1][3] == tmp_path / "m-2d-q0.7.mlvq"
    res_path = tmp_path / "a.resampled.btfc"
    save_btf(res_path, analytic_btf(2, 2, seed=1, hdr=False))
    path = tmp_path / "a-2d.mlvq"
    P._compress_job((os.fspath(res_path), 2, None, os.fspath(path)))
    assert C.reusable(res_path, 2, None, path) is not None
    assert C.reusable(res_path, 2, DEFAULT_QUALITY, path) is not None
    assert C.reusable(res_path, 2, 0.7, path) is None


def test04_checkpoint_names_carry_the_whole_key(tagged, monkeypatch):
    res_path, path, _ = tagged
    a = C.checkpoint_path(path, res_path, 2, 0.8)
    assert a == C.checkpoint_path(path, res_path, 2, 0.8) and a.parent.name == ".checkpoints"
    assert a != C.checkpoint_path(path, res_path, 2, 0.7)
    monkeypatch.setattr(C, "encoder_digest", lambda root=C.ROOT: "0" * 64)
    assert a != C.checkpoint_path(path, res_path, 2, 0.8)


# ----------------------------------------------------------------- time left
def test05_plan_time_left():
    plan = Plan(enabled=False)
    plan.add("compress", 100, 3)
    plan.add("render", 1000, 2)
    assert plan.total == 5 and plan.n_done == 0
    prior = plan.left_s()
    assert prior == pytest.approx(300 * 0.01 + 2000 * 2e-6)
    plan.finish("compress", 100, cached=True)  # from the cache: done, no rate learned
    assert plan.rate("compress") == pytest.approx(0.01)
    plan.finish("compress", 100, seconds=5.0)  # measured: 0.05 s per texel, 5x the prior
    assert plan.rate("compress") == pytest.approx(0.05)
    # the render prior is scaled by the measured kinds' ratio to their priors
    assert plan.rate("render") == pytest.approx(5 * 2e-6)
    assert plan.left_s() == pytest.approx(100 * 0.05 + 2000 * 1e-5)
    plan.finish("render", 1000, seconds=0.5)
    plan.finish("render", 1000, seconds=1.5)
    plan.finish("compress", 100, seconds=1.0)
    assert plan.n_done == 5 and plan.left_s() == 0.0
    plan.finish("tensor", 10, seconds=1.0)  # a step the plan did not have is added, done
    assert plan.total == 6 and plan.n_done == 6


def test06_plan_of_an_evaluation_counts_every_step():
    cfg = P.EvalConfig(materials=["wool", "metal"], texels=4, quality=[0.9, 0.6], schemes=(1, 2, 3, 4),
                       scenes=("sphere", "bunny"), lights=("envmap", "point"), baselines=True)
    plan = P.make_plan(cfg, P.Stages(), progress=False)
    n_img, n_jobs, n_close = 4, 8, 2  # n_close: the close-up under each light
    per = {"synth": 1, "resample": 1, "mask": n_img + n_close, "compress": n_jobs, "tensor": n_jobs, "baselines": 1,
           "render": 2 * n_img + n_jobs * n_img + 2 * 3 * n_img + (2 + n_jobs) * n_close}
    assert {k: len(v) for k, v in plan.steps.items()} == {k: 2 * v for k, v in per.items()}



def test07_material_given_as_a_file(tmp_path):
    # NAME=PATH: a resampled .btfc is evaluated in place (no synth), under NAME.
    from mitsuba_btf.batch import analytic_btf
    from btfcore.container import save_btf
    from btfcore.errors import ConfigError

    src = tmp_path / "given.btfc"
    save_btf(src, analytic_btf(2, 3, seed=2, hdr=False))

    def no_synth(*a, **kw):
        raise AssertionError("a material given as a file is not rendered")

    cfg = P.EvalConfig(materials=[f"mine={src}"], texels=64, spp=2, resolution=16, seed=0, schemes=(2,),
                       scenes=("sphere",), lights=("point",), baselines=False, cache_dir=str(tmp_path / "cache"),
                       variant="llvm_ad_rgb", jobs=1)
    out = P.evaluate(cfg, tmp_path / "out", P.Stages(synth=no_synth), progress=False)
    res = out["results"][0]
    assert res["material"] == "mine" and res["texels"] == "2x3" and res["resampled"] == os.fspath(src)
    assert (tmp_path / "out" / "files" / "mine-2d.mlvq").is_file()
    assert "texels: 2x3" in (tmp_path / "out" / "table1.md").read_text()
    for bad, msg in ((f"mine={tmp_path / 'missing.btfc'}", "does not exist"), ("=x", "NAME=PATH")):
        with pytest.raises(ConfigError, match=msg):
            P.EvalConfig(materials=[bad]).validate()


def test08_compression_stopped_inside_resumes_from_its_checkpoint(tmp_path):
    # A compression stopped part way (the encoder's own stop, after 16 of 25
    # texels, as at a checkpoint) is finished from its checkpoint by the
    # evaluation's job, with the codebooks of an uninterrupted compression.
    from mitsuba_btf.batch import analytic_btf
    from compressor import vq
    from btfcore.container import open_btf, save_btf

    res_path = tmp_path / "b.resampled.btfc"
    save_btf(res_path, analytic_btf(5, 5, seed=4, hdr=False))
    path = tmp_path / "b-2d-q0.9.mlvq"
    ckpt = C.checkpoint_path(path, res_path, 2, 0.9)
    ckpt.parent.mkdir(parents=True)
    with pytest.raises(KeyboardInterrupt):
        P.compress_btf(open_btf(res_path), scheme=2, quality=0.9, checkpoint=os.fspath(ckpt), resume=True,
                       stop_after=16)
    assert ckpt.is_file()
    m, _ = P._compress_job((os.fspath(res_path), 2, 0.9, os.fspath(path)))
    assert not ckpt.exists() and C.reusable(res_path, 2, 0.9, path) is not None
    whole = vq.compress(open_btf(res_path), vq.EncoderSettings(scheme=2, quality=0.9), progress=False)
    assert np.array_equal(m.texel_index, whole.texel_index)
    assert m.codebook_sizes() == whole.codebook_sizes()
