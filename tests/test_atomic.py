"""Temporary files of atomic writes: a killed writer's are swept by the next write, a live writer's never;
SIGTERM unwinds every command and every pool worker, so they leave none.

Real processes throughout: writers are separate interpreters killed with real
signals, and the command under SIGTERM is ``mlvq synth`` rendering a material.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from btfcore import atomic

ROOT = Path(__file__).resolve().parents[1]

# A writer that opens an atomic write of argv[1], says so on stdout, and waits to be killed.
WRITER = textwrap.dedent('''
    import sys, time
    from btfcore.atomic import atomic_open
    with atomic_open(sys.argv[1]) as f:
        f.write(b"x" * 1000)
        f.flush()
        print("open", flush=True)
        time.sleep(600)
''')


def _writer(target):
    p = subprocess.Popen([sys.executable, "-c", WRITER, os.fspath(target)], cwd=ROOT, stdout=subprocess.PIPE,
                         text=True)
    assert p.stdout.readline().strip() == "open"
    return p


def _parts(folder, name):
    return sorted(p.name for p in Path(folder).iterdir() if p.name.startswith(f".{name}.") and ".part" in p.name)


def test01_a_killed_writers_file_is_swept_a_live_writers_is_not(tmp_path):
    target = tmp_path / "big.btfc"
    killed = _writer(target)
    killed.send_signal(signal.SIGKILL)  # no handler runs: its temporary stays
    killed.wait()
    left = _parts(tmp_path, "big.btfc")
    assert len(left) == 1 and f"-{killed.pid}." in left[0]
    assert atomic.stale(tmp_path) == [tmp_path / left[0]]
    live = _writer(target)  # its own write of the target sweeps the killed one's first
    try:
        now = _parts(tmp_path, "big.btfc")
        assert len(now) == 1 and f"-{live.pid}." in now[0]
        assert atomic.stale(tmp_path) == []  # a live writer's file is not stale
        killed = _writer(target)  # a second writer of the same target, killed beside the live one
        killed.send_signal(signal.SIGKILL)
        killed.wait()
        assert len(_parts(tmp_path, "big.btfc")) == 2
        with atomic.atomic_open(target) as f:
            f.write(b"done")
        assert target.read_bytes() == b"done"
        now = _parts(tmp_path, "big.btfc")
        assert len(now) == 1 and f"-{live.pid}." in now[0]  # only the live writer's remains
        # another target's leftovers are not this write's business, but a folder sweep takes them
        other = _writer(tmp_path / "other.npy")
        other.send_signal(signal.SIGKILL)
        other.wait()
        with atomic.atomic_open(target) as f:
            f.write(b"again")
        assert len(_parts(tmp_path, "other.npy")) == 1
        assert atomic.sweep(tmp_path) == (1, 1000) and not _parts(tmp_path, "other.npy")
        assert len(_parts(tmp_path, "big.btfc")) == 1  # the live one, still
    finally:
        live.kill()
        live.wait()


def test02_names_not_ours_are_never_swept(tmp_path):
    """Only names of the writer's exact form, from this host, with a dead pid, are removed."""
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    host = atomic.temp_prefix("x").split(".")[2].rsplit("-", 1)[0]
    keep = [f".a.btfc.otherhost-{dead}.abcd1234.part.btfc",   # another host's writer
            f".a.btfc.{host}-{dead}.part.btfc",               # not the writer's form
            f"a.btfc.{host}-{dead}.abcd1234.part.btfc",       # not hidden
            ".a.btfc.abcd1234.part.btfc"]                     # an older writer's name: no pid to check
    for n in keep:
        (tmp_path / n).write_bytes(b"k")
    gone = tmp_path / f".a.btfc.{host}-{dead}.abcd1234.part.btfc"
    gone.write_bytes(b"g")
    assert atomic.sweep(tmp_path) == (1, 1)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(keep)


