"""The evaluation's work as a graph of tasks, for an executor that runs them anywhere (``mlvq evaluate --cluster``).

:func:`build` turns an :class:`~.pipeline.EvalConfig` into :class:`Task`
records, one per piece of work the cache keeps (:mod:`.cache`): a material
render, its resampling, every reference render, every object mask, every
compression, every render of a compressed file, every file's tensor errors,
the baselines and the renders of their reconstructions.  Each task names the
tasks whose output it reads (``deps``), so an executor runs them in the order
of the data flow and as many side by side as the graph allows.

Each task runs through the same cached helper of :mod:`.pipeline` that a
local run calls, so it does nothing where the cache already holds its result
and writes its result atomically where not; the table and the figures are
then assembled by the local code path (:func:`.pipeline.evaluate_material`),
which finds every piece in the cache.  The cache stays the one source of
truth: the graph adds no store of its own, and a task that was not on the
graph is still done, by the assembly.

The graph is built by the builders in :data:`MATERIAL_STAGES`, each called
once per material with the :class:`Graph` so far; a new stage of the
pipeline adds a builder there (its tasks depend on the keys of the earlier
ones), and nothing in the executor changes.  A task may also return further
tasks it finds it needs once it has run (the baselines: the renders of the
reconstructions that fit their budgets), reserved up front in the plan by
``reserve`` so the progress bar's total does not jump.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

from . import cache
from . import pipeline as P
from .progress import Plan


@dataclass(frozen=True)
class Task:
    """One piece of the evaluation's work.

    Attributes
    ----------
    key : str
        Unique in a run, ``material/stage/...`` (e.g. ``wool/compress/wool-4d.mlvq``).
    kind : str
        The progress plan's kind of step (:data:`.progress.PRIOR_S_PER_UNIT`).
    units : float
        Its size in the kind's unit (texels, pixel samples).
    fn : callable
        ``fn(env, log, inputs, *args)``, a module-level function (it travels to
        the workers by reference): ``log`` is the :class:`TaskLog` its cached
        helpers report to, ``inputs`` maps each of ``deps`` to its value.
        Returns the task's value (small: paths, not arrays), or :class:`More`.
    args : tuple
    deps : tuple of str
        Keys of the tasks whose output it reads.
    label : str
        What the progress bar says while it runs.
    reserve : tuple of (kind, units, count)
        Steps of the plan for the tasks it may return (:class:`More`); those it does not return count as done.
    """

    key: str
    kind: str
    units: float
    fn: Callable
    args: tuple = ()
    deps: tuple = ()
    label: str = ""
    reserve: tuple = ()


@dataclass
class More:
    """A task's value and the tasks it found it needs (each may depend on it and on any key of the graph)."""

    value: object
    tasks: list = field(default_factory=list)


@dataclass(frozen=True)
class Env:
    """What every task gets: the run's settings, with the cache and output folders as absolute paths (a worker
    runs in a folder of its own)."""

    cfg: P.EvalConfig
    out_dir: str
    stages: P.Stages


class Graph:
    """The tasks built so far, in the order they were added (an order of the data flow)."""

    def __init__(self, env: Env):
        self.env = env
        self.tasks: dict[str, Task] = {}

    def add(self, task: Task) -> str:
        missing = [d for d in task.deps if d not in self.tasks]
        if missing:
            raise ValueError(f"task {task.key}: depends on {missing}, not on the graph")
        if task.key in self.tasks:
            raise ValueError(f"task {task.key} is on the graph twice")
        self.tasks[task.key] = task
        return task.key

    def __contains__(self, key: str) -> bool:
        return key in self.tasks

    def keys(self, prefix: str) -> tuple:
        return tuple(k for k in self.tasks if k.startswith(prefix))


# ----------------------------------------------------------------- what a task does on a worker
class TaskLog(Plan):
    """A task's own plan: records whether its helpers found their work cached or did it, and their messages."""

    def __init__(self):
        super().__init__(enabled=False)
        self.did: list[str] = []  # the kinds of the steps done here, not found in the cache
        self.messages: list[str] = []

    @property
    def worked(self) -> bool:
        return bool(self.did)

    def finish(self, kind, units=None, seconds=None, cached=False, label=None):
        if not cached:
            self.did.append(kind)
        super().finish(kind, units, seconds=seconds, cached=cached, label=label)

    def say(self, message: str) -> None:
        self.messages.append(message)


