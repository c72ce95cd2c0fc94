"""Any import order works: Dr.Jit's libLLVM is wired when the environment's Python starts.

Issue 17 item 1.  The README's Python example sets the LLVM variant *before*
``import mitsuba_btf``; with the wiring done on import only, Dr.Jit loaded
Debian's LLVM 14/15 and aborted ("LLVM ERROR: Cannot select ... fminimum").
The installed ``mitsuba_btf_llvm.pth`` (``setup.py``) now sets
``DRJIT_LIBLLVM_PATH`` at interpreter start.  Every check runs in a fresh
interpreter of this environment with the variable removed from its
environment (this process has it already).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV_VAR = "DRJIT_LIBLLVM_PATH"


def _clean_env(**extra):
    env = {k: v for k, v in os.environ.items() if k != ENV_VAR and k != "PYTHONPATH"}
    env.update(extra)
    return env


def _installed_pth():
    """The .pth in this environment's site-packages, listed by the installed mitsuba-btf (or a skip)."""
    import sysconfig
    from importlib import metadata

    site = sysconfig.get_path("purelib")
    dists = [d for d in metadata.distributions(path=[site]) if d.metadata["Name"] == "mitsuba-btf"]
    if not dists:
        pytest.skip("mitsuba-btf is not installed in this environment (make venv installs it)")
    listed = [f for f in (dists[0].files or []) if f.name == "mitsuba_btf_llvm.pth"]
    assert listed, "the installed mitsuba-btf lists no mitsuba_btf_llvm.pth (setup.py's data file)"
    return Path(dists[0].locate_file(listed[0])).resolve()


def readme_snippet() -> str:
    """The first Python block of the README's "In Mitsuba" section, verbatim."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("### In Mitsuba", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test01_readme_snippet_runs_verbatim_in_a_fresh_interpreter(tmp_path):
    """The README's example (variant set before ``import mitsuba_btf``) renders instead of aborting."""
    code = readme_snippet()
    assert code.index("set_variant") < code.index("import mitsuba_btf"), "the snippet no longer tests the order"
    # What the snippet names: the bundled scenes and a compressed material in the working folder.
    os.symlink(ROOT / "scenes", tmp_path / "scenes")
    for name in re.findall(r'btf="([^"]+\.mlvq)"', code):
        shutil.copy(ROOT / "tests" / "data" / "regression_wool.mlvq", tmp_path / name)
    check = "\nimport numpy as _np\n_a = _np.array(img)\nprint('image', _a.shape, float(_a.mean()), bool(_np.isfinite(_a).all()))\n"
    r = subprocess.run([sys.executable, "-c", code + check], cwd=tmp_path, env=_clean_env(), capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, f"exit {r.returncode}\n{r.stderr[-3000:]}"
    line = [x for x in r.stdout.splitlines() if x.startswith("image")][-1]
    m = re.match(r"image \((\d+), (\d+), 3\) (\S+) (True|False)", line)
    assert m and m.group(4) == "True" and float(m.group(3)) > 1e-3, line  # a lit bunny, all pixels finite


def test02_the_variable_is_set_at_interpreter_start_and_a_users_setting_wins(tmp_path):
    pth = _installed_pth()
    probe = "import os, sys; print(os.environ.get('DRJIT_LIBLLVM_PATH')); print('drjit' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=_clean_env(), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    path, drjit_loaded = r.stdout.split()
    from btfcore import llvm

    assert path == llvm.find_libllvm() and os.path.isfile(path), (path, llvm.find_libllvm())
    assert "libLLVM" in path and drjit_loaded == "False"  # set before anything imports Dr.Jit
    # The user's own setting is left alone (even one that does not exist: it is theirs).
    mine = str(tmp_path / "my-libLLVM.so")
    r = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=_clean_env(**{ENV_VAR: mine}),
                       capture_output=True, text=True, timeout=120)
    assert r.stdout.split()[0] == mine, r.stdout
    # And the hook is the installed file of this environment's site-packages.
    import sysconfig

    assert pth.parent == Path(sysconfig.get_path("purelib")).resolve(), pth


def test03_without_the_hook_the_wiring_is_still_done_on_import(tmp_path):
    """``python -S`` skips site-packages' .pth files: a checkout on PYTHONPATH still wires on ``import mitsuba_btf``
    (the plugin calls :func:`btfcore.llvm.configure` itself before it imports Mitsuba)."""
    probe = ("import sys; sys.path[:0] = %r\nimport os; assert 'DRJIT_LIBLLVM_PATH' not in os.environ\n"
             "import mitsuba_btf; print(os.environ['DRJIT_LIBLLVM_PATH'])" % ([str(ROOT)] + _site_dirs(),))
    r = subprocess.run([sys.executable, "-S", "-c", probe], cwd=tmp_path, env=_clean_env(), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "libLLVM" in r.stdout


def _site_dirs():
    import sysconfig

    return [sysconfig.get_path("purelib")]
