"""The MLVQ encoder engine: online threshold vector quantization, breadth-first over batches of texels.

The rest of the package uses it through :func:`compress` (and the option
helpers below).  Modules, in the order data flows through them:

===================================  ==========================================================
:mod:`~compressor.vq.source`         the input (resampled texels), worker processes, run keys
:mod:`~compressor.vq.thresholds`     the quality knob: per-level SSIM thresholds, chroma tolerance
:mod:`~compressor.vq.settings`       :class:`EncoderSettings`: everything that shapes the codebooks
:mod:`~compressor.vq.sketch`         short DCT sketches that stand for long vectors in the search
:mod:`~compressor.vq.index`          candidate search (FAISS flat / HNSW behind one interface)
:mod:`~compressor.vq.books`          codebooks: entries, decoding on demand, their indexes
:mod:`~compressor.vq.score`          exact scores of pairs: vector SSIM (numpy)
:mod:`~compressor.vq.chroma`         the chroma error
:mod:`~compressor.vq.opencl_scorer`  the same scores in OpenCL kernels
:mod:`~compressor.vq.walk`           the walk: pruning top-down, insertion bottom-up, per batch
:mod:`~compressor.vq.compact`        dropping entries nothing references
:mod:`~compressor.vq.encode`         one codebook set for a whole input: batches, progress, checkpoints
:mod:`~compressor.vq.bands`          optional row bands in parallel processes, merged
:mod:`~compressor.vq.driver`         :func:`compress`: one set, bands, or ``--scheme best``
:mod:`~compressor.vq.pyramid`        :func:`compress_mip`: a BTF and its mip pyramid against one set
===================================  ==========================================================
"""
from .driver import compress, compress_best, cr4_bytes
from .encode import auto_backend, make_scorer
from .pyramid import compress_mip
from .source import run_key
from .settings import EncoderSettings
from .thresholds import (DEFAULT_PRESELECT, DEFAULT_QUALITY, TEXEL_BATCH, parse_scheme, parse_threshold,
                         thresholds_for)

__all__ = ["compress", "compress_best", "compress_mip", "cr4_bytes", "auto_backend", "make_scorer", "run_key",
           "EncoderSettings", "DEFAULT_PRESELECT", "DEFAULT_QUALITY", "TEXEL_BATCH", "parse_scheme", "parse_threshold",
           "thresholds_for"]
