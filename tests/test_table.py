"""Table 1 writer (compressor.evaluate.table) against the paper's own numbers and closed forms."""
from __future__ import annotations

import json

import pytest

from compressor.evaluate import table as T

LDR = ("corduroy", "impalla", "proposte", "pulli", "wallpaper", "wool")
HDR = ("ceiling", "floor tile", "pink tile", "walkway")


@pytest.fixture(scope="module")
def paper():
    rows = T.read_paper_table()
    if not rows:
        pytest.skip("the paper's text (shared/paper) is not beside this checkout; set MLVQ_PAPER")
    return rows


def _as_ours(prow: dict, name: str) -> dict:
    """A paper row in the shape table_row produces (our columns only)."""
    r = {k: prow[k] for k in T.COLUMNS if k in prow}
    r["time_s"] = prow["time_h"]
    r["material"] = name
    return r


def test01_reads_every_row_of_the_paper(paper):
    assert set(LDR + HDR + ("Avg(LDR)", "Avg(HDR)", "Avg")) <= set(paper)
    avg = paper["Avg"]
    # The numbers quoted in the notes (mlvq-reference.md section 7).
    assert (avg["best"], avg["hc"], avg["mssim"], avg["time_h"]) == (631.0, 731.0, 0.823, 3.0)
    assert paper["wool"]["cr4_2d"] == 239.0 and paper["pink tile"]["cr4_1d"] == 1286.0
    assert paper["wallpaper"]["best_over_2d"] == pytest.approx(0.29)


@pytest.mark.parametrize("group,names", [("Avg(LDR)", LDR), ("Avg(HDR)", HDR), ("Avg", LDR + HDR)])
def test02_average_row_reproduces_the_papers_averages(paper, group, names):
    # The paper's averages were formed from its (rounded) rows: our mean of the
    # same rows must agree within the rounding of the printed numbers.  Two of
    # its printed averages are not the mean of its rows, and are left out: the
    # time column (LDR 3.2 h printed, 3.9 h mean) and C.R.1 3D over the HDR rows
    # (1:187 printed, 1:210 mean), which also enters the overall Avg.
    avg = T.average_row([_as_ours(paper[n], n) for n in names], group)
    want = paper[group]
    skip = {"cr1_3d"} if group != "Avg(LDR)" else set()
    for k in [f"cr{c}_{s}d" for c in (1, 4) for s in T.SCHEMES] + ["best", "hc"]:
        if k not in skip:
            assert avg[k] == pytest.approx(want[k], abs=1.0), k
    assert avg["mssim"] == pytest.approx(want["mssim"], abs=1e-3)
    # Gains are formed from the averaged columns, which is how the paper gets them.
    assert avg["best_over_2d"] == pytest.approx(want["best_over_2d"], abs=0.01)
    assert avg["hc_over_2d"] == pytest.approx(want["hc_over_2d"], abs=0.01)


def _result(name, cr4, hc=None, mssim=0.9):
    sch = {}
    for k, v in zip(T.SCHEMES, cr4):
        if v is not None:
            sch[k] = {"time_s": float(k), "cr1": v / 3.0, "cr4": v, "hc": (hc or {}).get(k, v * 1.2),
                      "mssim": mssim - 0.01 * k}
    return {"material": name, "schemes": sch}


def test03_table_row_picks_best_and_forms_gains():
    r = T.table_row(_result("a", [100.0, 80.0, 120.0, 90.0], hc={3: 150.0}))
    assert r["best_scheme"] == 3 and r["best"] == 120.0 and r["hc"] == 150.0
    assert r["best_over_2d"] == pytest.approx(120 / 80 - 1) and r["hc_over_2d"] == pytest.approx(150 / 80 - 1)
    assert r["time_s"] == pytest.approx(2.5)  # mean of 1, 2, 3, 4
    assert r["mssim"] == pytest.approx(0.87)  # the best scheme's
    tie = T.table_row(_result("b", [100.0, 100.0, 50.0, 100.0]))
    assert tie["best_scheme"] == 1  # ties go to the lower scheme
    part = T.table_row(_result("c", [None, None, 70.0, None]))
    assert part["cr4_2d"] is None and part["best_over_2d"] is None and part["best_scheme"] == 3


def test04_files_round_trip(tmp_path, paper):
    results = [_result("wool", [220.0, 239.0, 235.0, 232.0]), _result("metal", [500.0, 400.0, 300.0, 200.0])]
    results[0]["noise_floor_mssim"] = 0.95
    group = T.ColumnGroup("FMF@cr4", [("ratio", "C.R.", "ratio"), ("mssim", "MSSIM", "float")],
                          {"wool": {"ratio": 239.0, "mssim": 0.5}})
    paths = T.write_table(results, tmp_path / "out", meta={"texels": "8x8"}, extra_columns=[group])
    assert {p.name for p in (tmp_path / "out").iterdir()} == {"table1.md", "table1.csv", "table1.json"}
    back = T.read_csv(paths["csv"])
    assert [r["material"] for r in back] == ["wool", "metal", "Avg"]
    assert back[0]["best_scheme"] == 2 and back[1]["best_scheme"] == 1
    assert back[2]["best"] == pytest.approx((239 + 500) / 2)
    assert back[0]["fmf_cr4_ratio"] == 239.0 and back[1]["fmf_cr4_ratio"] is None
    assert back[2]["fmf_cr4_mssim"] == 0.5  # averaged over the rows that have it
    doc = json.loads(paths["json"].read_text())
    assert doc["rows"][0]["cr4_2d"] == 239.0 and doc["paper"]["Avg"]["best"] == 631.0
    assert doc["columns"][-2:] == ["fmf_cr4_ratio", "fmf_cr4_mssim"]
    md = paths["md"].read_text()
    header = next(line for line in md.splitlines() if line.startswith("| BTF"))
    assert [c.strip() for c in header.strip("|").split("|")] == T.HEADER + ["FMF@cr4 C.R.", "FMF@cr4 MSSIM"]
    wool = next(line for line in md.splitlines() if line.startswith("| wool"))
    assert "**1:239**" in wool and "+0%" in wool and "1:287" in wool  # best bold, HC = 1.2 x 239
    assert "| paper Avg |" in md and "1:631" in md and "0.823" in md
    assert "0.950" in md  # the noise floor


def test05_missing_paper_gives_no_rows(tmp_path):
    assert T.read_paper_table(tmp_path / "absent.md") == {}
    md = T.render_markdown([T.table_row(_result("x", [10.0, 10.0, 10.0, 10.0]))], paper={})
    assert "MLVQ_PAPER" in md


def test05b_paper_found_from_a_file_or_its_folder(tmp_path, monkeypatch):
    text = tmp_path / T.PAPER_FILE
    text.write_text("wool\t" + "\t".join(["1:2"] * len(T._PAPER_FIELDS)) + "\n", encoding="utf-8")
    for env in (text, tmp_path):
        monkeypatch.setenv("MLVQ_PAPER", str(env))
        assert T.find_paper() == text
        assert T.read_paper_table()["wool"][T._PAPER_FIELDS[0]] == 2.0


def test06_column_group_rejects_unknown_kind():
    with pytest.raises(ValueError, match="kind"):
        T.ColumnGroup("X", [("a", "A", "bogus")], {})


def test07_colour_columns_best_and_per_scheme(tmp_path, paper):
    res = _result("wool", [220.0, 239.0, 235.0, 232.0])
    for k, e in res["schemes"].items():
        e.update(de_mean=1.0 + k, de_p95=3.0 + k, tensor={"rel_rmse": 0.1 * k, "ssim_mean": 0.9, "ssim_min": 0.8,
                                                          "chroma_de_mean": 0.5 * k, "chroma_de_p95": 2.0,
                                                          "de_mean": 4.0})
    res["noise_floor_de"] = 0.75
    row = T.table_row(res)
    assert row["best_scheme"] == 2 and (row["de_mean"], row["de_p95"]) == (3.0, 5.0)
    assert row["de_mean_4d"] == 5.0 and row["tensor_chroma_de_mean"] == 1.0 and row["tensor_rel_rmse_3d"] == pytest.approx(0.3)
    group = T.ColumnGroup("FMF@cr4", [("de_mean", "ΔE", "de")], {"wool": {"de_mean": 7.125}})
    paths = T.write_table([res], tmp_path, paper_path=None, extra_columns=[group])
    md = paths["md"].read_text()
    wool = next(line for line in md.splitlines() if line.startswith("| wool"))
    cells = [c.strip() for c in wool.strip("|").split("|")]
    head = T.HEADER + ["FMF@cr4 ΔE"]
    assert cells[head.index("ΔE mean")] == "3.00" and cells[head.index("ΔE p95")] == "5.00"
    assert cells[-1] == "7.12" or cells[-1] == "7.13"
    if paper:  # the paper has no ΔE: its rows show a dash there
        avg = next(line for line in md.splitlines() if line.startswith("| paper Avg |"))
        assert [c.strip() for c in avg.strip("|").split("|")][head.index("ΔE mean")] == "–"
    assert "| wool | 2D | 0.2000 | 0.9000 | 0.8000 | 1.00 | 2.00 | 4.00 |" in md
    assert "| 0.750 |" not in md and "| 0.75 |" in md  # the ΔE noise floor, two decimals
    back = T.read_csv(paths["csv"])[0]
    assert back["de_p95_1d"] == 4.0 and back["tensor_ssim_min_4d"] == 0.8


def test08_every_file_of_a_quality_sweep_gets_a_row(tmp_path):
    res = _result("wool", [None, 7.0, None, None])
    res["rate_quality"] = [{"material": "wool", "scheme": 2, "quality": q, "cr4": r, "hc": 1.1 * r, "mssim": m,
                            "de_mean": d, "de_p95": 2 * d, "tensor": {"rel_rmse": 0.1, "ssim_mean": 0.9,
                                                                      "chroma_de_mean": c}}
                           for q, r, m, d, c in ((0.9, 7.0, 0.995, 0.65, 0.49), (0.6, 87.3, 0.971, 6.63, 5.56))]
    md = T.write_table([res], tmp_path, paper_path=None)["md"].read_text()
    assert "| wool | 2D | 0.9 | 1:7.0 | 1:7.7 | 0.995 | 0.65 | 1.30 | 0.1000 | 0.9000 | 0.49 |" in md
    assert "| wool | 2D | 0.6 | 1:87 | 1:96 | 0.971 | 6.63 | 13.26 | 0.1000 | 0.9000 | 5.56 |" in md
    one = T.write_table([_result("wool", [None, 7.0, None, None])], tmp_path / "one", paper_path=None)
    assert "Every file" not in one["md"].read_text()  # a single quality: the first table says it all
