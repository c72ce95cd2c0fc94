"""Do two commits compress a BTF to the same ``.mlvq`` bytes?

A long evaluation's cache is keyed on the encoder's source digest, so any
change to it (a module moved, a docstring edited) makes a resumed run redo
every compression.  When the change is known to keep the outputs, the run
can instead be finished at the commit that made the cache
(docs/results.md, "Long runs").  This script is that check: it compresses
one BTF with the checkout it runs from and with ``--rev`` (a temporary git
worktree, same virtual environment) and compares header and payload, the
metadata (timings, source digest) aside::

    python tools/same_outputs.py --rev 9905d1a wool16.btfc --schemes 2d 4d

Exit status 0 when every scheme's file is the same, 1 otherwise.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def compress(tree: Path, btf: Path, scheme: str, out: Path) -> None:
    """``mlvq compress`` run from ``tree``'s sources (PYTHONPATH first), one thread."""
    env = {**os.environ, "PYTHONPATH": os.fspath(tree), "OMP_NUM_THREADS": "1"}
    subprocess.run([sys.executable, "-m", "compressor.cli", "compress", os.fspath(btf), "--scheme", scheme,
                    "-o", os.fspath(out)], cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL)


def body(path: Path) -> tuple[dict, bytes]:
    """The header without its metadata, and the payload after the header."""
    from btfcore.mlvq_format import read_header

    header, start, _ = read_header(path)
    return {k: v for k, v in header.items() if k != "metadata"}, path.read_bytes()[start:]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("btf", type=Path, help="a BTF mlvq compress accepts (a small one: 16 x 16 texels take seconds)")
    ap.add_argument("--rev", required=True, help="the other commit")
    ap.add_argument("--schemes", nargs="+", default=["2d", "4d"])
    a = ap.parse_args(argv)
    btf = a.btf.resolve()
    same = True
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        other = tmp / "tree"
        subprocess.run(["git", "-C", os.fspath(ROOT), "worktree", "add", "--detach", os.fspath(other), a.rev],
                       check=True, capture_output=True)
        try:
            for s in a.schemes:
                here, there = tmp / f"here-{s}.mlvq", tmp / f"there-{s}.mlvq"
                compress(ROOT, btf, s, here)
                compress(other, btf, s, there)
                (ha, pa), (hb, pb) = body(here), body(there)
                ok = ha == hb and pa == pb
                same &= ok
                print(f"{s}: {'same' if ok else 'DIFFERENT'} header and payload ({len(pa):,} B of payload)")
        finally:
            subprocess.run(["git", "-C", os.fspath(ROOT), "worktree", "remove", "--force", os.fspath(other)],
                           check=False, capture_output=True)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
