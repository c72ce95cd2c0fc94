"""Decoding speed of the ``btf`` plugin, every filter mode side by side in one run.

1. BTF evaluations per second (``bsdf.eval`` on random uv, wi, wo, all inside
   one Dr.Jit kernel) and gathers per ``eval`` for each mode: ``exact``
   (``bilinear``, every tap and corner), ``texels`` (``bilinear``, one texel
   tap drawn by its weight), ``texels+view`` (also one view corner drawn),
   ``nearest`` (one texel, exact corners) and, for a file with mip levels,
   ``mip`` (exact trilinear over a footprint drawn uniformly over the
   pyramid); ``sample`` per second the same way.
2. Beside each mode, a plain Dr.Jit gather kernel that reads the same number
   of values per lane from a table of the same size, at random (the
   random-gather floor) and consecutively from one random offset (the
   coherent-gather floor).  ``eval / floor`` says how close the decoder is to
   the cost of its memory traffic alone.
3. Render time of the bunny (256 x 256, 16 spp, envmap, path depth 3) in every
   mode against the same scene with Mitsuba's ``diffuse``, in both scene
   forms: ``scenes/bunny.xml`` through :func:`mitsuba_btf.scene_render.load_scene`
   (the diffuse one the same XML with the material replaced) and the same
   scene built with ``mi.load_dict``.  The scenes render in turn, round after
   round, until the last ``--window`` times of every scene lie within
   ``--tol`` of each other (or ``--max-rounds``); the median of that window
   and its spread are reported, with the first render and the round at which
   each scene settled.  Dr.Jit's kernel history splits each render into
   tracing (Python and the IR, on the host), code generation and LLVM
   compilation (first render, or a cache miss) and kernel execution.
4. Sampling efficiency: the relative standard deviation of ``eval / pdf``
   for the plugin's sampler and for cosine-weighted sampling, per view.

Run in ``llvm_ad_rgb`` and, where a CUDA device exists, ``cuda_ad_rgb``::

    python bench/decode.py [--btf FILE.mlvq] [--n 1000000] [--spp 16] [--res 256] [--variants cuda_ad_rgb]
                           [--record NAME]

Without ``--btf`` an in-memory MLVQ of a smooth analytic BTF (8 x 8 texels,
exact codebooks, scheme 2, with its mip levels) is used.  ``--record NAME``
writes the figures and the docs' tables to ``docs/results/NAME.json``
(``tools/report.py`` puts the tables into docs/plugin.md).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit


def stable_time(fn, *, window=3, tol=0.05, min_runs=4, max_runs=12):
    """Run ``fn`` (then ``dr.sync_thread``) until the last ``window`` times agree within ``tol``.

    Returns ``{"median", "spread", "first", "runs", "times"}``: the median of
    the last ``window`` runs, their (max - min) / median, the first run (it
    includes tracing and compiling the kernel) and every time.
    """
    import drjit as dr

    times = []
    while len(times) < max_runs:
        t0 = time.perf_counter()
        fn()
        dr.sync_thread()
        times.append(time.perf_counter() - t0)
        if len(times) >= max(min_runs, window + 1) and _spread(times[-window:]) <= tol:
            break
    w = times[-window:]
    return {"median": statistics.median(w), "spread": _spread(w), "first": times[0], "runs": len(times),
            "times": times}


def _spread(w):
    return (max(w) - min(w)) / statistics.median(w)


def count_gathers(bsdf):
    """``(single, pairs)``: 32-bit gathers and packet gathers of two words per ``eval`` lane, counted while tracing one evaluation."""
    import drjit as dr
    import mitsuba as mi

    from mitsuba_btf import interpolate

    calls = {"single": 0, "pair": 0}
    orig, orig_pair = interpolate.gather, interpolate.gather_pair

    def counting(table, index, active=True):
        calls["single"] += 1
        return orig(table, index, active)

    def counting_pair(table, index, active=True):
        calls["pair"] += 1
        return orig_pair(table, index, active)

    interpolate.gather, interpolate.gather_pair = counting, counting_pair
    try:
        si = dr.zeros(mi.SurfaceInteraction3f, 1)
        si.wi = mi.Vector3f(0, 0.5, 0.8)
        si.uv = mi.Point2f(0.3, 0.3)
        dr.eval(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(0.1, 0.2, 0.9)))
    finally:
        interpolate.gather, interpolate.gather_pair = orig, orig_pair
    return calls["single"], calls["pair"]


def _gathers_text(g):
    """``30`` or ``10 + 10 pairs``: a mode's gathers per ``eval``."""
    single, pairs = g
    return f"{single} + {pairs} pairs" if pairs else f"{single}"