def run(task: Task, env: Env, inputs: dict) -> dict:
    """Run ``task`` here: ``{"value", "more", "worked", "seconds", "messages"}``.

    ``worked`` is false when every helper it called found its result in the cache.
    """
    log = TaskLog()
    t0 = time.perf_counter()
    out = task.fn(env, log, inputs, *task.args)
    more = []
    if isinstance(out, More):
        out, more = out.value, out.tasks
    return {"value": out, "more": more, "worked": log.worked, "seconds": time.perf_counter() - t0,
            "messages": log.messages}


# ----------------------------------------------------------------- the tasks' functions
def _synth(env: Env, log: TaskLog, inputs: dict, name: str):
    """The material render (``stages.synth`` into the cache), unless the material or its render is there."""
    stages, cfg = env.stages, env.cfg
    name, src = P.split_material(name)
    units = cfg.texels ** 2
    if src is not None:
        log.finish("synth", units, cached=True)
        return None
    stem = P.material_stem(stages, cfg, name)
    folder = Path(cfg.cache_dir) / "materials"
    raw, res = folder / f"{stem}.btfc", folder / f"{stem}.resampled.btfc"
    if res.is_file() or _readable(raw):
        log.finish("synth", units, cached=True)
        return os.fspath(raw)
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    stages.synth(name, raw, texels=cfg.texels, spp=cfg.synth_spp, seed=cfg.seed)
    log.finish("synth", units, seconds=time.perf_counter() - t0)
    return os.fspath(raw)


def _readable(path: Path) -> bool:
    from btfcore.errors import BTFFormatError

    from ..readers import read_btf

    if not path.is_file():
        return False
    try:
        read_btf(path)
    except (BTFFormatError, OSError):  # damaged: rendered again, as prepare_material does
        return False
    return True


def _resample(env: Env, log: TaskLog, inputs: dict, name: str) -> str:
    """The resampled material's path (:func:`.pipeline.prepare_material`: resampled on a cache miss)."""
    return os.fspath(P.prepare_material(env.stages, env.cfg, name, log)[1])


def _render(env: Env, log: TaskLog, inputs: dict, btf_dep, scene: str, light: str, seed: int, label: str):
    """One render (:func:`.pipeline.cached_render`) of the file named by the value of task ``btf_dep`` (a task's
    key) or, as a :class:`~pathlib.Path`, of that file."""
    path = btf_dep if isinstance(btf_dep, Path) else Path(inputs[btf_dep])
    P.cached_render(env.stages, env.cfg, path, scene, light, seed=seed, plan=log, label=label)


def _mask(env: Env, log: TaskLog, inputs: dict, stand_in: str, scene: str, light: str):
    P.cached_mask(env.stages, env.cfg, Path(stand_in), scene, light, plan=log)


def _compress(env: Env, log: TaskLog, inputs: dict, res_dep: str, k: int, q, path: str) -> dict:
    """One compression (default stages): the file of an earlier run where :func:`.cache.reuse` accepts it, else
    :func:`.pipeline._compress_job`, which resumes from the checkpoint a killed worker left.

    Returns ``{"path", "resumed_at"}``: the texels the compression found done in its checkpoint (0: none)."""
    res_path, cfg = inputs[res_dep], env.cfg
    from btfcore.container import open_btf

    units = int(open_btf(res_path).n_texels)
    found, why = cache.reuse(res_path, k, q, path)
    if found is not None:
        log.finish("compress", units, cached=True)
        return {"path": path, "resumed_at": None}
    if why is not None:
        log.say(f"{path} is there but not reused: {why}; compressing it again")
    resumed_at = _checkpointed(cache.checkpoint_path(path, res_path, k, q))
    if resumed_at:
        log.say(f"{Path(path).name}: resuming from its checkpoint at texel {resumed_at} of {units}")
    _, t = P._compress_job((res_path, k, q, path, cfg.checkpoint_s))
    log.finish("compress", units, seconds=t)
    return {"path": path, "resumed_at": resumed_at}


def _checkpointed(ckpt: Path) -> int:
    """Texels done in the checkpoint ``ckpt`` (0 when there is none or it is unreadable)."""
    import numpy as np

    from btfcore.errors import NPZ_READ_ERRORS

    if not ckpt.is_file():
        return 0
    try:
        with np.load(ckpt, allow_pickle=False) as z:
            return int(z["done"])
    except (*NPZ_READ_ERRORS, KeyError):
        return 0


