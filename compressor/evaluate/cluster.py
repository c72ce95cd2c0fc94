"""The evaluation's tasks on a Dask distributed cluster (``mlvq evaluate --cluster ADDRESS``).

``ADDRESS`` is a running scheduler (``tcp://host:8786``, started by ``dask
scheduler``, workers by ``dask worker tcp://host:8786 --nthreads 1``) or
``local:N``, a :class:`distributed.LocalCluster` of N worker processes of one
thread each started for the run.  The graph (:mod:`.graph`) goes to the
scheduler at once; the scheduler starts a task when its inputs are done, on
whichever worker is free.

Every task reads and writes the cache and output folders, so these must be
one folder every worker sees at the same absolute path (a shared or network
file system): :func:`check_workers` refuses to start otherwise, and also when
a worker runs other project sources than this checkout (its results would be
keyed on another encoder and not reused).

Faults: a worker that dies (SIGKILL, out of memory, a lost machine) takes
only its running task with it; the scheduler gives that task to another
worker, where a compression resumes from the checkpoint the encoder wrote
every ``--checkpoint-every`` seconds.  Results are written atomically, so a
worker killed mid-write leaves no file under a result's name.  If the client
or the scheduler dies, the same command again finds every finished task in
the cache.
"""
from __future__ import annotations

import contextlib
import io
import logging
import os
import time
import uuid
from pathlib import Path

from btfcore.errors import ConfigError

from . import cache, graph
from .progress import Plan

#: The event topic the tasks report their start on (worker name and pid, for the bar and the fault messages).
TOPIC = "mlvq-evaluate"


def parse(address: str):
    """``("local", n)`` for ``local:N``, else ``("remote", address)``."""
    address = str(address)
    if address.startswith("local:"):
        n = address.split(":", 1)[1]
        if not n.isdigit() or int(n) < 1:
            raise ConfigError(f"--cluster local:N needs a number of workers N >= 1, got {address!r}")
        return "local", int(n)
    if not address or address.startswith("local"):
        raise ConfigError(f"--cluster: expected local:N or a scheduler address (tcp://host:8786), got {address!r}")
    return "remote", address


@contextlib.contextmanager
def connect(address: str):
    """A :class:`distributed.Client` on ``address`` (:func:`parse`); a local cluster lives as long as the block."""
    from distributed import Client, LocalCluster

    how, arg = parse(address)
    if how == "remote":
        try:
            client = Client(arg, timeout="30s")
        except OSError as e:
            raise ConfigError(f"--cluster {arg}: no scheduler answers there ({e})") from None
        with client:
            yield client
        return
    # memory_limit=0: a 256 x 256 compression holds 6 GB; the nanny would restart a worker over its share
    with LocalCluster(n_workers=arg, threads_per_worker=1, processes=True, memory_limit=0,
                      dashboard_address=None, silence_logs=logging.ERROR) as lc, Client(lc) as client:
        yield client


def workers(client) -> dict:
    """``{address: name}`` of the workers the scheduler knows now."""
    info = client.scheduler_info(n_workers=-1)["workers"]
    return {a: str(w.get("name", a)) for a, w in info.items()}


def _check_here(token_path: str, token: str, digests: dict):
    """On a worker: a problem with its view of the shared folder or its sources, or ``None``."""
    try:
        seen = Path(token_path).read_text()
    except OSError as e:
        return f"does not see {token_path} ({type(e).__name__}): mount the shared folder at the same path"
    if seen != token:
        return f"sees another {token_path}: mount the same shared folder at the same path"
    mine = _digests()
    diff = [k for k in digests if mine.get(k) != digests[k]]
    if diff:
        return (f"runs other project sources ({', '.join(diff)} digest {mine[diff[0]][:12]}, this checkout "
                f"{digests[diff[0]][:12]}): install the same commit on the workers")
    return None


def _digests() -> dict:
    return {"encoder": cache.encoder_digest(), "renderer": cache.render_digest(), "material": cache.synth_digest()}


def check_workers(client, env: graph.Env) -> None:
    """Refuse a cluster whose workers do not see ``env``'s cache folder or run other sources (ConfigError)."""
    folder = Path(env.cfg.cache_dir)
    folder.mkdir(parents=True, exist_ok=True)
    Path(env.out_dir).mkdir(parents=True, exist_ok=True)
    token = uuid.uuid4().hex
    probe = folder / f".cluster-probe-{token[:12]}"
    probe.write_text(token)
    try:
        names = workers(client)
        if not names:
            raise ConfigError("--cluster: the scheduler has no workers (start some: dask worker ADDRESS)")
        problems = client.run(_check_here, os.fspath(probe), token, _digests())
    finally:
        probe.unlink(missing_ok=True)
    bad = [f"worker {names.get(a, a)} ({a}) {p}" for a, p in problems.items() if p]
    if bad:
        raise ConfigError("--cluster: " + "; ".join(bad))


def _on_worker(task: graph.Task, env: graph.Env, deps: dict) -> dict:
    """A task on a worker: its start reported on :data:`TOPIC`, the stages' own progress bars muted (the client
    shows one bar over the run)."""
    from distributed import get_worker

    w = get_worker()
    me = {"worker": str(w.name), "pid": os.getpid(), "host": w.address}
    w.log_event(TOPIC, {"key": task.key, "label": task.label, **me})
    inputs = {k: r["value"] for k, r in deps.items()}
    with contextlib.redirect_stderr(io.StringIO()):
        out = graph.run(task, env, inputs)
    return {**out, **me}


