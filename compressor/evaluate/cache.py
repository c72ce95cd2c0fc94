"""What the evaluation's finished work is stored under, and when it may be reused.

A long evaluation (``mlvq evaluate --texels 256``: hours) is often
interrupted, so every piece of finished work is kept on disk the moment it
finishes, written atomically (:mod:`btfcore.atomic`), and found again by
a key that names everything its result depends on:

========================  =====================================================  ==============================
work                      key                                                    stored as
========================  =====================================================  ==============================
material                  name, texels, spp, seed, digest of the renderer's      ``materials/<stem>.btfc`` and
                          source (:func:`synth_digest`)                          ``.resampled.btfc``
compression               resampled file's identity, scheme, quality, the        the ``.mlvq`` itself (its
                          encoder's settings and the digest of its source        metadata, :func:`tag`)
                          (:func:`encoder_key`)
render                    the BTF file's identity, scene, light, spp,            ``renders/<hash>.npy``
                          resolution, seed, variant, render stage, digest of
                          the plugin's source and the scenes
object mask               scene, light, resolution, variant, plugin digest       ``masks/<hash>.npy``
tensor errors             both files' identities, digest of the metrics           ``tensor/<hash>.json``
baseline rows             resampled identity, budgets, baselines' digest         ``baselines/<hash>.json``
========================  =====================================================  ==============================

A file's identity is its resolved path, size and modification time: a file
rewritten in place (re-rendered, recompressed) misses.  A source digest is
the SHA-256 of the Python modules that produce the result, found by
following their imports inside the project (:func:`module_closure`), plus
the data files they load (the OpenCL kernels, the scenes): an encoder
changed between two runs never reuses a stale ``.mlvq``, however its
settings are spelled.  Nothing that reads a file or renders a material
imports the encoder (the mip pyramid's encoding is
:func:`compressor.vq.compress_mip`, on the encoder's side of the package), so
the material, render and tensor-error digests do not follow it and a changed
encoder recompresses and re-renders the compressed files only.
"""
from __future__ import annotations

import ast
import functools
import hashlib
import json
import os
from importlib import metadata
from pathlib import Path

import numpy as np

from btfcore.atomic import atomic_open, atomic_path

#: The project's root (the folder holding ``btfcore/``, ``compressor/`` and ``mitsuba_btf/``).
ROOT = Path(__file__).resolve().parents[2]
#: Packages whose imports are followed by :func:`module_closure`.
PROJECT_PACKAGES = ("btfcore", "compressor", "mitsuba_btf")
#: Third-party packages whose versions the encoder's output depends on (search, arithmetic).
ENCODER_PACKAGES = ("numpy", "faiss-cpu", "pyopencl")


# ----------------------------------------------------------------- source digests
def _module_file(root: Path, name: str) -> Path | None:
    """The file of project module ``name`` (``a.b`` -> ``a/b.py`` or ``a/b/__init__.py``) under ``root``."""
    p = root.joinpath(*name.split("."))
    for cand in (p.with_suffix(".py"), p / "__init__.py"):
        if cand.is_file():
            return cand
    return None


def _module_name(root: Path, path: Path) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _imports(root: Path, path: Path) -> set[str]:
    """Project modules ``path`` imports (absolute and relative, at any depth in the file)."""
    name = _module_name(root, path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), os.fspath(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)  # ``from . import colour`` names a module
    return {m for m in out if m.split(".")[0] in PROJECT_PACKAGES}


def module_closure(start, root: Path = ROOT) -> list[Path]:
    """The project's Python files reachable from ``start`` by imports, ``start`` included, sorted.

    Parameters
    ----------
    start : iterable of str or Path
        Module names (``"compressor.vq"``) or files; a package stands for all
        of its modules (``compressor/vq/*.py``).
    root : Path
        Folder holding the packages (a copy of the project in the tests).
    """
    root = Path(root)

    todo = []
    for s in start:
        p = Path(s) if isinstance(s, Path) else _module_file(root, s)
        if p is None:
            raise ValueError(f"no module {s!r} under {root}")
        if p.name == "__init__.py":
            todo += sorted(p.parent.glob("*.py"))
        else:
            todo.append(p)
    seen = set()
    while todo:
        p = todo.pop().resolve()
        if p in seen:
            continue
        seen.add(p)
        for mod in _imports(root, p):
            f = _module_file(root, mod)
            if f is not None:
                todo.append(f)
    return sorted(seen)