def _random_si(n, levels=1):
    """``n`` random surface points, views and lights (a PCG32 in the kernel).

    The points lie on a plane (``dp_du = (1, 0, 0)``, ``dp_dv = (0, 1, 0)``)
    at a distance ``t`` that, with the pixel angle :func:`configure` gives a
    mip BSDF, spreads the level of detail uniformly over ``[-1, levels]``:
    every blend of two levels, and magnified lookups, occur.
    """
    import drjit as dr
    import mitsuba as mi

    rng = mi.PCG32(n, dr.arange(mi.UInt64, n))
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.uv = mi.Point2f(rng.next_float32(), rng.next_float32())
    si.wi = mi.warp.square_to_uniform_hemisphere(mi.Point2f(rng.next_float32(), rng.next_float32()))
    si.sh_frame = mi.Frame3f(mi.Vector3f(1, 0, 0), mi.Vector3f(0, 1, 0), mi.Vector3f(0, 0, 1))
    si.dp_du, si.dp_dv = mi.Vector3f(1, 0, 0), mi.Vector3f(0, 1, 0)
    si.t = dr.exp2(rng.next_float32() * (levels + 1.0) - 1.0) * si.wi.z
    wo = mi.warp.square_to_uniform_hemisphere(mi.Point2f(rng.next_float32(), rng.next_float32()))
    return rng, si, wo


def configure(bsdf):
    """Give a mip BSDF the pixel angle under which :func:`_random_si`'s ``t`` is the footprint in texels."""
    if len(bsdf.levels) > 1:
        bsdf.set_pixel_footprint(1.0 / bsdf.host.width)
    return len(bsdf.levels) - 1


def eval_kernel(bsdf, n):
    """A function launching ``n`` evaluations, inputs generated in-kernel by a PCG32."""
    import drjit as dr
    import mitsuba as mi

    levels = configure(bsdf) if hasattr(bsdf, "levels") else 0

    def run():
        _, si, wo = _random_si(n, levels)
        v = bsdf.eval(mi.BSDFContext(), si, wo)
        dr.eval(v.x + v.y + v.z)

    return run


def bench_eval(bsdf, n):
    """Timing (:func:`stable_time`) of :func:`eval_kernel`."""
    return stable_time(eval_kernel(bsdf, n))


def sample_kernel(bsdf, n):
    """A function launching ``n`` calls of ``sample`` (direction, ``eval`` and the mixture ``pdf``)."""
    import drjit as dr
    import mitsuba as mi

    levels = configure(bsdf)

    def run():
        rng, si, _ = _random_si(n, levels)
        bs, w = bsdf.sample(mi.BSDFContext(), si, rng.next_float32(), mi.Point2f(rng.next_float32(),
                                                                                  rng.next_float32()))
        dr.eval(w.x + w.y + w.z + bs.pdf)

    return run


