"""``mlvq evaluate --cluster``: the evaluation's tasks on a real Dask cluster, faults included.

Everything is the production path at 16 x 16 texels: the wool rendered by
``mlvq synth``, the real encoder with its checkpoints, real renders, real
baselines, real ``distributed.LocalCluster`` workers (separate processes).
The faults are real: a worker process running a compression is killed with
SIGKILL (its pid asked of the worker itself), and a whole ``mlvq evaluate
--cluster local:2`` (client, scheduler and workers) is killed and started
again.  Each run's table is compared with the one of a plain local run
(``--jobs 1``), which is the independent expectation.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from btfcore.errors import ConfigError
from compressor.evaluate import cluster as CL
from compressor.evaluate import graph as G
from compressor.evaluate import pipeline as P

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow

SETTINGS = dict(materials=["wool"], texels=16, spp=4, resolution=24, seed=0, schemes=(2, 4),
                scenes=("sphere",), lights=("point",), baselines=True, variant="llvm_ad_rgb")
CLI = ["--materials", "wool", "--texels", "16", "--spp", "4", "--resolution", "24", "--schemes", "2d", "4d",
       "--scenes", "sphere", "--lights", "point", "--variant", "llvm_ad_rgb"]


def _rows(out: Path) -> list[dict]:
    """The table's rows and rate-distortion points, without times (each run's own) and paths."""
    doc = json.loads((out / "table1.json").read_text())
    rows = []
    for r in doc["rows"] + doc["rate_quality"]:
        rows.append({k: v for k, v in _flat(r).items()
                     if not ("time" in k or k.endswith("_s") or k.split(".")[-1] in ("file", "figure", "btfc"))})
    return rows


def _flat(d: dict, pre: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{pre}{k}.") if isinstance(v, dict) else {pre + k: v})
    return out


def assert_same_table(a: Path, b: Path) -> None:
    """Equal tables: ratios, sizes, tensor errors exactly; render scores to the renders' round-off (Dr.Jit's LLVM
    backend sums a pixel's samples in a thread order that varies between processes: 1 ulp of float32 in some
    pixels, 1e-8 in a ΔE; tests/test_evaluate_resume.py)."""
    ra, rb = _rows(a), _rows(b)
    assert [r.keys() for r in ra] == [r.keys() for r in rb]
    for x, y in zip(ra, rb):
        for k, v in x.items():
            rendered = "tensor" not in k and any(t in k for t in ("de_", "mssim", "noise_floor"))
            if isinstance(v, float) and rendered:
                assert v == pytest.approx(y[k], rel=1e-6, abs=1e-9), k
            else:
                assert v == y[k], k
    md = lambda p: [ln for ln in (p / "table1.md").read_text().splitlines() if "wall time" not in ln]
    assert len(md(a)) == len(md(b))


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    """The plain local run (one process, ``--jobs 1``): the expected table, and the rendered material."""
    tmp = tmp_path_factory.mktemp("local")
    cfg = P.EvalConfig(**SETTINGS, cache_dir=os.fspath(tmp / "cache"), jobs=1)
    P.evaluate(cfg, tmp / "out", progress=False)
    return tmp


def _fresh_cache(local: Path, dst: Path) -> Path:
    """A cache holding only the local run's material (a copy: its own identity, so every render and compression
    is done again), so the cluster's runs skip the minute of material rendering and do all the rest."""
    shutil.copytree(local / "cache" / "materials", dst / "materials")
    return dst


def _executing(dask_worker):
    """On a worker: its pid and the keys of the tasks it is executing now."""
    return os.getpid(), [ts.key for ts in dask_worker.state.tasks.values() if ts.state == "executing"]