def _tensor(env: Env, log: TaskLog, inputs: dict, res_dep: str, file_dep: str):
    from btfcore.container import open_btf

    res_path = Path(inputs[res_dep])
    P.cached_tensor_errors(env.stages, env.cfg, open_btf(res_path), res_path, Path(inputs[file_dep]["path"]), log)


def _baselines(env: Env, log: TaskLog, inputs: dict, name: str):
    """The baselines' rows at the best scheme's sizes, and the renders of their reconstructions as more tasks."""
    stages, cfg = env.stages, env.cfg
    quiet = TaskLog()  # the material's measurements are the other tasks' outputs, read back here
    m = P.measure_material(name, cfg, Path(env.out_dir), stages, quiet)
    for message in quiet.messages:
        log.say(message)
    mat = m.result["material"]
    rows = P._baseline_rows(stages, cfg, mat, m.resampled, m.res_path, P.baseline_budgets(cfg, m.result),
                            Path(env.out_dir), log)
    more = []
    for row in rows or ():
        if row.get("fits") and row.get("btfc"):
            for scene, light in P._images(cfg):
                label = f"{mat} {row['method']} @ {row['budget']}"
                more.append(Task(f"{mat}/render/{row['method']}@{row['budget']}/{scene}/{light}", "render",
                                 _pixels(cfg), _render, (Path(row["btfc"]), scene, light, cfg.seed, label),
                                 label=f"{label}: {scene}/{light}"))
    return More(None, more)


def _pixels(cfg) -> int:
    return cfg.resolution ** 2 * cfg.spp


# ----------------------------------------------------------------- the builders, one per stage
def material_tasks(g: Graph, name: str) -> None:
    """Material render, then resampling."""
    cfg = g.env.cfg
    mat = P.split_material(name)[0]
    synth = g.add(Task(f"{mat}/synth", "synth", cfg.texels ** 2, _synth, (name,), label=f"{mat}: material render"))
    g.add(Task(f"{mat}/resample", "resample", cfg.texels ** 2, _resample, (name,), (synth,), label=f"{mat}: resample"))


def reference_tasks(g: Graph, name: str) -> None:
    """The uncompressed renders: every image at the seed, and at the seed + 1 (the noise floor)."""
    cfg = g.env.cfg
    mat = P.split_material(name)[0]
    res = f"{mat}/resample"
    for seed in (cfg.seed, cfg.seed + 1):
        for scene, light in P._images(cfg):
            g.add(Task(f"{mat}/reference/{scene}/{light}/seed{seed}", "render", _pixels(cfg), _render,
                       (res, scene, light, seed, f"{mat} reference"), (res,),
                       label=f"{mat} reference: {scene}/{light}"))


def mask_tasks(g: Graph, name: str) -> None:
    """The object masks: one per image, shared by every material."""
    cfg = g.env.cfg
    stand_in = os.fspath(P.stand_in_btf(Path(cfg.cache_dir) / "materials"))  # written once, here, before any task
    for scene, light in P._images(cfg):
        key = f"mask/{scene}/{light}"
        if key not in g:
            g.add(Task(key, "mask", cfg.resolution ** 2, _mask, (stand_in, scene, light), label=f"mask: {scene}/{light}"))


def compress_tasks(g: Graph, name: str) -> None:
    """Every scheme at every quality."""
    cfg, out_dir = g.env.cfg, Path(g.env.out_dir)
    mat = P.split_material(name)[0]
    res = f"{mat}/resample"
    for _, q, k, path in P._jobs(cfg, out_dir / "files", mat):
        g.add(Task(f"{mat}/compress/{path.name}", "compress", cfg.texels ** 2, _compress,
                   (res, k, q, os.fspath(path)), (res,), label=f"compress {path.name}"))


def compressed_render_tasks(g: Graph, name: str) -> None:
    """Every image of every compressed file."""
    cfg = g.env.cfg
    mat = P.split_material(name)[0]
    for key in g.keys(f"{mat}/compress/"):
        fname = key.rsplit("/", 1)[1]
        for scene, light in P._images(cfg):
            g.add(Task(f"{mat}/render/{fname}/{scene}/{light}", "render", _pixels(cfg), _render_file,
                       (key, scene, light, cfg.seed, fname), (key,), label=f"{fname}: {scene}/{light}"))


def _render_file(env, log, inputs, file_dep, scene, light, seed, label):
    _render(env, log, inputs, Path(inputs[file_dep]["path"]), scene, light, seed, label)