def floor_kernel(table_size, gathers, n, coherent=False):
    """A function launching ``n`` lanes each making the gathers ``gathers`` of a float table.

    ``gathers``: ``(single, pairs)`` as :func:`count_gathers` returns, the
    same operations the decoder makes: ``single`` 32-bit gathers and
    ``pairs`` packet gathers of two consecutive words.  Each lane first
    makes the same random inputs as :func:`eval_kernel` (surface point,
    view, light: a PCG32 and two hemisphere warps) and seeds its indices
    from them, so the floor holds everything of an ``eval`` but the
    decoding.  The table has the next power of two at or above
    ``table_size`` entries, so a random index costs one multiply-add and a
    mask (an LCG step), not a division.  ``coherent=False``: every gather at
    an independent random index (the random-gather floor);
    ``coherent=True``: consecutive words from one random offset per lane
    (the coherent-gather floor, the best case of locality; the decoder's
    corners and 11-value rows lie between the two).
    """
    import drjit as dr
    import mitsuba as mi

    single, pairs = gathers
    size = 1 << max(2, (int(table_size) - 1).bit_length())
    table = dr.arange(mi.Float, size) * 1e-6
    dr.eval(table)

    def run():
        _, si, wo = _random_si(n)
        bits = lambda x: dr.reinterpret_array(mi.UInt32, x)  # noqa: E731
        state = (bits(si.uv.x) ^ (bits(si.uv.y) * 31) ^ (bits(si.wi.x) * 131) ^ (bits(si.wi.y) * 8191)
                 ^ (bits(wo.x) * 524287) ^ (bits(wo.y) * 65537)) * 2654435761 + 12345
        acc = mi.Float(0)
        base = (state >> 7) & (size - 1)
        pos = 0  # words read so far (the coherent floor's next offset)
        for i in range(single + pairs):
            if coherent:
                idx = (base + pos) & (size - 1)
            else:
                state = state * 1664525 + 1013904223
                idx = (state >> 7) & (size - 1)
            if i < pairs:  # a pair: two words at an even index (the decoder's rows are word pairs)
                v = dr.gather(mi.Array2f, table, idx >> 1)
                acc += v.x + v.y
                pos = pos + 2
            else:
                acc += dr.gather(mi.Float, table, idx)
                pos = pos + 1
        dr.eval(acc)

    return run


def round_robin(kernels, *, window=3, tol=0.05, min_rounds=4, max_rounds=12):
    """Time every kernel of ``{key: fn}`` once per round, round after round, until each one's last ``window``
    times agree within ``tol`` (or ``max_rounds``): ``{key: {"median", "spread", "first", "runs", "times"}}``.

    Kernels timed in the same rounds share the machine's load, so their ratios are fair even when the
    absolute times drift (a shared machine).
    """
    import drjit as dr

    times = {k: [] for k in kernels}
    for rnd in range(max_rounds):
        for k, fn in kernels.items():
            t0 = time.perf_counter()
            fn()
            dr.sync_thread()
            times[k].append(time.perf_counter() - t0)
        if rnd + 1 >= max(min_rounds, window + 1) and all(_spread(t[-window:]) <= tol for t in times.values()):
            break
    return {k: {"median": statistics.median(t[-window:]), "spread": _spread(t[-window:]), "first": t[0],
                "runs": len(t), "times": t} for k, t in times.items()}


def sampling_efficiency(bsdf, n, views_deg=((10, 0), (40, 30), (70, 200))):
    """Relative standard deviation of the albedo estimator: btf sampler vs cosine sampling.

    For a fixed view, ``E[eval / pdf]`` over sampled lights is the directional
    albedo; the relative standard deviation of ``eval / pdf`` (luminance) is the
    noise per sample.  Returns ``[(theta_v, phi_v, rsd_btf, rsd_cosine)]``.
    """
    import drjit as dr
    import mitsuba as mi
    import numpy as np

    out = []
    for t, p in views_deg:
        t_r, p_r = np.radians(t), np.radians(p)
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.uv = mi.Point2f(0.37, 0.61)
        si.wi = mi.Vector3f(float(np.sin(t_r) * np.cos(p_r)), float(np.sin(t_r) * np.sin(p_r)), float(np.cos(t_r)))
        rng = mi.PCG32(n, dr.arange(mi.UInt64, n))
        s1, s2 = rng.next_float32(), mi.Point2f(rng.next_float32(), rng.next_float32())
        _, w = bsdf.sample(mi.BSDFContext(), si, s1, s2)
        wb = np.array(mi.luminance(w))
        wo = mi.warp.square_to_cosine_hemisphere(s2)
        v = bsdf.eval(mi.BSDFContext(), si, wo)
        wc = np.array(mi.luminance(v) / dr.maximum(mi.warp.square_to_cosine_hemisphere_pdf(wo), 1e-12))
        out.append((t, p, wb.std() / wb.mean(), wc.std() / wc.mean()))
    return out