class _Running:
    """Which task each worker runs, from the tasks' start events (the handler runs on the client's event loop)."""

    def __init__(self):
        self.by_worker: dict[str, dict] = {}  # worker address -> its task's start event
        self.pids: dict[str, int] = {}

    def __call__(self, event):
        _, msg = event
        self.by_worker[msg["host"]] = msg
        self.pids[msg["host"]] = msg["pid"]

    def done(self, key: str) -> None:
        for a, msg in list(self.by_worker.items()):
            if msg["key"] == key:
                del self.by_worker[a]


def run_graph(client, g: graph.Graph, plan: Plan) -> list[dict]:
    """Run every task of ``g`` on ``client``'s cluster, marking each on ``plan`` as it finishes.

    Returns one record per task, in the order they finished: ``key``, ``kind``,
    ``worker``, ``pid``, ``worked`` (false: found in the cache), ``seconds``,
    ``value``.  A task that raises stops the run with its exception; a worker
    lost takes its task to another worker (said on the plan, with the worker's
    name and pid).
    """
    env = g.env
    run = uuid.uuid4().hex[:8]  # a second run on the same scheduler submits new keys
    running = _Running()
    client.subscribe_topic(TOPIC, running)
    futures, tasks, records = {}, {}, []

    def submit(task: graph.Task):
        deps = {d: futures[d] for d in task.deps}
        f = client.submit(_on_worker, task, env, deps, key=f"{task.key}#{run}", pure=False)
        futures[task.key], tasks[f.key] = f, task
        return f

    pending = {submit(t) for t in g.tasks.values()}
    known = workers(client)
    try:
        while pending:
            try:
                from distributed import wait

                done, _ = wait(list(pending), timeout=1.0, return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = ()
            known = _watch(client, known, running, plan)
            for f in done:
                pending.discard(f)
                task = tasks[f.key]
                running.done(task.key)
                if f.status != "finished":
                    exc = f.exception()
                    _say_failed(plan, task, exc)
                    raise exc
                r = f.result()
                for m in r["messages"]:
                    plan.say(m)
                plan.finish(task.kind, task.units, seconds=r["seconds"], cached=not r["worked"])
                records.append({"key": task.key, "kind": task.kind, "worker": r["worker"], "pid": r["pid"],
                                "worked": r["worked"], "seconds": r["seconds"], "value": r["value"],
                                "finished": time.time()})
                for more in r["more"]:
                    pending.add(submit(more))
                for kind, units, count in task.reserve:
                    for _ in range(count - sum(m.kind == kind for m in r["more"])):
                        plan.finish(kind, units, cached=True)
            plan.note(_label(known, running))
    except BaseException:
        client.cancel(list(futures.values()), force=True)
        raise
    finally:
        with contextlib.suppress(Exception):
            client.unsubscribe_topic(TOPIC)
    return records


def _say_failed(plan: Plan, task: graph.Task, exc: BaseException) -> None:
    from distributed import KilledWorker

    if isinstance(exc, KilledWorker):
        plan.say(f"task {task.key} was running on every worker that died ({exc}); stopping. The same command "
                 "resumes from the cache and the checkpoints")


def _watch(client, known: dict, running: _Running, plan: Plan) -> dict:
    """Say which workers left (with the task they ran, now given to another) and which joined."""
    now = workers(client)
    for a in known.keys() - now.keys():
        msg = running.by_worker.pop(a, None)
        pid = running.pids.get(a)
        what = f"; its task {msg['key']} goes to another worker" if msg else ""
        plan.say(f"worker {known[a]} ({a}{'' if pid is None else f', pid {pid}'}) left the cluster{what}")
    for a in now.keys() - known.keys():
        plan.say(f"worker {now[a]} ({a}) joined the cluster")
    return now


def _label(known: dict, running: _Running) -> str:
    busy = [f"{known[a]}: {m['label'] or m['key']}" for a, m in sorted(running.by_worker.items(), key=lambda x: x[1]["worker"])
            if a in known]
    idle = len(known) - len(busy)
    return " | ".join(busy + ([f"{idle} idle"] if idle and busy else []))


def describe(known: dict) -> str:
    """``2 workers (0, 1)``."""
    names = sorted(known.values(), key=lambda n: (len(n), n))
    return f"{len(names)} worker{'s' if len(names) != 1 else ''} ({', '.join(names)})"


class GraphRunner:
    """:func:`compressor.evaluate.pipeline.evaluate`'s ``runner``: every task of the run's graph on the
    cluster at ``address`` (``local:N`` or a scheduler), under one progress bar naming the workers."""

    def __init__(self, address: str):
        self.address = address

    def __call__(self, cfg, out_dir: Path, stages, progress: bool) -> dict:
        from . import pipeline as P

        address = self.address
        if stages.compress is not P.compress_btf or stages.write is not P.write_mlvq:
            raise ConfigError("evaluate --cluster: runs the default compression stage only (its files are the cache)")
        env = graph.worker_env(cfg, out_dir, stages)
        g = graph.build(env)
        with connect(address) as client:
            check_workers(client, env)
            known = workers(client)
            plan = Plan(enabled=progress, desc=f"evaluate {len(cfg.materials)} material(s) on {describe(known)}")
            for t in g.tasks.values():
                plan.add(t.kind, t.units)
                for kind, units, count in t.reserve:
                    plan.add(kind, units, count)
            plan.start()
            try:
                records = run_graph(client, g, plan)
            finally:
                plan.close()
            label = f"{address}, {describe(workers(client))}"
        return {"tasks": records, "workers": label}


def evaluate(cfg, out_dir, address: str, stages=None, progress: bool = True) -> dict:
    """:func:`compressor.evaluate.pipeline.evaluate` with every task run first on the cluster at ``address``."""
    from . import pipeline as P

    return P.evaluate(cfg, out_dir, stages, progress, runner=GraphRunner(address))