def _kill_mid_compression(address: str, checkpoints: Path, seen: dict, stop: threading.Event) -> None:
    """As soon as a compression has written its first checkpoint, SIGKILL the worker process executing it."""
    from distributed import Client

    with Client(address, timeout="30s") as c:
        while not stop.is_set():
            ck = sorted(checkpoints.glob("*.npz")) if checkpoints.is_dir() else []
            if ck:
                stem = ck[0].name.rsplit("-", 1)[0]  # wool-4d-<key>.npz -> wool-4d
                for addr, (pid, keys) in c.run(_executing).items():
                    hit = [k for k in keys if f"/compress/{stem}.mlvq" in str(k)]
                    if hit:
                        name = CL.workers(c).get(addr)
                        os.kill(pid, signal.SIGKILL)
                        seen.update(worker=name, address=addr, pid=pid, key=str(hit[0]).split("#")[0],
                                    at=time.time(), checkpoint=ck[0].name)
                        return
            time.sleep(0.01)


def test01_killed_worker_resumes_its_compression_and_the_table_is_the_local_one(local, tmp_path):
    from distributed import LocalCluster

    cache_dir = _fresh_cache(local, tmp_path / "cache")
    cfg = P.EvalConfig(**SETTINGS, cache_dir=os.fspath(cache_dir), checkpoint_s=0.0)
    out = tmp_path / "out"
    seen, stop = {}, threading.Event()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, memory_limit=0,
                      dashboard_address=None) as lc:
        killer = threading.Thread(target=_kill_mid_compression,
                                  args=(lc.scheduler_address, out / "files" / ".checkpoints", seen, stop))
        killer.start()
        t0 = time.time()
        try:
            res = CL.evaluate(cfg, out, lc.scheduler_address, progress=False)
        finally:
            stop.set()
            killer.join()
    assert seen, "no compression was caught running"
    rec = {r["key"]: r for r in res["tasks"]}
    killed = rec[seen["key"]]
    print(f"\nkilled worker {seen['worker']} (pid {seen['pid']}) {seen['at'] - t0:.1f} s into the run, running "
          f"{seen['key']} (checkpoint {seen['checkpoint']}); the task finished on worker {killed['worker']} "
          f"(pid {killed['pid']}), resumed at texel {killed['value']['resumed_at']} of 256")
    assert killed["pid"] != seen["pid"] and killed["worked"]
    assert killed["value"]["resumed_at"] >= 16  # one batch at least came from the checkpoint
    # nothing but the copied material came from the cache (tasks whose values the killed worker held are run
    # again by the scheduler, from the cache, unseen by the client)
    assert {r["kind"] for r in res["tasks"] if not r["worked"]} <= {"synth", "resample"}
    assert res["assembled_here"] == []  # every step was a task on the cluster
    assert not list((out / "files" / ".checkpoints").glob("*.npz"))  # the checkpoint goes with its file
    assert_same_table(local / "out", out)