def diffuse_scene_xml():
    """``scenes/bunny.xml`` with the btf material replaced by Mitsuba's diffuse."""
    import re

    from mitsuba_btf import scene_render

    text = open(os.path.join(scene_render.SCENES, "bunny.xml"), encoding="utf-8").read()
    return re.sub(r'<bsdf type="btf".*?</bsdf>', '<bsdf type="diffuse" id="material"/>', text, flags=re.S)


def bunny_dict(bsdf, spp, res):
    """The scene of ``scenes/bunny.xml`` (envmap, its defaults) as a ``mi.load_dict`` dictionary."""
    import mitsuba as mi

    from mitsuba_btf import scene_render

    return {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 3},
        "sensor": {"type": "perspective", "fov": 30,
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0.9, 0.9, 2.4], target=[0, 0.45, 0],
                                                              up=[0, 1, 0]),
                   "sampler": {"type": "independent", "sample_count": spp},
                   "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "gaussian"}}},
        "bunny": {"type": "ply", "filename": os.path.join(scene_render.SCENES, "bunny.ply"), "bsdf": bsdf},
        "light": {"type": "envmap", "filename": os.path.join(scene_render.SCENES, "envmap.exr"), "scale": 0.7,
                  "to_world": mi.ScalarTransform4f().rotate([0, 1, 0], 0.0)},
    }


def render_scenes(modes, spp, res):
    """``{(form, mode): scene}``: the bunny in every mode and with ``diffuse``, as XML and as a dict."""
    import mitsuba as mi

    import mitsuba_btf
    from mitsuba_btf import scene_render

    mi.file_resolver().prepend(scene_render.SCENES)
    out = {}
    for name, (fn, ft, st) in modes.items():
        out["xml", name] = scene_render.load_scene("bunny", fn, light="envmap", spp=spp, resolution=(res, res),
                                                   variant=mi.variant(), filter_type=ft, stochastic=st)
        sc = mi.load_dict(bunny_dict({"type": "btf", "filename": fn, "filter_type": ft, "stochastic": st,
                                      "tile": 6.0}, spp, res))
        mitsuba_btf.prepare(sc)
        out["dict", name] = sc
    out["xml", "diffuse"] = mi.load_string(diffuse_scene_xml(), light="envmap", spp=str(spp), width=str(res),
                                           height=str(res))
    out["dict", "diffuse"] = mi.load_dict(bunny_dict({"type": "diffuse"}, spp, res))
    return out


def _history():
    """Host-side totals of the kernels launched since the last call: (execution, codegen, compile) in seconds."""
    import drjit as dr

    ex = cg = be = 0.0
    for k in dr.kernel_history():
        ex += k.get("execution_time", 0.0) / 1e3
        cg += k.get("codegen_time", 0.0) / 1e3
        be += k.get("backend_time", 0.0) / 1e3
    return ex, cg, be


