"""btfcore: the facts both sides of mitsuba-btf share, defined once.

The compressor (:mod:`compressor`) writes what the plugin (:mod:`mitsuba_btf`)
reads; everything both must agree on lives here, with numpy as its only
dependency (and ``numba``, imported only to code or decode a
context-coded stream, :mod:`~btfcore.range_code`) and no side effect on import:

==============================  ==============================================================
:mod:`~btfcore.parameterization`  directions, the UBO direction sets, the 16 x 7 x 11 x 11 MLVQ grid
:mod:`~btfcore.colour`            the colour model: luminance and chroma (LDR ratios, HDR LogLuv)
:mod:`~btfcore.codebooks`         the MLVQ codebook structure, the PDF decomposition, a numpy decoder
:mod:`~btfcore.quantize`          scale quantizers and index widths
:mod:`~btfcore.huffman`           index stream coding (fixed width, canonical Huffman)
:mod:`~btfcore.context_coding`    context-coded index streams (adaptive range code of predicted tokens)
:mod:`~btfcore.range_code`        its compiled token model and range coder (numba)
:mod:`~btfcore.entropy`           empirical entropies of index streams (alone and given a neighbour)
:mod:`~btfcore.mip`               the mip pyramid's layout
:mod:`~btfcore.prefix`            the 16-byte prefix of both file formats
:mod:`~btfcore.container`         the ``.btfc`` container (measured and resampled tensors)
:mod:`~btfcore.mlvq_format`       the ``.mlvq`` file: writer, validating reader
:mod:`~btfcore.sizes`             size accounting (C.R.1, C.R.4, HC, stored)
:mod:`~btfcore.atomic`            atomic file output (nothing half-written under a target's name)
:mod:`~btfcore.errors`            the error types for bad input and bad settings
:mod:`~btfcore.llvm`              where Dr.Jit finds its libLLVM (called explicitly, never on import)
==============================  ==============================================================
"""
