"""Decoding speed of the ``btf`` plugin, measured side by side in one run.

1. BTF evaluations per second (``bsdf.eval`` on random uv, wi, wo, all inside
   one Dr.Jit kernel) beside a plain Dr.Jit gather kernel that reads the same
   number of random values per lane from a table of the same size: the
   memory-bound floor.  The ratio ``eval / floor`` says how close the decoder
   is to the cost of its memory traffic alone.
2. Render time of the bunny (``scenes/bunny.xml``, envmap) with ``btf``
   against the same scene with Mitsuba's ``diffuse``: the ratio is the
   price of the BTF material in a full path tracer.
3. Sampling efficiency: the relative standard deviation of ``eval / pdf``
   for the plugin's sampler and for cosine-weighted sampling, per view.

Run in ``llvm_ad_rgb`` and, where a CUDA device exists, ``cuda_ad_rgb``::

    python bench/decode.py [--btf FILE.mlvq] [--n 1000000] [--spp 16] [--res 256]

Without ``--btf`` an in-memory MLVQ of a smooth analytic BTF (8 x 8 texels,
exact codebooks, scheme 2) is used.  Each kernel runs once to compile and is
then timed as the best of ``--repeat`` runs.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import compressor  # noqa: E402,F401  (wires Dr.Jit's LLVM before drjit loads)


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

    from mitsuba_btf import decode

    calls = [0]
    orig = decode.gather

    def counting(table, index, active=True):
        calls[0] += 1
        return orig(table, index, active)

    decode.gather = counting
    try:
        si = dr.zeros(mi.SurfaceInteraction3f, 1)
        si.wi = mi.Vector3f(0, 0.5, 0.8)
        si.uv = mi.Point2f(0.3, 0.3)
        dr.eval(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(0.1, 0.2, 0.9)))
    finally:
        decode.gather = orig
    return calls[0]


def bench_eval(bsdf, n, repeat):
    """Seconds for ``n`` evaluations, inputs generated in-kernel by a PCG32."""
    import drjit as dr
    import mitsuba as mi

    def run():
        rng = mi.PCG32(n, dr.arange(mi.UInt64, n))
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.uv = mi.Point2f(rng.next_float32(), rng.next_float32())
        si.wi = mi.warp.square_to_uniform_hemisphere(mi.Point2f(rng.next_float32(), rng.next_float32()))
        wo = mi.warp.square_to_uniform_hemisphere(mi.Point2f(rng.next_float32(), rng.next_float32()))
        v = bsdf.eval(mi.BSDFContext(), si, wo)
        dr.eval(v.x + v.y + v.z)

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

    from mitsuba_btf import render

    text = open(os.path.join(render.SCENES, "bunny.xml"), encoding="utf-8").read()
    return re.sub(r'<bsdf type="btf".*?</bsdf>', '<bsdf type="diffuse" id="material"/>', text, flags=re.S)


def bench_render(btf_file, spp, res, repeat):
    import drjit as dr
    import mitsuba as mi

    from mitsuba_btf import render

    params = dict(light="envmap", spp=str(spp), width=str(res), height=str(res))
    sc_btf = render.load_scene("bunny", btf_file, light="envmap", spp=spp, resolution=(res, res),
                               variant=mi.variant())
    mi.file_resolver().prepend(render.SCENES)
    sc_dif = mi.load_string(diffuse_scene_xml(), **params)

    def run(sc):
        def f():
            dr.eval(mi.render(sc, spp=spp, seed=0))
        return f

    return _timed(run(sc_btf), repeat), _timed(run(sc_dif), repeat)


def default_source():
    import mitsuba_btf
    from compressor import codebooks
    from compressor import parameterization as param
    from mitsuba_btf import batch

    rgb = batch.analytic_rgb(8, 8, seed=0, exponent=12.0)
    m = codebooks.build_exact(rgb.reshape(64, *param.GRID_SHAPE, 3), 8, 8, scheme=2)
    return mitsuba_btf.memory_source(m), "analytic 8x8 texels, exact codebooks, scheme 2 (in memory)"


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

    from mitsuba_btf import render

    variants = args.variants.split(",") if args.variants else ["llvm_ad_rgb"]
    if not args.variants and render.default_variant() == "cuda_ad_rgb":
        variants.append("cuda_ad_rgb")
    print(f"threads: {os.cpu_count()} cores visible; n = {args.n:,} evaluations; render {args.res}x{args.res}, "
          f"{args.spp} spp")
    for v in variants:
        mi.set_variant(v)
        import mitsuba_btf  # noqa: F401

        src, what = (args.btf, args.btf) if args.btf else default_source()
        bsdf = mi.load_dict({"type": "btf", "filename": src})
        host = bsdf.host if hasattr(bsdf, "host") else None
        g = count_gathers(bsdf)
        table = max(1, (host.nbytes // 4) if host is not None else 1 << 24)
        t_eval = bench_eval(bsdf, args.n, args.repeat)
        t_floor = bench_floor(table, g, args.n, args.repeat)
        t_coh = bench_floor(table, g, args.n, args.repeat, coherent=True)
        t_trace = bench_eval(bsdf, 1, args.repeat)
        t_btf, t_dif = bench_render(src, args.spp, args.res, args.repeat)
        eff = sampling_efficiency(bsdf, 200_000)
        print(f"\n[{v}] material: {what}; tables {table * 4 / 1e6:.1f} MB; {g} gathers per eval")
        print(f"  btf eval         : {args.n / t_eval / 1e6:8.2f} M evals/s  ({t_eval * 1e3:.1f} ms)")
        print(f"  gather floor     : {args.n / t_floor / 1e6:8.2f} M lanes/s  ({g} random gathers each, "
              f"{t_floor * 1e3:.1f} ms)")
        print(f"  coherent floor   : {args.n / t_coh / 1e6:8.2f} M lanes/s  ({g} consecutive values each, "
              f"{t_coh * 1e3:.1f} ms)")
        print(f"  ratio eval time / random-gather time   : {t_eval / t_floor:6.2f}")
        print(f"  ratio eval time / coherent-gather time : {t_eval / t_coh:6.2f}")
        print(f"  (eval times include tracing the Python BSDF: {t_trace * 1e3:.1f} ms for a 1-lane call)")
        print(f"  bunny render     : btf {t_btf:.2f} s, diffuse {t_dif:.2f} s, ratio {t_btf / t_dif:.2f}")
        for t, p, rb, rc in eff:
            ratio = f"variance ratio {(rc / rb) ** 2:.1f}" if rb > 1e-4 else "sampler exact to float precision"
            print(f"  sampling, view ({t:2d}, {p:3d}) deg: relative std of eval/pdf {rb:.3g} (btf sampler) vs "
                  f"{rc:.3f} (cosine), {ratio}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