def bench_render(scenes, spp, *, window=3, tol=0.05, max_rounds=10):
    """Round-robin renders of every scene until each one's last ``window`` times agree within ``tol``.

    Returns ``{key: {"median", "spread", "first", "settled_round", "times", "cpu", "cpu_median", "trace",
    "codegen", "compile", "execute"}}`` (``cpu``: the process's CPU seconds per render, all threads; the
    last four: per render, seconds, from Dr.Jit's kernel history; ``trace`` is the rest of the wall time:
    Python and IR construction on the host).
    """
    import drjit as dr
    import mitsuba as mi

    rec = {k: {"times": [], "cpu": [], "trace": [], "codegen": [], "compile": [], "execute": []} for k in scenes}
    for rnd in range(max_rounds):
        for key, sc in scenes.items():
            with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
                dr.kernel_history()  # clear
                t0, c0 = time.perf_counter(), time.process_time()
                dr.eval(mi.render(sc, spp=spp, seed=rnd))
                dr.sync_thread()
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                ex, cg, be = _history()
            r = rec[key]
            r["times"].append(wall)
            r["cpu"].append(cpu)
            r["execute"].append(ex)
            r["codegen"].append(cg)
            r["compile"].append(be)
            r["trace"].append(max(0.0, wall - ex - cg - be))
        if rnd + 1 >= window + 1 and all(_spread(r["times"][-window:]) <= tol for r in rec.values()):
            break
    for r in rec.values():
        t = r["times"]
        r["median"], r["spread"], r["first"] = statistics.median(t[-window:]), _spread(t[-window:]), t[0]
        r["cpu_median"] = statistics.median(r["cpu"][-window:])
        # The first round from which every later time stays within tol of the final median.
        med = r["median"]
        r["settled_round"] = next(i for i in range(len(t)) if all(abs(x - med) <= tol * med for x in t[i:])) \
            if abs(t[-1] - med) <= tol * med else None
    return rec


def default_material():
    """The analytic 8 x 8 material as exact MLVQ codebooks with its mip levels (4 x 4, 2 x 2, 1 x 1)."""
    from btfcore import codebooks, mip
    from btfcore import parameterization as param
    from mitsuba_btf import batch

    rgb = batch.analytic_rgb(8, 8, seed=0, exponent=12.0).reshape(8, 8, *param.GRID_SHAPE, 3)
    stacked, sizes, pos = mip.stack(rgb)
    m = mip.split(codebooks.build_exact(stacked, 1, stacked.shape[0], scheme=2), sizes, pos)
    return m, "analytic 8x8 texels, exact codebooks, scheme 2, 3 mip levels (in memory)"


def sources(btf):
    """In-memory sources of the material without and with mip levels: ``(plain, mip or None, description)``."""
    from dataclasses import replace

    import mitsuba_btf

    if btf is None:
        m, what = default_material()
    elif btf.endswith(".mlvq"):
        from btfcore import mlvq_format

        m, what = mlvq_format.read_mlvq(btf), os.path.basename(btf)
    else:
        from btfcore import container

        b = container.open_btf(btf)
        return (mitsuba_btf.memory_source(b), mitsuba_btf.memory_source(b, mipmap=True),
                os.path.basename(btf) + " (pyramid built at load)")
    plain = mitsuba_btf.memory_source(replace(m, mip=[]))
    return plain, (mitsuba_btf.memory_source(m) if m.mip else None), what


