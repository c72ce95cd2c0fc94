"""Structure-aware fuzzing of every reader: 100,000 cases each, in a worker with a deadline and a memory bound.

Usage::

    /work/bin/heavy .venv/bin/python bench/fuzz.py                      # 100,000 cases x 6 readers
    .venv/bin/python bench/fuzz.py --cases 2000 --readers mlvq,exr        # a quick look
    .venv/bin/python bench/fuzz.py --resume                               # skip readers already done

Readers: ``mlvq`` (read_mlvq and the numpy decoder), ``btfc`` (open_btf and
check_data), ``fmf`` (UBO2014 ``.btf``), ``ubo2003`` (image folders: JPEG,
PNG, EXR and RGBE images, UBO2003/UTIA/ATRIUM layouts), ``rgbe`` (``.hdr``)
and ``exr``.  The mutators, the base files and the judge are the suite's
(``tests/fuzzing/``); a case is ``(reader, seed)`` and is regenerated exactly
from those two names.

Every case ends as ``loaded`` (every value finite and within its bound),
``refused`` (``BTFFormatError`` naming the file and a field) or ``failure``
(any other exception or warning, a non-finite or out-of-bound value, more
than ``--deadline`` seconds, a MemoryError under the worker's address-space
cap, or more peak memory than ``64 MiB + 256 x input bytes``).  Failing
inputs are written under ``OUT/failures/<reader>/seed-<n>/`` with a
``failure.json``; per-reader results go to ``OUT/<reader>.json`` as each
reader finishes (``--resume`` skips those), and the table to ``OUT/summary.md``.
The exit status is 1 when any case failed.

Once the readers are fixed, ``--adopt OUT/failures`` judges every saved
failure again and copies each one that now loads or is refused into
``tests/data/fuzz/<reader>/seed-<n>/`` (its ``input/`` and a ``case.json``
with the mutation, the failure seen and the outcome expected now), where
``tests/test_fuzz_regressions.py`` checks it on every run.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))   # the shared mutators (tests/fuzzing/)
sys.path.insert(0, ROOT)

import fuzzing  # noqa: E402
from fuzzing import runner  # noqa: E402

import _record  # noqa: E402  bench/_record.py: the figures kept as docs/results/NAME.json


def _loadavg() -> str:
    try:
        return " ".join(open("/proc/loadavg").read().split()[:3])
    except OSError:
        return "?"


def _row(d) -> str:
    return (f"| {d['reader']} | {d['cases']:,} | {d['loaded']:,} | {d['refused']:,} | {d['failures']} | "
            f"{d['wall_s']:.0f} | {d['cases_per_s']:.0f} | {d['max_case_s']:.2f} | {d['max_peak_mib']:.1f} |")


HEADER = ("| reader | cases | loaded | refused | failures | wall s | cases/s | slowest case s | peak MiB |\n"
          "|---|---|---|---|---|---|---|---|---|")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=100_000, help="cases per reader (default 100,000)")
    ap.add_argument("--readers", default=",".join(fuzzing.READERS), help="comma-separated subset of "
                    + ", ".join(fuzzing.READERS))
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--deadline", type=float, default=runner.DEADLINE_S, help="seconds per case (default 5)")
    ap.add_argument("-o", "--out", default=os.path.join(ROOT, ".cache", "fuzz"), help="results and failing inputs "
                    "(default .cache/fuzz)")
    ap.add_argument("--resume", action="store_true", help="skip readers whose OUT/<reader>.json exists")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--adopt", metavar="FAILURES", help="turn the saved failures under FAILURES into regression "
                    "cases under tests/data/fuzz/ (only those the readers now handle)")
    _record.add_option(ap, "fuzz")
    args = ap.parse_args(argv)
    if args.adopt:
        return adopt(args.adopt)
    started = _record.start()
    readers = [r.strip() for r in args.readers.split(",") if r.strip()]
    unknown = sorted(set(readers) - set(fuzzing.READERS))
    if unknown:
        ap.error(f"unknown readers: {', '.join(unknown)}")
    os.makedirs(args.out, exist_ok=True)
    from tqdm import tqdm

    print(f"bench/fuzz.py: {args.cases:,} cases per reader, seeds {args.first_seed}..{args.first_seed + args.cases - 1}, "
          f"deadline {args.deadline:g} s, memory bound {runner.MEMORY_BASE >> 20} MiB + {runner.MEMORY_PER_BYTE} "
          f"x input bytes, address space cap +{runner.ADDRESS_SPACE >> 20} MiB; load average {_loadavg()}",
          flush=True)
    results, failed = [], 0
    t_all = time.perf_counter()
    with runner.Runner(readers, deadline=args.deadline, save=os.path.join(args.out, "failures")) as run:
        for reader in readers:
            out = os.path.join(args.out, f"{reader}.json")
            if args.resume and os.path.exists(out):
                results.append(json.load(open(out)))
                print(f"{reader}: done before ({out})", flush=True)
                continue
            load0 = _loadavg()
            bar = tqdm(total=args.cases, desc=f"fuzz {reader}", unit="case", disable=args.no_progress,
                       mininterval=2.0, smoothing=0.05)

            def progress(s, bar=bar):
                bar.update(1)
                if s.failures and s.cases % 50 == 0:
                    bar.set_postfix(failures=len(s.failures))

            s = run.run(reader, range(args.first_seed, args.first_seed + args.cases), progress)
            bar.close()
            d = s.as_dict()
            d.update(load_before=load0, load_after=_loadavg(), deadline_s=args.deadline,
                     first_seed=args.first_seed, memory_bound=f"{runner.MEMORY_BASE >> 20} MiB + "
                     f"{runner.MEMORY_PER_BYTE} x input bytes", peak_measured=run.peak_measured,
                     worker_restarts=run.restarts)
            with open(out, "w") as f:
                json.dump(d, f, indent=1)
            results.append(d)
            failed += len(s.failures)
            print(HEADER.splitlines()[0] + "\n" + _row(d), flush=True)
            for f in s.failures[:10]:
                print(f"  FAILURE seed {f['seed']}: {f['failure'][:300]}\n    case: {f['how'][:200]}", flush=True)
    table = "\n".join([HEADER] + [_row(d) for d in results])
    text = (f"{table}\n\nTotal {sum(d['cases'] for d in results):,} cases in "
            f"{time.perf_counter() - t_all:.0f} s this run; load average at the end {_loadavg()}.\n")
    with open(os.path.join(args.out, "summary.md"), "w") as f:
        f.write(text)
    print("\n" + text, flush=True)
    cols = ["reader", "cases", "loaded", "refused", "failures", "wall s", "cases/s", "slowest case s", "peak MiB"]
    _record.save(args.record, {"cases_per_reader": args.cases, "first_seed": args.first_seed,
                               "deadline_s": args.deadline,
                               "readers": results},
                 {"fuzz": _record.table(cols, [(d["reader"], d["cases"], d["loaded"], d["refused"],
                                                d["failures"],
                                                round(d["wall_s"]), round(d["cases_per_s"]), round(d["max_case_s"], 2),
                                                round(d["max_peak_mib"], 1)) for d in results],
                                        f"Seeds {args.first_seed} to {args.first_seed + args.cases - 1} of every "
                                        "reader; peak MiB: the largest traced allocation of one case.")}, started)
    return 1 if failed or any(d["failures"] for d in results) else 0


def adopt(failures: str) -> int:
    """Copy every saved failure that the readers now handle into tests/data/fuzz/; 1 if any still fails."""
    import shutil

    dest_root = os.path.join(ROOT, "tests", "data", "fuzz")
    still = 0
    for reader in sorted(os.listdir(failures)):
        for name in sorted(os.listdir(os.path.join(failures, reader))):
            src = os.path.join(failures, reader, name)
            meta = json.load(open(os.path.join(src, "failure.json")))
            inp = os.path.join(src, "input")
            if not os.path.isdir(inp) or not os.listdir(inp):
                print(f"{reader}/{name}: no input saved ({meta['failure'][:80]}): a mutator's failure, not a reader's")
                continue
            path = inp if getattr(fuzzing.FORMATS[reader], "FOLDER", False) else \
                os.path.join(inp, os.listdir(inp)[0])
            try:
                outcome = list(fuzzing.judge(reader, path))
            except fuzzing.Failure as f:
                print(f"{reader}/{name}: still fails: {f}"[:300])
                still += 1
                continue
            dest = os.path.join(dest_root, reader, name)
            shutil.rmtree(dest, ignore_errors=True)
            shutil.copytree(inp, os.path.join(dest, "input"), symlinks=True)
            case = {"reader": reader, "seed": meta["seed"], "how": meta["how"], "found": meta["failure"][:600],
                    "expect": outcome}
            with open(os.path.join(dest, "case.json"), "w") as f:
                json.dump(case, f, indent=1)
            print(f"{reader}/{name}: now {outcome[0]} ({outcome[1]}); kept as {os.path.relpath(dest, ROOT)}")
    return 1 if still else 0


if __name__ == "__main__":
    sys.exit(main())
