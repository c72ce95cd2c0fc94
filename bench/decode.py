"""Decoding speed of the ``btf`` plugin, measured side by side in one run.

1. BTF evaluations per second (``bsdf.eval`` on random uv, wi, wo, all inside
   one Dr.Jit kernel) for each texel filter side by side: ``nearest`` (one
   texel), ``bilinear`` (four, the default) and ``mip`` (bilinear on the two
   mip levels around a footprint drawn uniformly over the pyramid: up to
   eight), with their ratios to ``nearest``; and ``sample`` (a sampled
   direction with its ``eval`` and the exact ``pdf`` of the tap mixture) per
   second the same way.
2. Beside ``nearest``, a plain Dr.Jit gather kernel that reads the same
   number of random values per lane from a table of the same size: the
   memory-bound floor.  The ratio ``eval / floor`` says how close the decoder
   is to the cost of its memory traffic alone.
3. Render time of the bunny (``scenes/bunny.xml``, envmap) with ``btf`` in
   each filter against the same scene with Mitsuba's ``diffuse``: the ratio
   is the price of the BTF material in a full path tracer.
4. Sampling efficiency: the relative standard deviation of ``eval / pdf``
   for the plugin's sampler and for cosine-weighted sampling, per view.

Run in ``llvm_ad_rgb`` and, where a CUDA device exists, ``cuda_ad_rgb``::

    python bench/interpolate.py [--btf FILE.mlvq] [--n 1000000] [--spp 16] [--res 256] [--variants cuda_ad_rgb]

Without ``--btf`` an in-memory MLVQ of a smooth analytic BTF (8 x 8 texels,
exact codebooks, scheme 2, with its mip levels) is used.  A ``--btf`` file
without mip levels skips the ``mip`` column.  Each kernel runs once to
compile and is then timed as the best of ``--repeat`` runs.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit


def _timed(fn, repeat):
    import drjit as dr

    fn()  # compile (and warm the kernel cache)
    dr.sync_thread()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        dr.sync_thread()
        best = min(best, time.perf_counter() - t0)
    return best


def count_gathers(bsdf):
    """Gathers per ``eval`` lane, counted while tracing one evaluation."""
    import drjit as dr
    import mitsuba as mi

    from mitsuba_btf import interpolate

    calls = [0]
    orig = interpolate.gather

    def counting(table, index, active=True):
        calls[0] += 1
        return orig(table, index, active)

    interpolate.gather = counting
    try:
        si = dr.zeros(mi.SurfaceInteraction3f, 1)
        si.wi = mi.Vector3f(0, 0.5, 0.8)
        si.uv = mi.Point2f(0.3, 0.3)
        dr.eval(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(0.1, 0.2, 0.9)))
    finally:
        interpolate.gather = orig
    return calls[0]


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


def bench_eval(bsdf, n, repeat):
    """Seconds for ``n`` evaluations, inputs generated in-kernel by a PCG32."""
    import drjit as dr
    import mitsuba as mi

    levels = configure(bsdf) if hasattr(bsdf, "levels") else 0

    def run():
        _, si, wo = _random_si(n, levels)
        v = bsdf.eval(mi.BSDFContext(), si, wo)
        dr.eval(v.x + v.y + v.z)

    return _timed(run, repeat)


def bench_sample(bsdf, n, repeat):
    """Seconds for ``n`` calls of ``sample`` (direction, ``eval`` and the mixture ``pdf``)."""
    import drjit as dr
    import mitsuba as mi

    levels = configure(bsdf)

    def run():
        rng, si, _ = _random_si(n, levels)
        bs, w = bsdf.sample(mi.BSDFContext(), si, rng.next_float32(), mi.Point2f(rng.next_float32(),
                                                                                  rng.next_float32()))
        dr.eval(w.x + w.y + w.z + bs.pdf)

    return _timed(run, repeat)


def bench_floor(table_size, gathers, n, repeat, coherent=False):
    """Seconds for ``n`` lanes each summing ``gathers`` random reads of a float table.

    The table has the next power of two at or above ``table_size`` entries, so
    a random index costs one multiply-add and a mask (an LCG step), not a
    division: the kernel is as close to pure memory traffic as Dr.Jit gets.
    ``coherent=True`` reads ``gathers`` consecutive values from one random
    offset per lane instead (the best case of locality; the decoder's 16
    corners and 11-value rows lie between the two).
    """
    import drjit as dr
    import mitsuba as mi

    size = 1 << max(1, (int(table_size) - 1).bit_length())
    table = dr.arange(mi.Float, size) * 1e-6
    dr.eval(table)

    def run():
        state = dr.arange(mi.UInt32, n) * 2654435761 + 12345
        acc = mi.Float(0)
        base = (state >> 7) & (size - 1)
        for i in range(gathers):
            if coherent:
                idx = (base + i) & (size - 1)
            else:
                state = state * 1664525 + 1013904223
                idx = (state >> 7) & (size - 1)
            acc += dr.gather(mi.Float, table, idx)
        dr.eval(acc)

    return _timed(run, repeat)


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


def bench_render(sources, spp, res, repeat):
    """Seconds per bunny frame for each ``{name: (filename, filter_type)}`` and for ``diffuse``."""
    import drjit as dr
    import mitsuba as mi

    from mitsuba_btf import scene_render

    params = dict(light="envmap", spp=str(spp), width=str(res), height=str(res))
    mi.file_resolver().prepend(scene_render.SCENES)
    scenes = {name: scene_render.load_scene("bunny", fn, light="envmap", spp=spp, resolution=(res, res),
                                      variant=mi.variant(), filter_type=ft)
              for name, (fn, ft) in sources.items()}
    scenes["diffuse"] = mi.load_string(diffuse_scene_xml(), **params)

    def run(sc):
        def f():
            dr.eval(mi.render(sc, spp=spp, seed=0))
        return f

    return {name: _timed(run(sc), repeat) for name, sc in scenes.items()}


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

        m, what = mlvq_format.read_mlvq(btf), btf
    else:
        from btfcore import container

        b = container.open_btf(btf)
        return mitsuba_btf.memory_source(b), mitsuba_btf.memory_source(b, mipmap=True), btf + " (pyramid built at load)"
    plain = mitsuba_btf.memory_source(replace(m, mip=[]))
    return plain, (mitsuba_btf.memory_source(m) if m.mip else None), what


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--btf", help="a .mlvq or resampled .btfc file (default: in-memory analytic MLVQ)")
    ap.add_argument("--n", type=int, default=1_000_000, help="evaluations per kernel (default 1e6)")
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--variants", default=None, help="comma-separated (default: llvm_ad_rgb, cuda_ad_rgb if present)")
    args = ap.parse_args(argv)

    import mitsuba as mi

    from mitsuba_btf import scene_render

    variants = args.variants.split(",") if args.variants else ["llvm_ad_rgb"]
    if not args.variants and scene_render.default_variant() == "cuda_ad_rgb":
        variants.append("cuda_ad_rgb")
    print(f"threads: {os.cpu_count()} cores visible; n = {args.n:,} evaluations; render {args.res}x{args.res}, "
          f"{args.spp} spp")
    for v in variants:
        mi.set_variant(v)
        import mitsuba_btf  # noqa: F401

        plain, with_mip, what = sources(args.btf)
        configs = {"nearest": (plain, "nearest"), "bilinear": (plain, "bilinear")}
        if with_mip is not None:
            configs["mip"] = (with_mip, "bilinear")
        bsdfs = {k: mi.load_dict({"type": "btf", "filename": fn, "filter_type": ft}) for k, (fn, ft) in configs.items()}
        near = bsdfs["nearest"]
        for b in bsdfs.values():
            configure(b)
        gathers = {k: count_gathers(b) for k, b in bsdfs.items()}
        table = max(1, near.host.nbytes // 4)
        t_eval = {k: bench_eval(b, args.n, args.repeat) for k, b in bsdfs.items()}
        t_samp = {k: bench_sample(b, args.n, args.repeat) for k, b in bsdfs.items()}
        g = gathers["nearest"]
        t_floor = bench_floor(table, g, args.n, args.repeat)
        t_coh = bench_floor(table, g, args.n, args.repeat, coherent=True)
        t_trace = bench_eval(near, 1, args.repeat)
        t_render = bench_render(configs, args.spp, args.res, args.repeat)
        eff = sampling_efficiency(bsdfs["bilinear"], 200_000)
        print(f"\n[{v}] material: {what}; tables {table * 4 / 1e6:.1f} MB")
        print("  filter      gathers/eval   eval M/s  (x nearest time)   sample M/s  (x nearest time)")
        for k in bsdfs:
            print(f"  {k:<10} {gathers[k]:>13}   {args.n / t_eval[k] / 1e6:8.2f}  ({t_eval[k] / t_eval['nearest']:5.2f})"
                  f"          {args.n / t_samp[k] / 1e6:8.2f}  ({t_samp[k] / t_samp['nearest']:5.2f})")
        if "mip" in bsdfs:
            print("  (mip: footprints spread uniformly over 2**-1 .. 2**levels texels, so most lookups blend two "
                  "levels; the gather count is of a traced lookup with all taps)")
        print(f"  gather floor     : {args.n / t_floor / 1e6:8.2f} M lanes/s  ({g} random gathers each, "
              f"{t_floor * 1e3:.1f} ms)")
        print(f"  coherent floor   : {args.n / t_coh / 1e6:8.2f} M lanes/s  ({g} consecutive values each, "
              f"{t_coh * 1e3:.1f} ms)")
        print(f"  ratio nearest eval time / random-gather time   : {t_eval['nearest'] / t_floor:6.2f}")
        print(f"  ratio nearest eval time / coherent-gather time : {t_eval['nearest'] / t_coh:6.2f}")
        print(f"  (eval times include tracing the Python BSDF: {t_trace * 1e3:.1f} ms for a 1-lane call)")
        dif = t_render["diffuse"]
        print("  bunny render     : " + ", ".join(f"{k} {t:.2f} s" for k, t in t_render.items()))
        print("  ratio to diffuse : " + ", ".join(f"{k} {t / dif:.2f}" for k, t in t_render.items() if k != "diffuse")
              + f"; bilinear / nearest {t_render['bilinear'] / t_render['nearest']:.2f}"
              + (f", mip / nearest {t_render['mip'] / t_render['nearest']:.2f}" if "mip" in t_render else ""))
        for t, p, rb, rc in eff:
            ratio = f"variance ratio {(rc / rb) ** 2:.1f}" if rb > 1e-4 else "sampler exact to float precision"
            print(f"  sampling (bilinear), view ({t:2d}, {p:3d}) deg: relative std of eval/pdf {rb:.3g} (btf sampler) "
                  f"vs {rc:.3f} (cosine), {ratio}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