#: The modes: (filter_type, stochastic) and what they are.
MODES = {
    "exact": ("bilinear", "none", "bilinear, every tap and corner (the exact filter)"),
    "texels": ("bilinear", "texels", "bilinear, one texel tap drawn by its weight"),
    "texels+view": ("bilinear", "texels+view", "one texel tap and one view corner drawn"),
    "nearest": ("nearest", "none", "one texel, exact corners"),
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--btf", help="a .mlvq or resampled .btfc file (default: in-memory analytic MLVQ)")
    ap.add_argument("--n", type=int, default=1_000_000, help="evaluations per kernel (default 1e6)")
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--tol", type=float, default=0.05, help="stable when the last --window times lie within this")
    ap.add_argument("--window", type=int, default=3)
    ap.add_argument("--max-rounds", type=int, default=10, help="render rounds at most (default 10)")
    ap.add_argument("--skip-render", action="store_true", help="evaluations and floors only")
    ap.add_argument("--variants", default=None, help="comma-separated (default: llvm_ad_rgb, cuda_ad_rgb if present)")
    ap.add_argument("--record", metavar="NAME", help="write docs/results/NAME.json (figures and tables)")
    args = ap.parse_args(argv)

    import mitsuba as mi

    from compressor import results
    from mitsuba_btf import scene_render

    started = results.provenance()
    variants = args.variants.split(",") if args.variants else ["llvm_ad_rgb"]
    if not args.variants and scene_render.default_variant() == "cuda_ad_rgb":
        variants.append("cuda_ad_rgb")
    print(f"threads: {os.cpu_count()} cores visible; n = {args.n:,} evaluations; render {args.res}x{args.res}, "
          f"{args.spp} spp")
    figures, tables = {}, {}
    for v in variants:
        mi.set_variant(v)
        import mitsuba_btf  # noqa: F401

        plain, with_mip, what = sources(args.btf)
        configs = {k: (plain, ft, st) for k, (ft, st, _) in MODES.items()}
        if with_mip is not None:
            configs["mip"] = (with_mip, "bilinear", "none")
        bsdfs = {k: mi.load_dict({"type": "btf", "filename": fn, "filter_type": ft, "stochastic": st})
                 for k, (fn, ft, st) in configs.items()}
        for b in bsdfs.values():
            configure(b)
        table = max(1, bsdfs["nearest"].host.nbytes // 4)
        fig = {"material": what, "table_bytes": table * 4, "n": args.n, "modes": {}}
        t_trace = bench_eval(bsdfs["nearest"], 1)["median"]
        gathers = {k: count_gathers(b) for k, b in bsdfs.items()}
        kernels = {}
        for k, b in bsdfs.items():
            kernels["eval", k], kernels["sample", k] = eval_kernel(b, args.n), sample_kernel(b, args.n)
        for g in sorted(set(gathers.values())):
            kernels["random", g] = floor_kernel(table, g, args.n)
            kernels["coherent", g] = floor_kernel(table, g, args.n, coherent=True)
        tt = round_robin(kernels, window=args.window, tol=args.tol)
        for k in bsdfs:
            g = gathers[k]
            te, ts, fr, fc = tt["eval", k], tt["sample", k], tt["random", g], tt["coherent", g]
            fig["modes"][k] = {"gathers": g, "eval": te, "sample": ts, "random_floor": fr, "coherent_floor": fc,
                               "eval_Ms": args.n / te["median"] / 1e6, "sample_Ms": args.n / ts["median"] / 1e6,
                               "eval_over_random": te["median"] / fr["median"],
                               "eval_over_coherent": te["median"] / fc["median"]}
        fig["trace_1_lane_s"] = t_trace
        ev = fig["modes"]
        print(f"\n[{v}] material: {what}; tables {table * 4 / 1e6:.1f} MB")
        print("  mode               gathers/eval  eval M/s (spread)  x exact   sample M/s  / random floor  / coherent floor")
        for k, r in ev.items():
            print(f"  {k:<13} {_gathers_text(r['gathers']):>17}  {r['eval_Ms']:8.2f} ({r['eval']['spread']:4.0%})  "
                  f"{r['eval']['median'] / ev['exact']['eval']['median']:6.2f}   {r['sample_Ms']:8.2f}"
                  f"   {r['eval_over_random']:12.2f}  {r['eval_over_coherent']:14.2f}")
        print(f"  (eval times include tracing the Python BSDF: {t_trace * 1e3:.1f} ms for a 1-lane call)")
        tables[f"eval_{v}"] = {
            "columns": ["mode", "gathers / eval", "eval M/s", "spread", "time / exact", "sample M/s",
                        "eval / random floor", "eval / coherent floor"],
            "rows": [[f"`{k}`", _gathers_text(r["gathers"]), round(r["eval_Ms"], 2), f"{r['eval']['spread']:.0%}",
                      round(r["eval"]["median"] / ev["exact"]["eval"]["median"], 2), round(r["sample_Ms"], 2),
                      round(r["eval_over_random"], 2), round(r["eval_over_coherent"], 2)] for k, r in ev.items()],
            "note": (f"{what}, {table * 4 / 1e6:.1f} MB of tables, {v}, n = {args.n:,} lanes per kernel; every "
                     f"kernel timed once per round, round after round, medians of the last {args.window} rounds "
                     f"(spread: their range / median; stable when within {args.tol:.0%}, else after 12 rounds). "
                     "A floor makes the same random inputs in the kernel and makes the same gathers per lane as "
                     "the mode's `eval` (32-bit gathers and packet gathers of two words; random: independent "
                     "random indices; coherent: consecutive words from one random offset).")}
        if not args.skip_render:
            scenes = render_scenes({k: c for k, c in configs.items() if k != "mip"}, args.spp, args.res)
            rr = bench_render(scenes, args.spp, window=args.window, tol=args.tol, max_rounds=args.max_rounds)
            fig["render"] = {f"{form}/{k}": r for (form, k), r in rr.items()}
            print(f"  bunny {args.res}x{args.res}, {args.spp} spp (median of the last {args.window}, spread; "
                  "first render; round settled; trace/exec of the last render):")
            rows = []
            for k in list(configs) + ["diffuse"]:
                if ("xml", k) not in rr:
                    continue
                cells = [f"`{k}`"]
                line = f"    {k:<12}"
                for form in ("xml", "dict"):
                    r, d = rr[form, k], rr[form, "diffuse"]
                    ratio = r["median"] / d["median"]
                    line += (f"  {form}: {r['median']:.3f} s ({r['spread']:.0%}) x{ratio:.2f} diffuse, first "
                             f"{r['first']:.2f} s, settled {r['settled_round']}, trace {r['trace'][-1]:.3f} s "
                             f"exec {r['execute'][-1]:.3f} s")
                    cells += [f"{r['median']:.3f} s ± {r['spread'] * r['median'] / 2:.3f}", round(ratio, 2),
                              round(r["cpu_median"] / d["cpu_median"], 2),
                              f"{r['first']:.2f} s", r["settled_round"] if r["settled_round"] is not None else "no",
                              f"{r['trace'][-1]:.3f} / {r['execute'][-1]:.3f}"]
                print(line)
                rows.append(cells)
            tables[f"render_{v}"] = {
                "columns": ["mode", "XML: time", "/ diffuse", "CPU / diffuse", "first", "settled (round)",
                            "trace / execute s", "dict: time", "/ diffuse", "CPU / diffuse", "first",
                            "settled (round)", "trace / execute s"],
                "rows": rows,
                "note": (f"Bunny {args.res} x {args.res}, {args.spp} spp, envmap, path depth 3, {v}; each scene "
                         f"rendered in turn, round after round, until every scene's last {args.window} times "
                         f"agreed within {args.tol:.0%} (at most {args.max_rounds} rounds): time = their median "
                         "± half their range; first = the first render (tracing and compiling); settled = the "
                         "round from which every render stayed within the tolerance of the median; CPU / diffuse: the "
                         "ratio of the process's CPU seconds (all threads), which other jobs inflate less; trace / "
                         "execute = the last render's host time outside kernels (Python, IR) and its kernels' "
                         "execution (Dr.Jit's kernel history).")}
        eff = sampling_efficiency(bsdfs["exact"], 200_000)
        fig["sampling"] = [{"theta_v": t, "phi_v": p, "rsd_btf": rb, "rsd_cosine": rc} for t, p, rb, rc in eff]
        for t, p, rb, rc in eff:
            ratio = f"variance ratio {(rc / rb) ** 2:.1f}" if rb > 1e-4 else "sampler exact to float precision"
            print(f"  sampling (exact), view ({t:2d}, {p:3d}) deg: relative std of eval/pdf {rb:.3g} (btf sampler) "
                  f"vs {rc:.3f} (cosine), {ratio}")
        figures[v] = fig
    if args.record:
        path = results.record(args.record, figures, started=started, tables=tables)
        print(f"recorded {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