def digest_files(paths, root: Path = ROOT) -> str:
    """SHA-256 over the files' paths (relative to ``root``) and contents."""
    h = hashlib.sha256()
    for p in sorted(Path(p).resolve() for p in paths):
        try:
            rel = p.relative_to(Path(root).resolve())
        except ValueError:
            rel = p
        h.update(os.fspath(rel).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def encoder_files(root: Path = ROOT) -> list[Path]:
    """What a ``.mlvq`` written by the evaluation depends on: the encoder engine
    (``compressor/vq/``), everything it imports (colour model, codebooks,
    quantizers, SSIM, ...), the OpenCL kernels and the file writer."""
    root = Path(root)
    files = module_closure(["compressor.vq", "btfcore.mlvq_format"], root)
    return files + sorted((root / "compressor" / "kernels").glob("*"))


def render_files(root: Path = ROOT) -> list[Path]:
    """What a render depends on besides its BTF: the plugin (``mitsuba_btf/`` and its imports) and the
    scenes."""
    root = Path(root)
    return module_closure(["mitsuba_btf"], root) + sorted(p for p in (root / "scenes").rglob("*") if p.is_file())


@functools.lru_cache(maxsize=None)
def encoder_digest(root: Path = ROOT) -> str:
    """:func:`digest_files` of :func:`encoder_files` (computed once per process)."""
    return digest_files(encoder_files(root), root)


@functools.lru_cache(maxsize=None)
def render_digest(root: Path = ROOT) -> str:
    """:func:`digest_files` of :func:`render_files`."""
    return digest_files(render_files(root), root)


@functools.lru_cache(maxsize=None)
def package_digest(*modules: str, root: Path = ROOT) -> str:
    """:func:`digest_files` of the closure of ``modules`` (``"compressor.synth"``, ``"compressor.metrics"``...)."""
    return digest_files(module_closure(modules, root), root)


def synth_files(root: Path = ROOT) -> list[Path]:
    """What a rendered and resampled material depends on: ``mlvq synth`` (:mod:`compressor.synth`), the
    resampler and their imports."""
    return module_closure(["compressor.commands.synth", "compressor.synth", "compressor.resample"], root)


@functools.lru_cache(maxsize=None)
def synth_digest(root: Path = ROOT) -> str:
    """:func:`digest_files` of :func:`synth_files`."""
    return digest_files(synth_files(root), root)


# ----------------------------------------------------------------- identities and keys
def identity(path) -> dict:
    """A file's resolved path, size and modification time (a rewritten file has another)."""
    st = os.stat(path)
    return {"path": os.fspath(Path(path).resolve()), "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def _versions(names) -> dict:
    out = {}
    for n in names:
        try:
            out[n] = metadata.version(n)
        except metadata.PackageNotFoundError:
            out[n] = None
    return out


def encoder_settings(scheme: int, quality) -> dict:
    """The :meth:`~compressor.vq.EncoderSettings.key` of the evaluation's compressions: the encoder's
    defaults but for ``scheme`` and ``quality`` (``None``: the encoder's default).

    The key spells out the thresholds the quality sets
    (:func:`compressor.vq.thresholds_for`), so a changed default or threshold
    rule misses even where the source digest would not (e.g. a constant moved
    to a module outside the closure).
    """
    from ..vq import EncoderSettings

    return EncoderSettings(scheme=int(scheme), quality=resolved_quality(quality)).key()


def encoder_key(scheme: int, quality) -> dict:
    """What a finished compression is recorded under: settings, encoder source digest, library versions."""
    return {"settings": encoder_settings(scheme, quality), "source": encoder_digest(),
            "versions": _versions(ENCODER_PACKAGES)}


def key_hash(obj) -> str:
    """A short stable hash of a JSON-serializable key."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=repr).encode()).hexdigest()[:20]


# ----------------------------------------------------------------- compressions
def resolved_quality(quality) -> float:
    """``quality`` as the encoder runs it: ``None`` is the encoder's default."""
    from .. import vq

    return float(vq.DEFAULT_QUALITY if quality is None else quality)


def name_quality(quality):
    """The quality a compression's file name spells out: ``None`` for the encoder's default, given or not.

    So ``--quality 0.875 0.7`` (a rate-quality sweep that starts at the
    default) reuses the files of a run without ``--quality``, and the other
    way round.
    """
    q = resolved_quality(quality)
    return None if q == resolved_quality(None) else q


def tag(m, res_path, scheme: int, quality, seconds: float) -> None:
    """Record in ``m.metadata`` what the compression was made from and with, so a rerun can reuse its file."""
    m.metadata = {**(m.metadata or {}), "evaluate": {"source": identity(res_path), "scheme": int(scheme),
                                                     "quality": quality, "time_s": float(seconds),
                                                     "encoder": encoder_key(scheme, quality)}}


def tag_if_as_evaluated(m, res_path, settings, seconds: float) -> bool:
    """Tag a compression made outside the evaluation (``mlvq compress``) as :func:`tag` would, but only
    when its :class:`~compressor.vq.EncoderSettings` are the evaluation's: the encoder's defaults but for
    scheme and quality (one codebook set, no row bands).

    Such a file, copied to the evaluation's ``files/NAME-Kd.mlvq``, is reused by
    ``mlvq evaluate --materials NAME=res_path`` (:func:`reusable` checks the key again), so a full-size
    compression timed on its own is not run twice. Returns whether it was tagged.
    """
    if settings.scheme == "best" or settings.key() != encoder_settings(settings.scheme, settings.quality):
        return False
    tag(m, res_path, settings.scheme, settings.quality, seconds)
    return True


def reusable(res_path, scheme: int, quality, path, read=None):
    """``(codebooks, seconds)`` of an earlier run's file made from the same resampled file with the same
    scheme, quality, encoder settings and encoder source; ``None`` otherwise (also for unreadable files)."""
    return reuse(res_path, scheme, quality, path, read)[0]


def reuse(res_path, scheme: int, quality, path, read=None):
    """:func:`reusable` and, where a file is there but not reused, why: ``(found, reason)``.

    ``reason`` is ``None`` when the file is reused or absent, else one line a
    person can act on, e.g. ``made by another encoder source (82a10c1f5280;
    this checkout: d1895b33e723)``: a stopped run resumed after the code
    changed says so instead of silently compressing everything again.
    """
    if not Path(path).is_file():
        return None, None
    from btfcore.errors import BTFFormatError

    try:
        if read is None:
            from btfcore.mlvq_format import read_mlvq as read
        m = read(path)
    except (BTFFormatError, OSError) as e:  # an unreadable or foreign file is simply redone
        return None, f"unreadable ({type(e).__name__}: {e})"
    ev = (m.metadata or {}).get("evaluate") or {}
    if not ev:
        return None, "not tagged by mlvq evaluate or by mlvq compress at the evaluation's settings"
    if ev.get("source") != identity(res_path):
        return None, "made from another resampled file (or this one rewritten since)"
    if ev.get("scheme") != int(scheme) or resolved_quality(ev.get("quality")) != resolved_quality(quality):
        return None, f"made at scheme {ev.get('scheme')}d, quality {resolved_quality(ev.get('quality')):g}"
    have, want = ev.get("encoder") or {}, encoder_key(scheme, quality)
    if have == want:
        return (m, float(ev["time_s"])), None
    if have.get("source") != want["source"]:
        return None, (f"made by another encoder source ({str(have.get('source'))[:12]}; "
                      f"this checkout: {want['source'][:12]})")
    for part in ("settings", "versions"):
        a, b = have.get(part) or {}, want[part]
        diff = [f"{k} {a.get(k)!r} -> {b.get(k)!r}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
        if diff:
            return None, f"made with other encoder {part} ({', '.join(diff)})"
    return None, "made under another encoder key"


def checkpoint_path(mlvq_path, res_path, scheme: int, quality) -> Path:
    """Where the encoder checkpoints a compression in progress: beside its file, named by its whole key,
    so a checkpoint of another encoder or another source is never resumed."""
    p = Path(mlvq_path)
    k = key_hash({"source": identity(res_path), "encoder": encoder_key(scheme, quality)})
    return p.parent / ".checkpoints" / f"{p.stem}-{k}.npz"


# ----------------------------------------------------------------- arrays and records
def load_npy(path):
    """The array at ``path``, or ``None`` when it is missing or unreadable (then it is recomputed)."""
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None


def save_npy(path, a) -> None:
    with atomic_path(path, suffix=".npy") as tmp:
        np.save(tmp, a)


def load_json(path):
    """The record at ``path``, or ``None`` when it is missing or unreadable."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def save_json(path, obj) -> None:
    with atomic_open(path, "w") as f:
        json.dump(obj, f, sort_keys=True, default=_plain)


def _plain(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return repr(o)