def _cli(out: Path, cache_dir: Path, *extra) -> subprocess.Popen:
    return subprocess.Popen([os.fspath(Path(sys.executable).parent / "mlvq"), "evaluate", *CLI, "--cache",
                             os.fspath(cache_dir), "-o", os.fspath(out), *extra], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def _finished(out: Path) -> list[Path]:
    """The compressions written (not the temporaries of those being written)."""
    folder = out / "files"
    return sorted(p for p in folder.glob("*.mlvq") if not p.name.startswith(".")) if folder.is_dir() else []


def _gone(pgid: int) -> None:
    """Wait until no process of group ``pgid`` is left (the workers die with their run, none is orphaned)."""
    deadline = time.monotonic() + 30
    while True:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return
        assert time.monotonic() < deadline, "processes of the killed run are still there"
        time.sleep(0.05)


def test02_killed_run_with_its_scheduler_resumes_from_the_cache(local, tmp_path):
    cache_dir = _fresh_cache(local, tmp_path / "cache")
    out = tmp_path / "out"
    child = _cli(out, cache_dir, "--cluster", "local:2")
    deadline = time.monotonic() + 300
    first = None
    while first is None:
        assert child.poll() is None, child.stderr.read().decode()[-3000:]
        assert time.monotonic() < deadline, "no compression finished"
        done = _finished(out)
        first = done[0] if done else None
        time.sleep(0.01)
    os.killpg(child.pid, signal.SIGKILL)  # client, scheduler, nannies and workers: the whole run
    child.communicate()
    _gone(child.pid)
    assert not (out / "table1.json").exists()
    kept = {p.name: os.stat(p) for p in _finished(out)}
    assert first.name in kept

    child = _cli(out, cache_dir, "--cluster", "local:2")
    stdout, stderr = child.communicate(timeout=600)
    assert child.returncode == 0, stderr.decode()[-3000:]
    for name, st in kept.items():  # finished before the kill: neither compressed again nor rewritten
        now = os.stat(out / "files" / name)
        assert (now.st_ino, now.st_mtime_ns) == (st.st_ino, st.st_mtime_ns)
    summary = [ln for ln in stdout.decode().splitlines() if ln.startswith("cluster:")]
    assert summary and "local:2, 2 workers (0, 1)" in summary[0]
    assert_same_table(local / "out", out)


# ----------------------------------------------------------------- the graph and the checks
def test03_graph_follows_the_data_flow(tmp_path):
    cfg = P.EvalConfig(materials=["wool", "metal"], texels=4, quality=[None, 0.6], schemes=(1, 4),
                       cache_dir=os.fspath(tmp_path / "cache"))
    g = G.build(G.worker_env(cfg, tmp_path / "out", P.Stages()))
    keys = list(g.tasks)
    for i, k in enumerate(keys):  # every dependency comes earlier: the graph is in an order of the data flow
        assert all(keys.index(d) < i for d in g.tasks[k].deps), k
    t = g.tasks
    assert t["wool/resample"].deps == ("wool/synth",)
    assert t["wool/compress/wool-4d-q0.6.mlvq"].deps == ("wool/resample",)
    assert t["metal/render/metal-1d.mlvq/bunny/envmap"].deps == ("metal/compress/metal-1d.mlvq",)
    assert set(t["wool/tensor/wool-1d.mlvq"].deps) == {"wool/resample", "wool/compress/wool-1d.mlvq"}
    base = set(t["wool/baselines"].deps)
    assert {k for k in keys if k.startswith(("wool/", "mask/")) and k != "wool/baselines"} == base
    n_img = 4
    assert sum(k.startswith("mask/") for k in keys) == n_img  # shared by the materials
    n_close = 2  # the close-up under each light (pipeline._closeups)
    assert t["metal/render/metal-1d.mlvq/closeup/point"].deps == ("metal/resample", "metal/compress/metal-1d.mlvq")
    assert t["wool/mask/closeup/envmap"].deps == ("wool/resample",)
    per = {"synth": 1, "resample": 1, "reference": 2 * (n_img + n_close), "compress": 4,
           "render": 4 * (n_img + n_close), "tensor": 4, "baselines": 1, "mask": n_close}
    for mat in ("wool", "metal"):
        for stage, n in per.items():
            assert sum(k.startswith(f"{mat}/{stage}/") or k == f"{mat}/{stage}" for k in keys) == n, (mat, stage)
    assert Path(g.env.cfg.cache_dir).is_absolute() and Path(g.env.out_dir).is_absolute()


def test04_clear_errors(tmp_path):
    for bad in ("local:0", "local:x", "local", ""):
        with pytest.raises(ConfigError, match="--cluster"):
            CL.parse(bad)
    assert CL.parse("local:3") == ("local", 3) and CL.parse("tcp://h:8786") == ("remote", "tcp://h:8786")
    # a worker that does not see the shared folder, or sees another one, is named with the fix
    probe = tmp_path / "probe"
    digests = CL._digests()
    assert "mount the shared folder" in CL._check_here(os.fspath(tmp_path / "missing"), "t", digests)
    probe.write_text("other")
    assert "another" in CL._check_here(os.fspath(probe), "t", digests)
    probe.write_text("t")
    assert CL._check_here(os.fspath(probe), "t", digests) is None
    assert "other project sources" in CL._check_here(os.fspath(probe), "t", {**digests, "encoder": "0" * 64})
    cfg = P.EvalConfig(**SETTINGS, cache_dir=os.fspath(tmp_path / "cache"))
    with pytest.raises(ConfigError, match="default compression stage"):
        CL.evaluate(cfg, tmp_path / "out", "local:1", P.Stages(compress=lambda *a, **k: None), progress=False)
