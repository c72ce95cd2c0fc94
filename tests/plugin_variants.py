"""The JIT variant the plugin's tests run in: ``llvm_ad_rgb``, or ``MLVQ_JIT_VARIANT``.

``tools/gpu_check.sh`` sets ``MLVQ_JIT_VARIANT=cuda_ad_rgb`` (and
``MLVQ_TEST_VARIANTS=cuda_ad_rgb`` for the tests that take the ``variant``
fixture), so the same tests run on a GPU.
"""
import os

JIT_VARIANT = os.environ.get("MLVQ_JIT_VARIANT", "llvm_ad_rgb")
