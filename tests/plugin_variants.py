"""The JIT variant the plugin's tests run in: ``llvm_ad_rgb``, or ``MLVQ_JIT_VARIANT``.

``tools/gpu_check.sh`` sets ``MLVQ_JIT_VARIANT=cuda_ad_rgb`` (and
``MLVQ_TEST_VARIANTS=cuda_ad_rgb`` for the tests that take the ``variant``
fixture), so the same tests run on a GPU.
"""
import os

JIT_VARIANT = os.environ.get("MLVQ_JIT_VARIANT", "llvm_ad_rgb")


def chi2_adapters(make):
    """``(sample_func, pdf_func)`` for :class:`mitsuba.chi2.ChiSquareTest` from ``make(n) -> (bsdf, si)``.

    A sample whose weight is zero (the plugin refused it) counts with weight 0, as Mitsuba's own BSDF
    adapter does.
    """
    import drjit as dr
    import mitsuba as mi

    def sample_func(sample):
        b, si = make(dr.width(sample))
        bs, weight = b.sample(mi.BSDFContext(), si, sample[0], mi.Vector2f([sample[1], sample[2]]))
        w = dr.full(mi.Float, 1.0, dr.width(weight))
        w[dr.all(weight == 0)] = 0
        return bs.wo, w

    def pdf_func(wo):
        b, si = make(dr.width(wo))
        return b.pdf(mi.BSDFContext(), si, wo)

    return sample_func, pdf_func
