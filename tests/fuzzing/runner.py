"""Run fuzz cases in a worker process, with a deadline and a memory bound per case.

The worker generates each case itself from ``(reader, seed)`` (so only two
names cross the pipe), writes it under a scratch folder (``/dev/shm`` where it
exists), resets its peak-RSS counter (``/proc/self/clear_refs``), judges it
(:func:`fuzzing.judge`) and reports the outcome, the time and the peak
resident memory the case added.  The parent waits at most ``deadline``
seconds for each answer; a worker that takes longer is killed (outcome
``deadline``) and a new one started.  The worker's address space is capped
(``RLIMIT_AS``, ``address_space`` bytes above what it uses after warming up),
so a reader that tries to allocate gigabytes gets a ``MemoryError``
(outcome ``memory``) instead of the machine's swap; and a case whose peak
resident memory grows by more than ``MEMORY_BASE + MEMORY_PER_BYTE * input
bytes`` is a ``memory`` failure too, even if the allocation succeeded.
"""
from __future__ import annotations

import collections
import json
import multiprocessing as mp
import os
import re
import time

#: Peak resident memory a case may add: a fixed allowance (decoder temporaries, the
#: interpreter's arenas) plus a multiple of the input's size (a 1-bit Huffman code decodes a
#: byte into 8 uint32 indices plus int64 temporaries; an image decodes to float32 RGB).
MEMORY_BASE = 64 << 20
MEMORY_PER_BYTE = 256
DEADLINE_S = 5.0
ADDRESS_SPACE = 1 << 30


def memory_bound(nbytes: int) -> int:
    return MEMORY_BASE + MEMORY_PER_BYTE * nbytes


def _status_kb(key):
    m = re.search(rf"^{key}:\s+(\d+) kB", open("/proc/self/status").read(), re.M)
    return int(m.group(1)) if m else 0