def _side(res_path) -> int:
    """Texels per side of the resampled material (the close-up's tiling and size follow it)."""
    from btfcore.container import open_btf

    return int(open_btf(res_path).width)


def _closeup_render(env, log, inputs, res_dep, file_dep, light, seed, label):
    """One close-up (:func:`.pipeline.cached_render`, scene ``"closeup"``) of the resampled material
    (``file_dep`` None) or of a compressed file."""
    path = Path(inputs[res_dep]) if file_dep is None else Path(inputs[file_dep]["path"])
    P.cached_render(env.stages, env.cfg, path, "closeup", light, seed=seed, plan=log, label=label,
                    texels=_side(inputs[res_dep]))


def _closeup_mask(env, log, inputs, res_dep, stand_in, light):
    P.cached_mask(env.stages, env.cfg, Path(stand_in), "closeup", light, plan=log, texels=_side(inputs[res_dep]))


def closeup_tasks(g: Graph, name: str) -> None:
    """The close-ups (a texel about a pixel): uncompressed at both seeds, the mask, every compressed file."""
    cfg = g.env.cfg
    if not cfg.closeup:
        return
    mat = P.split_material(name)[0]
    res = f"{mat}/resample"
    px = P.closeup_resolution(cfg.texels) ** 2
    stand_in = os.fspath(P.stand_in_btf(Path(cfg.cache_dir) / "materials"))
    for light in cfg.lights:
        for seed in (cfg.seed, cfg.seed + 1):
            g.add(Task(f"{mat}/reference/closeup/{light}/seed{seed}", "render", px * cfg.spp, _closeup_render,
                       (res, None, light, seed, f"{mat} reference"), (res,),
                       label=f"{mat} reference: closeup/{light}"))
        g.add(Task(f"{mat}/mask/closeup/{light}", "mask", px, _closeup_mask, (res, stand_in, light), (res,),
                   label=f"{mat} mask: closeup/{light}"))
        for key in g.keys(f"{mat}/compress/"):
            fname = key.rsplit("/", 1)[1]
            g.add(Task(f"{mat}/render/{fname}/closeup/{light}", "render", px * cfg.spp, _closeup_render,
                       (res, key, light, cfg.seed, fname), (res, key), label=f"{fname}: closeup/{light}"))


def tensor_tasks(g: Graph, name: str) -> None:
    """Every compressed file's tensor errors against the resampled material."""
    cfg = g.env.cfg
    mat = P.split_material(name)[0]
    for key in g.keys(f"{mat}/compress/"):
        fname = key.rsplit("/", 1)[1]
        g.add(Task(f"{mat}/tensor/{fname}", "tensor", cfg.texels ** 2, _tensor, (f"{mat}/resample", key),
                   (f"{mat}/resample", key), label=f"tensor errors of {fname}"))


def baseline_tasks(g: Graph, name: str) -> None:
    """The baselines at the best scheme's sizes: after everything the best scheme is chosen from."""
    cfg, stages = g.env.cfg, g.env.stages
    if not (cfg.baselines and stages.baselines is not None):
        return
    mat = P.split_material(name)[0]
    deps = g.keys(f"{mat}/") + g.keys("mask/")
    g.add(Task(f"{mat}/baselines", "baselines", cfg.texels ** 2, _baselines, (name,), deps,
               label=f"{mat}: baselines", reserve=(("render", _pixels(cfg), P._baseline_images(cfg)),)))


#: The stages' builders in the order of the data flow; a new stage of the pipeline adds its builder here.
MATERIAL_STAGES: list[Callable[[Graph, str], None]] = [
    material_tasks, reference_tasks, mask_tasks, compress_tasks, compressed_render_tasks, closeup_tasks,
    tensor_tasks, baseline_tasks,
]


def worker_env(cfg: P.EvalConfig, out_dir, stages: P.Stages) -> Env:
    """The :class:`Env` of a run: ``cfg`` with its cache folder and ``out_dir`` made absolute."""
    return Env(replace(cfg, cache_dir=os.path.abspath(cfg.cache_dir)), os.path.abspath(out_dir), stages)


def build(env: Env, stages_list=None) -> Graph:
    """Every task of the run (:data:`MATERIAL_STAGES` for every material of ``env.cfg``)."""
    g = Graph(env)
    for name in env.cfg.materials:
        for builder in (MATERIAL_STAGES if stages_list is None else stages_list):
            builder(g, name)
    return g
