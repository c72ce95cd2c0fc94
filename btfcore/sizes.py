"""Size accounting of MLVQ codebooks: raw, C.R.1, C.R.4 and Huffman-coded (HC).

The rules follow mlvq-reference.md section 7 (the paper's Table 1):

* raw: the measured UBO2003 data, ``81 * 81 * 3`` bytes per texel, times 1.5
  for HDR (12 bits per value);
* C.R.1: every scale, every index and every stored value 4 bytes;
* C.R.4: scales (and the level-1 luminance values, which are conditional
  probabilities quantized like scales) at :func:`btfcore.quantize.scale_bits`,
  every index at ``index_bits(child codebook size)``, chroma points as two
  float16 values;
* HC: C.R.4 with each index stream replaced by the smaller of its canonical
  Huffman coding (tree and sync table included) and its fixed-width stream;
* stored (ours, beyond the paper): what the ``.mlvq`` file holds, HC with
  more choices per index stream, the Huffman code of the differences of
  consecutive indices (:mod:`btfcore.huffman`, mode 2) and the context code
  (:mod:`btfcore.context_coding`, mode 3; only from a file's actual bytes,
  ``stored_bytes``: without them the plan covers modes 0-2).

Each stream is rounded up to whole bytes on its own, as the ``.mlvq`` file
stores it; the file's header and per-section mode bytes are not counted (they
are a few hundred bytes; :func:`compressor.mlvq_summary.describe` reports the
actual file size beside these figures).
"""
from __future__ import annotations

from . import huffman
from .codebooks import MLVQ
from .quantize import index_bits, scale_bits

#: Bytes per texel of the raw measured data (UBO2003: 81 views x 81 lights x RGB, 8 bits).
RAW_BYTES_PER_TEXEL = 81 * 81 * 3
#: HDR raw data has 12 bits per value.
HDR_FACTOR = 1.5


def raw_bytes(n_texels: int, hdr: bool) -> int:
    """Raw size of ``n_texels`` texels of measured data (see the module docstring)."""
    b = n_texels * RAW_BYTES_PER_TEXEL
    return int(b * HDR_FACTOR) if hdr else int(b)


def size_report(m: MLVQ, stored_bytes: dict | None = None) -> dict:
    """Sizes and compression ratios of a set of codebooks.

    Parameters
    ----------
    m : MLVQ
    stored_bytes : dict, optional
        Bytes of each index stream as a file actually stores it (by section
        name, e.g. ``"U4.index"``, the mode byte excluded); computed with
        :func:`btfcore.huffman.plan` when omitted.

    Returns
    -------
    dict
        ``raw_bytes``, ``cr1_bytes``, ``cr4_bytes``, ``hc_bytes``,
        ``stored_bytes``, the ratios ``cr1``, ``cr4``, ``hc``, ``stored`` (raw
        size over each), and ``streams``: per stream ``count`` and its
        ``cr1``, ``cr4``, ``hc`` and ``stored`` bytes.

    Examples
    --------
    Codebooks with no sharing at all (:func:`~btfcore.codebooks.build_exact`) are larger than the raw
    data they hold:

    >>> import numpy as np
    >>> from btfcore.codebooks import build_exact
    >>> rgb = np.random.default_rng(0).random((4, 16, 7, 11, 11, 3), dtype=np.float32)
    >>> rep = size_report(build_exact(rgb, 2, 2, scheme=2))
    >>> round(rep["cr4"], 3), rep["raw_bytes"] == 4 * 81 * 81 * 3
    (0.196, True)
    """
    from .mlvq_format import CODES, FLOAT16, INDEX, _section_specs, _streams, check_shapes

    m.validate()
    check_shapes(m)
    sb = scale_bits(m.hdr)
    streams = _streams(m)
    out = {}
    for name, enc, count, alphabet in _section_specs(m.scheme, m.codebook_sizes(), m.height, m.width):
        cr1 = 4 * count
        if enc == INDEX:
            cr4 = huffman.packed_bytes(count, index_bits(alphabet))
            p = huffman.plan(streams[name], alphabet)
            hc = p.hc_bytes
            stored = int(stored_bytes[name]) if stored_bytes is not None and name in stored_bytes else p.bytes
        elif enc == CODES:
            cr4 = hc = stored = huffman.packed_bytes(count, sb)
        else:
            assert enc == FLOAT16
            cr4 = hc = stored = 2 * count
        out[name] = {"count": int(count), "cr1": int(cr1), "cr4": int(cr4), "hc": int(hc), "stored": int(stored)}
    raw = raw_bytes(m.n_texels, m.hdr)
    keys = ("cr1", "cr4", "hc", "stored")
    tot = {k: sum(s[k] for s in out.values()) for k in keys}
    return {"raw_bytes": raw, **{f"{k}_bytes": tot[k] for k in keys}, **{k: raw / tot[k] for k in keys},
            "streams": out}