def _reset_peak():
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _worker(conn, address_space, root, readers):
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import resource
    import shutil

    import fuzzing

    try:
        import OpenEXR

        OpenEXR.set_global_thread_count(0)  # one core per worker (CPU discipline)
    except Exception:  # noqa: BLE001
        pass
    # OpenEXR's C library reports every corrupt chunk on stdout and stderr; keep the bench's log readable.
    fd = os.open(os.path.join(root, "output.log"), os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    # Warm up every reader on its first base file (imports, thread pools, plugin tables) before
    # the address space is capped, so the cap measures the cases, not the libraries.
    for r in readers:
        c = fuzzing.make_case(r, -1)
        fuzzing.judge(r, c.write(os.path.join(root, "warm")))
    if address_space:
        vm = _status_kb("VmSize") * 1024
        resource.setrlimit(resource.RLIMIT_AS, (vm + address_space, vm + address_space))
    can_peak = _reset_peak()
    conn.send(("ready", can_peak))
    case_dir = os.path.join(root, "case")
    while True:
        msg = conn.recv()
        if msg is None:
            break
        reader, seed = msg
        shutil.rmtree(case_dir, ignore_errors=True)  # a case that fails to generate leaves nothing behind
        try:
            case = fuzzing.make_case(reader, seed)
            path = case.write(case_dir)
        except Exception as e:  # noqa: BLE001  (a mutator bug, reported as such)
            conn.send(("case", f"case generation: {type(e).__name__}: {e}", 0))
            conn.send((seed, "failure", f"case generation: {type(e).__name__}: {e}", 0.0, 0, 0, ""))
            continue
        conn.send(("case", case.how, case.nbytes))   # so the parent knows the case if this one never returns
        rss0 = _status_kb("VmRSS")
        _reset_peak()
        t0 = time.perf_counter()
        try:
            status, detail = fuzzing.judge(reader, path)
        except fuzzing.Failure as f:
            status, detail = "failure", f"{f.kind}: {f.detail}"
        except MemoryError:
            status, detail = "failure", "memory: MemoryError outside the reader"
        dt = time.perf_counter() - t0
        peak = max(0, _status_kb("VmHWM") - rss0) * 1024 if can_peak else 0
        conn.send((seed, status, detail, dt, peak, case.nbytes, case.how))


class Summary:
    """Outcomes of one reader's run."""

    def __init__(self, reader):
        self.reader = reader
        self.counts = collections.Counter()
        self.fields = collections.Counter()
        self.failures = []
        self.cases = 0
        self.wall_s = 0.0
        self.max_case_s = 0.0
        self.max_peak = 0
        self.case_bytes = 0

    def add(self, seed, status, detail, dt, peak, nbytes, how):
        self.cases += 1
        self.case_bytes += nbytes
        if status == "loaded" or status == "refused":
            if peak > memory_bound(nbytes):
                status, detail = "failure", f"memory: peak {peak / 2 ** 20:.1f} MiB for {nbytes} input bytes"
        self.counts[status] += 1
        if status == "refused":
            self.fields[detail] += 1
        if status == "failure":
            self.failures.append({"reader": self.reader, "seed": seed, "failure": detail, "how": how,
                                  "seconds": round(dt, 3), "peak_bytes": peak, "input_bytes": nbytes})
        self.max_case_s = max(self.max_case_s, dt)
        self.max_peak = max(self.max_peak, peak)

    def line(self) -> str:
        return (f"{self.reader} fuzz: {self.cases} cases, {self.counts['loaded']} loaded, {self.counts['refused']} "
                f"refused, {len(self.failures)} failures, {self.wall_s:.1f} s")

    def assert_clean(self, min_fields: int) -> None:
        """No failure, some cases loaded and some refused, and the refusals came from ``min_fields`` distinct
        checks at least (a structure-aware fuzzer reaches past the first one)."""
        assert self.failures == [], self.failures[:3]
        assert self.counts["loaded"] > self.cases // 20 and self.counts["refused"] > self.cases // 5, self.counts
        assert len(self.fields) >= min_fields, self.fields.most_common()

    def as_dict(self) -> dict:
        return {"reader": self.reader, "cases": self.cases, "loaded": self.counts["loaded"],
                "refused": self.counts["refused"], "failures": len(self.failures), "wall_s": round(self.wall_s, 1),
                "cases_per_s": round(self.cases / self.wall_s, 1) if self.wall_s else None,
                "max_case_s": round(self.max_case_s, 3), "max_peak_mib": round(self.max_peak / 2 ** 20, 1),
                "mean_input_bytes": round(self.case_bytes / max(1, self.cases)),
                "refusal_fields": len(self.fields), "top_refusals": self.fields.most_common(8),
                "failure_list": self.failures[:50]}


class Runner:
    """One worker process at a time; restarted after a deadline or a crash.

    ``save``: a folder; every failing case's input is copied there (``<reader>/seed-<n>/input``)
    with a ``failure.json``, straight from the worker's scratch folder (so a case that hung or
    crashed is kept too).
    """

    def __init__(self, readers, deadline: float = DEADLINE_S, address_space: int = ADDRESS_SPACE, scratch=None,
                 save=None):
        import tempfile

        self.readers = tuple(readers)
        self.deadline = deadline
        self.address_space = address_space
        base = scratch or ("/dev/shm" if os.path.isdir("/dev/shm") else None)
        self.root = tempfile.mkdtemp(prefix="fuzz-", dir=base)
        self.save = save
        self.proc = self.conn = None
        self.peak_measured = None
        self.restarts = 0
        self.saved = []

    def _start(self):
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        env = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
        for k in env:
            os.environ[k] = "1"
        try:
            self.proc = ctx.Process(target=_worker, args=(child, self.address_space, self.root, self.readers),
                                    daemon=True)
            self.proc.start()
        finally:
            for k, v in env.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        child.close()
        self.conn = parent
        if not parent.poll(300):
            raise RuntimeError("fuzz worker did not start within 300 s")
        _, self.peak_measured = parent.recv()

    def _kill(self):
        if self.proc is not None:
            self.proc.kill()
            self.proc.join()
        self.proc = self.conn = None

    def close(self):
        import shutil

        if self.conn is not None:
            try:
                self.conn.send(None)
                self.proc.join(5)
            except (BrokenPipeError, OSError):
                pass
        self._kill()
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def case(self, reader: str, seed: int) -> tuple:
        """Run one case: ``(seed, status, detail, seconds, peak_bytes, input_bytes, how)``."""
        if self.proc is None:
            self._start()
        t0 = time.perf_counter()
        how, nbytes = "(case not generated)", 0
        try:
            self.conn.send((reader, seed))
            if self.conn.poll(self.deadline):
                _, how, nbytes = self.conn.recv()
                if self.conn.poll(max(0.0, self.deadline - (time.perf_counter() - t0))):
                    return self.conn.recv()
            kind = f"deadline: no answer within {self.deadline:g} s"
        except (EOFError, BrokenPipeError, ConnectionResetError, OSError):
            self.proc.join(5)
            kind = f"crash: the worker died (exit code {self.proc.exitcode})"
        dt = time.perf_counter() - t0
        self._kill()
        self.restarts += 1
        return seed, "failure", kind, dt, 0, nbytes, how

    def run(self, reader: str, seeds, progress=None) -> Summary:
        """Every seed of ``seeds``; ``progress(summary)`` is called after each case."""
        s = Summary(reader)
        t0 = time.perf_counter()
        for seed in seeds:
            n = len(s.failures)
            s.add(*self.case(reader, seed))
            if self.save and len(s.failures) > n:
                self.saved.append(self._save(s.failures[-1]))
            if progress is not None:
                progress(s)
        s.wall_s = time.perf_counter() - t0
        return s

    def _save(self, failure) -> str:
        import shutil

        d = os.path.join(self.save, failure["reader"], f"seed-{failure['seed']}")
        shutil.rmtree(d, ignore_errors=True)
        src = os.path.join(self.root, "case")
        if os.path.isdir(src):
            shutil.copytree(src, os.path.join(d, "input"), symlinks=True)
        os.makedirs(d, exist_ok=True)
        with open(os.path.join(d, "failure.json"), "w") as fh:
            json.dump(failure, fh, indent=1)
        return d