def test03_sigterm_stops_a_command_without_leaving_its_temporary(tmp_path):
    """``mlvq synth`` under SIGTERM mid-render: exit 130, no output, no temporary (cli installs the
    handler for every command; before, only ``compress`` had one and a killed synth left its file)."""
    out = tmp_path / "w.btfc"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    p = subprocess.Popen([sys.executable, "-m", "compressor.cli", "synth", "wool", "-o", os.fspath(out),
                          "--texels", "16"], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    while not _parts(tmp_path, "w.btfc"):
        assert p.poll() is None, p.communicate()
        assert time.monotonic() - t0 < 120
        time.sleep(0.05)
    time.sleep(0.5)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "mlvq: interrupted" in err.decode()
    assert not out.exists() and not _parts(tmp_path, "w.btfc")


def _write_and_wait(args):
    target, ready = args
    from btfcore.atomic import atomic_open

    with atomic_open(target) as f:
        f.write(b"x")
        f.flush()
        Path(ready).write_text("1")
        time.sleep(600)


def test04_a_terminated_pool_worker_removes_its_temporary(tmp_path):
    """``Pool.terminate()`` (the parent interrupted) sends SIGTERM; the worker unwinds like Ctrl-C."""
    from compressor.workers import spawn_pool

    target, ready = tmp_path / "w.mlvq", tmp_path / "ready"
    with spawn_pool(1) as pool:
        res = pool.map_async(_write_and_wait, [(os.fspath(target), os.fspath(ready))])
        t0 = time.monotonic()
        while not ready.exists():
            assert time.monotonic() - t0 < 120 and not res.ready()
            time.sleep(0.05)
        assert len(_parts(tmp_path, "w.mlvq")) == 1
        pool.terminate()
        pool.join()
    assert not target.exists() and not _parts(tmp_path, "w.mlvq")


def test05_the_evaluation_sweeps_its_folders_and_says_so(tmp_path, capsys):
    from compressor.evaluate import pipeline as P

    cache_dir = tmp_path / "cache"
    target = cache_dir / "materials" / "m.btfc"
    target.parent.mkdir(parents=True)
    killed = _writer(target)
    killed.send_signal(signal.SIGKILL)
    killed.wait()
    P._sweep_killed_runs(P.EvalConfig(cache_dir=cache_dir), tmp_path / "out")
    assert not _parts(target.parent, "m.btfc")
    assert f"removed 1 temporary file(s) of killed runs (0.00 GB) from {cache_dir}" in capsys.readouterr().err


def test06_a_full_disk_names_the_target_and_leaves_nothing(tmp_path, capsys, monkeypatch):
    # /dev/full is the kernel's own full disk: every write to it fails with a real ENOSPC, as a full
    # partition does; the write below goes there, as numpy's save of a cache entry did on a full disk
    if not os.path.exists("/dev/full"):
        import pytest
        pytest.skip("no /dev/full on this system")
    target = tmp_path / "render.npy"
    try:
        with atomic.atomic_path(target) as tmp:
            Path(tmp).write_bytes(b"y" * 10)
            with open("/dev/full", "wb", buffering=0) as f:
                f.write(b"x" * 4096)
    except atomic.DiskFullError as e:
        assert e.filename == os.fspath(target)
        assert "no space left" in str(e)
        assert isinstance(e.__cause__, OSError) and e.__cause__.errno == 28
    else:
        raise AssertionError("a write to /dev/full did not fail")
    assert list(tmp_path.iterdir()) == []  # neither the target nor the temporary

    # the command line turns it into one line naming the file, exit status 2, no traceback: main runs
    # a command whose atomic write meets the same real ENOSPC
    from compressor import cli

    def fills_the_disk(args):
        with atomic.atomic_open(tmp_path / "table1.json") as f, open("/dev/full", "wb", buffering=0) as g:
            f.write(b"{}")
            g.write(b"x")

    args = cli.build_parser().parse_args(["info", "x.mlvq"])
    args.func = fills_the_disk
    monkeypatch.setattr(cli, "build_parser", lambda: type("Parser", (), {"parse_args": lambda self, a: args})())
    assert cli.main([]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"mlvq: error: {tmp_path / 'table1.json'}: no space left on device")
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []
