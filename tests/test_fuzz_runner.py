"""The fuzz harness itself can fail: every kind of failure of a reader is caught and its input saved.

A deliberately broken reader (:mod:`fuzzing.selftest`) hangs, allocates 4 GiB,
touches 160 MiB, kills its process, returns NaN, raises a stray exception,
refuses naming another file and overflows silently; the worker
(:mod:`fuzzing.runner`, the one ``bench/fuzz.py`` uses) must report each as a
failure of the right kind, survive it (a fresh worker after a hang or a
crash), and copy the failing input out of its scratch folder.
"""
from __future__ import annotations

import json

import fuzzing
from fuzzing import runner, selftest

WANT = {"ok": "loaded", "refuse": "refused", "hang": "deadline", "huge": "memory", "rss": "memory",
        "crash": "crash", "nan": "non-finite", "keyerror": "exception", "otherfile": "refusal names another file",
        "warning": "exception"}


def test01_every_failure_kind_is_caught_and_saved(tmp_path):
    with runner.Runner(["selftest"], deadline=2.0, save=str(tmp_path)) as run:
        s = run.run("selftest", range(len(selftest.ACTIONS)))
        restarts = run.restarts
    got = {}
    for seed, action in enumerate(selftest.ACTIONS):
        f = next((f for f in s.failures if f["seed"] == seed), None)
        got[action] = f["failure"].split(":")[0] if f else ("refused" if action == "refuse" else "loaded")
    assert got == WANT
    assert s.counts == {"loaded": 1, "refused": 1, "failure": len(WANT) - 2}
    assert restarts == 2                                  # the hang and the crash
    for f in s.failures:
        d = tmp_path / "selftest" / f"seed-{f['seed']}"
        assert (d / "input" / "case.bin").read_bytes() == selftest.ACTIONS[f["seed"]].encode()
        assert json.loads((d / "failure.json").read_text())["seed"] == f["seed"]


def test02_cases_are_reproducible_from_their_names():
    for reader in fuzzing.READERS:
        a, b = fuzzing.make_case(reader, 12345), fuzzing.make_case(reader, 12345)
        assert a.files == b.files and a.how == b.how, reader
        assert fuzzing.make_case(reader, 12346).files != a.files, reader
