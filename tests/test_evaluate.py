"""The evaluation pipeline end to end on a tiny BTF: real renders, a lossless encoder, real files.

The stages that are slow at any size (material synthesis, the threshold
encoder) are replaced by real, fast implementations with known outcomes:
an analytic glossy BTF (``mitsuba_btf.batch.analytic_btf``) and the lossless
no-sharing oracle ``btfcore.codebooks.build_exact``.  Everything else is
the production path: resampling copy, the ``.mlvq`` writer, the size
accounting, ``mitsuba_btf.scene_render`` of the sphere scene, the MSSIM and the
table and figure writers.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from btfcore import codebooks, sizes
from btfcore.errors import ConfigError
from compressor.evaluate import pipeline as P
from compressor.evaluate import table as T

TEXELS = 2


def _synth(name, out_path, *, texels, spp, seed):
    from mitsuba_btf.batch import analytic_btf

    # HDR: the LogLuv decoding path inside a traced render (the regression
    # tests cover the LDR one).
    return analytic_btf(texels, texels, seed=7, hdr=True)


def _exact(resampled, *, scheme, quality):
    data = np.asarray(resampled.data, dtype=np.float32)
    return codebooks.build_exact(data.reshape(resampled.n_texels, -1, 3), resampled.height, resampled.width,
                                 scheme, hdr=resampled.hdr)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("eval")
    cfg = P.EvalConfig(materials=["analytic"], texels=TEXELS, spp=4, resolution=24, seed=3, schemes=(2, 4),
                       scenes=("sphere",), lights=("point",), baselines=False, cache_dir=str(tmp / "cache"),
                       variant="llvm_ad_rgb", jobs=1)
    calls = []

    def render(*a, **kw):
        calls.append(a[1])
        return P.render_image(*a, **kw)

    stages = P.Stages(synth=_synth, compress=_exact, render=render)
    out = P.evaluate(cfg, tmp / "results", stages)
    return cfg, stages, out, tmp, calls


def test01_writes_table_and_figure(run):
    cfg, _, out, tmp, _ = run
    res = tmp / "results"
    assert {p.name for p in res.iterdir()} >= {"table1.md", "table1.csv", "table1.json", "analytic.png"}
    rows = T.read_csv(out["table"]["csv"])
    assert [r["material"] for r in rows] == ["analytic"]
    doc = json.loads((res / "table1.json").read_text())
    assert doc["config"]["schemes"] == [2, 4] and doc["rows"][0]["cr4_1d"] is None
    assert (res / "analytic.png").stat().st_size < 300_000


def test02_ratios_are_the_size_reports(run):
    # Independent: the raw size over the bytes of the format engineer's accounting.
    _, _, out, _, _ = run
    res = out["results"][0]
    assert set(res["schemes"]) == {2, 4}
    for k, e in res["schemes"].items():
        from btfcore import mlvq_format

        rep = sizes.size_report(mlvq_format.read_mlvq(e["file"]))
        raw = sizes.raw_bytes(TEXELS * TEXELS, True)
        assert e["cr4"] == pytest.approx(raw / rep["cr4_bytes"]) and e["hc"] == pytest.approx(raw / rep["hc_bytes"])
        # what the file holds (mode 2 included): its real size less header and mode bytes
        assert e["stored"] == pytest.approx(raw / rep["stored_bytes"]) and e["stored"] >= e["hc"]
    row = T.read_csv(out["table"]["csv"])[0]
    assert row["best"] == max(e["cr4"] for e in res["schemes"].values())
    assert row["ours_stored"] == pytest.approx(res["schemes"][res["best_scheme"]]["stored"])
    assert "Ours stored: the best scheme's file as written" in open(out["table"]["md"]).read()


def test03_lossless_encoder_scores_near_one(run):
    # build_exact stores the BTF without sharing; only the format's scale
    # quantization differs from the uncompressed render, with the same seed.
    _, _, out, _, _ = run
    res = out["results"][0]
    for e in res["schemes"].values():
        assert e["mssim"] > 0.97
    # A second seed differs by Monte Carlo noise alone: below 1, above chance.
    assert 0.0 < res["noise_floor_mssim"] < 1.0


def test04_reference_renders_are_cached(run):
    cfg, stages, _, tmp, calls = run
    n = len(calls)
    out2 = P.evaluate(cfg, tmp / "results2", stages)
    refs = [c for c in calls[n:] if str(c).endswith(".btfc")]
    assert refs == []  # reference and noise-floor renders came from the cache
    assert out2["results"][0]["noise_floor_mssim"] == run[2]["results"][0]["noise_floor_mssim"]


def test05_bad_settings_are_config_errors():
    with pytest.raises(ConfigError, match="schemes"):
        P.EvalConfig(schemes=(5,)).validate()
    with pytest.raises(ConfigError, match="quality"):
        P.EvalConfig(quality=[1.5]).validate()
    with pytest.raises(ConfigError, match="scene"):
        P.EvalConfig(scenes=("teapot",)).validate()
    with pytest.raises(ConfigError, match="size report"):
        P.ratios({"cr4": 3.0}, 4, False)


def test06_cli_rejects_unknown_material_without_traceback(tmp_path, capsys):
    from compressor import cli

    rc = cli.main(["evaluate", "--materials", "nosuch", "-o", str(tmp_path / "r"), "--cache", str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert rc == 2 and "unknown material(s) nosuch" in err and "wool" in err and "Traceback" not in err
    assert not (tmp_path / "r").exists()  # nothing written before the check


def test07_colour_and_tensor_errors_are_recorded(run):
    # The lossless encoder: CIEDE2000 of its renders far below the Monte Carlo
    # noise floor (4 spp), its tensor equal to the original up to the format's
    # float16 scales, and every figure in the table's files.
    _, _, out, tmp, _ = run
    res = out["results"][0]
    assert res["noise_floor_de"] > 1.0
    for e in res["schemes"].values():
        assert e["de_mean"] < 0.2 * res["noise_floor_de"] and e["de_p95"] >= e["de_mean"]
        assert set(e["de_images"]) == {"sphere/point"}
        t = e["tensor"]
        assert t["rel_rmse"] < 0.01 and t["ssim_min"] > 0.999 and t["chroma_de_mean"] < 0.3
    n = res["mask_pixels"]["sphere/point"]
    assert 0.3 * 24 * 24 < n < 0.9 * 24 * 24
    row = T.read_csv(out["table"]["csv"])[0]
    best = res["schemes"][res["best_scheme"]]
    assert row["de_mean"] == pytest.approx(best["de_mean"]) and row["de_mean_4d"] == pytest.approx(
        res["schemes"][4]["de_mean"])
    assert row["tensor_chroma_de_mean_2d"] == pytest.approx(res["schemes"][2]["tensor"]["chroma_de_mean"])
    md = open(out["table"]["md"]).read()
    assert "ΔE mean" in md and "Errors of the BTF tensor per scheme" in md
    assert len(res["rate_quality"]) == 2 and all(p["de_mean"] is not None for p in res["rate_quality"])


def test08_object_mask_is_the_spheres_silhouette():
    # Closed form: the bundled sphere (radius 1 at the origin) seen from
    # (0, 1.2, 4.6) looking at its centre with a 28 deg horizontal field of
    # view is a disc of angular radius asin(1 / d), i.e. of radius
    # tan(asin(1 / d)) / tan(14 deg) * W / 2 pixels about the image centre.
    import math

    from compressor.evaluate.masks import object_mask

    w = 64
    m = object_mask("sphere", "tests/data/regression_wool.mlvq", light="point", resolution=w, variant="scalar_rgb")
    d = math.hypot(1.2, 4.6)
    r = math.tan(math.asin(1 / d)) / math.tan(math.radians(14)) * w / 2
    assert m.shape == (w, w) and m.dtype == bool
    assert m.sum() == pytest.approx(math.pi * r * r, rel=0.03)
    yy, xx = np.nonzero(m)
    assert abs(xx.mean() + 0.5 - w / 2) < 0.5 and abs(yy.mean() + 0.5 - w / 2) < 0.5
    # every masked pixel lies within the disc (plus half a pixel's diagonal)
    assert (np.hypot(xx + 0.5 - w / 2, yy + 0.5 - w / 2) < r + 0.71).all()


def test09_rate_distortion_figure(tmp_path):
    # Lines per scheme sorted by ratio on both panels, the baselines where they
    # ran, the paper's ten rows as markers (read from shared/paper), the floors.
    pts = [{"material": "wool", "scheme": k, "quality": q, "cr4": r * k, "mssim": m, "de_mean": d}
           for k in (2, 4) for q, r, m, d in ((0.9, 7.0, 0.99, 0.5), (0.6, 87.0, 0.97, 4.0), (0.4, 119.0, 0.96, 4.5))]
    base = [{"material": "wool", "method": "fmf", "ratio": 50.0, "mssim": 0.9, "de_mean": 2.0},
            {"material": "wool", "method": "fmf", "ratio": 10.0, "mssim": 0.95, "de_mean": None}]
    paper = [(k, v["best"], v["mssim"]) for k, v in T.read_paper_table().items() if not k.startswith("Avg")]
    out = tmp_path / "rd.png"
    drawn = P.figures.rate_distortion(out, pts, noise_floor={"wool": (0.9, 1.5)}, baselines=base, paper=paper)
    assert out.stat().st_size > 20_000
    assert drawn[("mssim", "MLVQ 2D")] == [(14.0, 0.99), (174.0, 0.97), (238.0, 0.96)]
    assert drawn[("de", "MLVQ 4D")] == [(28.0, 0.5), (348.0, 4.0), (476.0, 4.5)]
    assert drawn[("mssim", "FMF (same bytes)")] == [(10.0, 0.95), (50.0, 0.9)]
    assert drawn[("de", "FMF (same bytes)")] == [(50.0, 2.0)]  # no ΔE measured at the other budget
    assert drawn[("de", "floor wool")] == [(None, 1.5)] and drawn[("mssim", "floor wool")] == [(None, 0.9)]
    if paper:
        assert len(drawn[("mssim", "paper")]) == 10 and ("de", "paper") not in drawn


def test09b_one_rate_distortion_figure_per_material(tmp_path):
    # Several materials: the figure of all of them, and one per material holding only its own lines.
    def result(mat, scale):
        pts = [{"material": mat, "scheme": k, "quality": q, "cr4": r * k * scale, "mssim": m, "de_mean": d}
               for k in (2, 4) for q, r, m, d in ((0.875, 40.0, 0.99, 0.9), (0.6, 900.0, 0.93, 3.0))]
        return {"material": mat, "texels": "64x64", "noise_floor_mssim": 0.95, "noise_floor_de": 1.2,
                "rate_quality": pts,
                "baselines": [{"method": "pca", "budget": "cr4", "ratio": 30.0 * scale, "mssim": 0.9,
                               "de_mean": 2.0, "fits": True}]}

    results = [result("wool", 1.0), result("metal", 2.0)]
    cfg = P.EvalConfig(materials=["wool", "metal"], quality=[None, 0.6])
    drawn = P._rate_distortion_figures(cfg, tmp_path, results, [p for r in results for p in r["rate_quality"]])
    assert set(drawn) == {None, "wool", "metal"}
    for mat, scale in (("wool", 1.0), ("metal", 2.0)):
        path, lines = drawn[mat]
        assert path == tmp_path / f"rate_distortion_{mat}.png" and path.stat().st_size > 20_000
        assert lines[("mssim", "MLVQ 4D")] == [(160.0 * scale, 0.99), (3600.0 * scale, 0.93)]
        assert lines[("de", "PCA (same bytes)")] == [(30.0 * scale, 2.0)]
        assert not any("wool" in lab or "metal" in lab for _, lab in lines if not lab.startswith("floor"))
    assert ("mssim", "metal MLVQ 2D") in drawn[None][1] and ("mssim", "wool PCA") in drawn[None][1]


def test_stage_names_are_stable_across_instances():
    """A callable stage object is named by its class and stage_key, never by its repr (an address)."""
    from compressor.evaluate import demo

    a, b = P._stage_name(demo.TiledRender(32)), P._stage_name(demo.TiledRender(32))
    assert a == b and "0x" not in a and "32 texels" in a
    assert P._stage_name(demo.TiledRender(64)) != a
    assert P._stage_name(P.Stages().render).endswith("pipeline.render_image")


def test10_tables_of_several_runs_merge_into_one(run, tmp_path):
    """tools/merge_tables.py: two runs' table1.json (here the same run, the second renamed) give one table
    whose rows are each run's own, best scheme, stored column and all (the JSON's scheme keys are
    strings; the stored column once looked them up as numbers and was lost)."""
    import importlib.util

    from pathlib import Path

    _, _, _, tmp, _ = run
    spec = importlib.util.spec_from_file_location("merge_tables", Path(P.__file__).parents[2] / "tools" / "merge_tables.py")
    merge = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(merge)
    doc = json.loads((tmp / "results" / "table1.json").read_text())
    second = json.loads(json.dumps(doc))
    second["results"][0]["material"] = "again"
    (tmp_path / "b.json").write_text(json.dumps(second))
    assert merge.main([str(tmp_path / "out"), str(tmp / "results" / "table1.json"), str(tmp_path / "b.json")]) == 0
    rows = T.read_csv(tmp_path / "out" / "table1.csv")
    assert [r["material"] for r in rows] == ["analytic", "again", "Avg"]
    mine = T.read_csv(tmp / "results" / "table1.csv")[0]
    assert mine.get("ours_stored") is not None  # the column a string-keyed read loses
    for r in rows[:2]:
        assert {k: v for k, v in r.items() if k != "material"} == {k: v for k, v in mine.items() if k != "material"}
    with pytest.raises(SystemExit, match="not a table1.json"):
        merge.main([str(tmp_path / "x"), str(tmp_path / "missing.json")])


def test08_closeup_renders_a_texel_about_a_pixel(run):
    # The close-up: the sphere tiled to about a pixel per texel at closeup_resolution(N), scored like the
    # other images; the lossless encoder's close-up ΔE far below its own noise floor, a figure per scheme.
    cfg, _, out, tmp, calls = run
    res = out["results"][0]
    assert res["noise_floor_close_de"] > 1.0
    for k, e in res["schemes"].items():
        assert set(e["close_de_images"]) == {f"closeup/{l}" for l in cfg.lights}
        assert e["close_de_mean"] < 0.2 * res["noise_floor_close_de"] and e["close_mssim"] > 0.97
        assert (tmp / "results" / f"analytic-closeup-{k}d.png").stat().st_size > 10_000
    row = T.read_csv(out["table"]["csv"])[0]
    assert row["close_de_mean"] == pytest.approx(res["schemes"][res["best_scheme"]]["close_de_mean"])
    assert "close ΔE" in open(out["table"]["md"]).read()
