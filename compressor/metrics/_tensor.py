"""Errors of a decoded BTF tensor against its resampled original, independent of any render.

One pass over texel chunks (bounded memory: a 256 x 256 resampled tensor is
65,536 x 40,656 float32, 10.7 GB, memory-mapped from its ``.btfc``) gives:

``rmse``, ``rel_rmse``, ``max_abs``
    Over every RGB value of the tensor (linear units); ``rel_rmse`` is the RMS
    of the difference over the RMS of the original.
``ssim_mean``, ``ssim_min``, ``ssim_min_texel``
    Per texel, the compressor's vector SSIM (:func:`compressor.ssim.vector_ssim`,
    the one SSIM definition: windows of 11 along beta, scale factored out) of
    the luminance vector (13,552 samples, the luminance of the colour model
    that the file uses, :func:`btfcore.colour.rgb_to_lum_chroma`), original
    as the candidate; its mean over the texels, its minimum and the flat index
    (``y * width + x``) of the texel that has it.
``chroma_de_mean``, ``chroma_de_p95``
    The chroma error: CIEDE2000 between each original sample and the decoded
    sample scaled to the original's luminance, so that only a change of
    chromaticity counts, seen at the brightness of the original.  Both are
    tone-mapped with one exposure (:func:`compressor.metrics.auto_exposure`
    of the original: its 99th-percentile luminance shown at 0.8 of display
    white) and the sRGB curve, converted with :func:`skimage.color.rgb2lab`
    and compared with :func:`skimage.color.deltaE_ciede2000` (the conversion
    and formula of the render measure, :func:`compressor.metrics.delta_e`).
    Why this one: it is in units a person reads (1 is about a
    just-noticeable difference, 5 and more a different colour); it weighs a
    sample by how visible its colour is (a dark sample has little chroma to
    lose, which a ratio chroma such as the codec's ``Cb / Y`` would not
    see); and with the luminance error factored out it sees exactly what the
    luminance measures are blind to: a yellowed cloth scores high even where
    its luminance is exact, and a pure brightness error scores 0.  A decoded
    sample that is black where the original is not cannot be rescaled and
    counts with its whole difference.
``de_mean``, ``de_p95``
    The same CIEDE2000 without the rescaling: the whole colour difference of
    the samples, lightness included.
``de_mean_dark``, ``de_p95_dark``
    ``de_mean`` and ``de_p95`` two stops darker (:data:`DARK_STOPS`): the
    brightest samples, which the default exposure clips to white, are seen.
``channel_bias``, ``channel_bias_max``
    Per RGB channel, the luminance-weighted mean of the decoded tensor over
    that of the original, minus one (``sum Y_a b_c / sum Y_a a_c - 1``, the
    weight ``Y_a`` the original's Rec. 709 luminance): what a render that
    integrates over directions and texels sees as a colour or brightness
    shift; and the largest of the three in magnitude.
``energy_mean``, ``energy_max``
    Per texel, the energy error of the luminance vector (:func:`energy_error`,
    both vectors scaled to mean one): ``1 - sum xy / sum x^2``, the loss of
    the original's highlight energy (positive: highlights flattened), blind to
    noise that is uncorrelated with the original; its mean magnitude over the
    texels and its largest magnitude.
``peak_ratio``, ``dark_ratio``
    Over all texels, the decoded luminance of the brightest
    :data:`PEAK_FRACTION` of each texel's samples over the original's (1:
    highlights kept, below 1: flattened), and the same for the darker half
    of each texel's samples (above 1: shadows lifted).
``exposure``, ``de_samples``, ``n_texels``, ``colour_model``
    What the numbers were computed with.

The CIEDE2000 figures use every ``de_stride``-th sample of each texel (the
offset turning with the texel index, so the directions are covered evenly
across texels): converting all 888 million samples of a 256 x 256 tensor to
Lab would take most of an hour on two cores, while a mean over 55 million
of them is exact to far below the displayed digits.  The percentiles come from
a histogram with bins of 0.01 ΔE.
"""
from __future__ import annotations

import numpy as np

from btfcore import colour
from btfcore.container import release_pages
from ..ssim import vector_ssim
from ._delta_e import delta_e_lab, to_lab
from ._tonemap import LUMA_709, auto_exposure

#: Samples of a texel's tensor (16 x 7 x 11 x 11 grid directions).
SAMPLES = 16 * 7 * 11 * 11
#: Keys of :func:`tensor_errors`'s result, in the order reports print them.
KEYS = ("rel_rmse", "rmse", "max_abs", "ssim_mean", "ssim_min", "ssim_min_texel", "chroma_de_mean",
        "chroma_de_p95", "de_mean", "de_p95", "de_mean_dark", "de_p95_dark", "channel_bias", "channel_bias_max",
        "energy_mean", "energy_max", "peak_ratio", "dark_ratio", "exposure", "de_samples", "n_texels",
        "colour_model")
#: Texels read at once (64 texels of float64 RGB are 21 MB).
CHUNK = 64
#: Every DE_STRIDE-th sample of a texel enters the CIEDE2000 figures.
DE_STRIDE = 16
#: Texels (evenly spaced) whose samples choose the exposure.
EXPOSURE_TEXELS = 64
_HIST_BINS = np.linspace(0.0, 100.0, 10001)
#: The second CIEDE2000 exposure, in stops below the automatic one (shows the highlights).
DARK_STOPS = 2.0
#: The share of a texel's samples, its brightest, that ``peak_ratio`` compares.
PEAK_FRACTION = 0.01


def energy_error(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Energy error ``1 - sum(x y) / sum(x^2)`` of rows ``y`` against rows ``x``, both scaled to mean one.

    With both rows at mean one, ``sum(x y) / sum(x^2)`` is the mean of the ratio
    ``y / x`` weighted by ``x^2``: the share of the original's energy, which
    its brightest samples dominate, that the reconstruction keeps.  A
    flattened highlight (``y = m + b (x - m)``, ``b < 1``) gives
    ``(1 - b) var(x) / E[x^2] > 0``; noise uncorrelated with ``x`` gives 0 on
    average, however strong.  Zero rows count as exact against zero rows.

    Examples
    --------
    >>> x = np.array([[0.5, 0.5, 0.5, 2.5]])            # one highlight, mean one
    >>> float(energy_error(x, x)[0])
    0.0
    >>> round(float(energy_error(x, 1 + 0.5 * (x - 1))[0]), 4)   # contrast halved
    0.2143
    """
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    sx = x.mean(axis=-1, keepdims=True)
    sy = y.mean(axis=-1, keepdims=True)
    xn = np.where(sx > 0, x / np.where(sx > 0, sx, 1.0), 0.0)
    yn = np.where(sy > 0, y / np.where(sy > 0, sy, 1.0), 0.0)
    xx = np.einsum("...i,...i->...", xn, xn)
    xy = np.einsum("...i,...i->...", xn, yn)
    return np.where(xx > 0, 1.0 - xy / np.where(xx > 0, xx, 1.0), np.where(np.any(yn != 0, -1), 1.0, 0.0))


def _array(x):
    """The tensor of a BTF, or ``x`` itself (an ndarray's own ``.data`` is a memoryview, not ours)."""
    return x if isinstance(x, np.ndarray) else getattr(x, "data", x)


def _texel_rows(x, what: str):
    """``x`` (array-like or BTF) as a ``(T, SAMPLES, 3)`` view, without reading it."""
    data = _array(x)
    shape = tuple(np.shape(data))
    if len(shape) < 2 or shape[-1] != 3 or int(np.prod(shape[:-1])) % SAMPLES:
        raise ValueError(f"{what}: expected a resampled RGB tensor (..., 16, 7, 11, 11, 3), got shape {shape}")
    return np.asarray(data).reshape(-1, SAMPLES, 3) if not isinstance(data, np.ndarray) else data.reshape(-1, SAMPLES, 3)


def _decoder(decoded, n_texels: int):
    """A function ``(t0, t1) -> (t1 - t0, SAMPLES, 3)`` float64 over the decoded tensor, and its colour model."""
    from btfcore.codebooks import MLVQ, decode_texels

    if isinstance(decoded, MLVQ):
        if decoded.n_texels != n_texels:
            raise ValueError(f"the MLVQ has {decoded.n_texels} texels, the reference {n_texels}")

        def read(t0, t1):
            return decode_texels(decoded, np.arange(t0, t1)).reshape(t1 - t0, SAMPLES, 3).astype(np.float64)

        return read, decoded.colour_model, decoded.hdr
    rows = _texel_rows(decoded, "decoded")
    if rows.shape[0] != n_texels:
        raise ValueError(f"decoded tensor has {rows.shape[0]} texels, the reference {n_texels}")
    data = _array(decoded)

    def read(t0, t1):
        out = np.asarray(rows[t0:t1], dtype=np.float64)
        release_pages(data)
        return out

    return read, None, getattr(decoded, "hdr", None)


def _percentile(hist: np.ndarray, q: float) -> float:
    """The ``q``-th percentile of the histogram over :data:`_HIST_BINS` (lower edge of its bin: at most 0.01 low)."""
    n = hist.sum()
    if n == 0:
        return 0.0
    k = int(np.searchsorted(np.cumsum(hist), q / 100.0 * n))
    return float(_HIST_BINS[min(k, len(_HIST_BINS) - 1)])


def _lab(rgb: np.ndarray, exposure: float) -> np.ndarray:
    """Samples ``(k, 3)`` to Lab ``(k, 3)`` through the image measure's conversion."""
    return to_lab(rgb[None], exposure)[0]


def tensor_errors(reference, decoded, *, hdr: bool | None = None, colour_model: str | None = None,
                  exposure: float | None = None, chunk: int = CHUNK, de_stride: int = DE_STRIDE,
                  progress: bool = False) -> dict:
    """Errors of a decoded BTF tensor against its resampled original, streamed over texel chunks.

    Parameters
    ----------
    reference : btfcore.container.BTF or array_like
        The resampled original, ``(H, W, 16, 7, 11, 11, 3)`` (or any shape
        whose leading axes are texels and whose trailing ones are the 13,552
        grid samples times RGB); a memory-mapped ``.btfc`` is read one chunk
        at a time and its pages released after each.
    decoded : btfcore.codebooks.MLVQ, btfcore.container.BTF or array_like
        The reconstruction: an MLVQ is decoded chunk by chunk
        (:func:`btfcore.codebooks.decode_texels`, the decoder the plugin
        mirrors), a BTF or array is read like ``reference``.
    hdr : bool, optional
        Chooses the colour model whose luminance the SSIM compares
        (:func:`btfcore.colour.default_model`); taken from ``reference`` or
        ``decoded`` when they carry it.  Ignored when ``decoded`` is an MLVQ
        or ``colour_model`` is given.
    colour_model : str, optional
        One of :data:`btfcore.colour.MODELS`; default: the MLVQ's, else
        the default of ``hdr``.
    exposure : float, optional
        Stops for the CIEDE2000 tone map; default
        :func:`compressor.metrics.auto_exposure` of up to 64 evenly spaced
        texels of ``reference``.
    chunk : int
        Texels per chunk (memory is about ``chunk`` x 2 MB).
    de_stride : int
        Every ``de_stride``-th sample of each texel enters the CIEDE2000
        figures (1: all of them).
    progress : bool
        Show a progress bar over the chunks.

    Returns
    -------
    dict
        The keys of :data:`KEYS` (see the module docstring): floats, and
        ``ssim_min_texel``, ``de_samples``, ``n_texels`` as ints,
        ``colour_model`` as a string.

    Raises
    ------
    ValueError
        Shapes that are not resampled tensors or that differ, or unknown ``hdr``.

    Examples
    --------
    Codebooks with no sharing (:func:`btfcore.codebooks.build_exact`) reproduce a tensor up to float32:

    >>> import numpy as np
    >>> from btfcore.codebooks import build_exact
    >>> rgb = np.random.default_rng(0).random((4, 16, 7, 11, 11, 3), dtype=np.float32)
    >>> e = tensor_errors(rgb.reshape(2, 2, 16, 7, 11, 11, 3), build_exact(rgb, 2, 2, scheme=2), progress=False)
    >>> e["rel_rmse"] < 1e-6, round(e["ssim_min"], 6), e["n_texels"]
    (True, 1.0, 4)
    """
    from tqdm.auto import tqdm

    ref_rows = _texel_rows(reference, "reference")
    ref_data = _array(reference)
    T = int(ref_rows.shape[0])
    read_dec, model, dec_hdr = _decoder(decoded, T)
    if colour_model is not None:
        model = colour_model
    if model is None:
        if hdr is None:
            hdr = getattr(reference, "hdr", None)
            hdr = dec_hdr if hdr is None else hdr
        if hdr is None:
            raise ValueError("tensor_errors: pass hdr= (or a BTF or MLVQ that carries it) to choose the colour model")
        model = colour.default_model(bool(hdr))
    chunk = max(1, int(chunk))
    de_stride = max(1, int(de_stride))
    if exposure is None:
        pick = np.unique(np.linspace(0, T - 1, min(T, EXPOSURE_TEXELS)).round().astype(np.int64))
        exposure = auto_exposure(np.asarray(ref_rows[pick], dtype=np.float64))
        release_pages(ref_data)
    exposure = float(exposure)

    se = sr = 0.0
    max_abs = 0.0
    ssim_sum, ssim_min, ssim_arg = 0.0, np.inf, -1
    de_sum = cde_sum = dde_sum = 0.0
    n_de = 0
    de_hist = np.zeros(len(_HIST_BINS) - 1, np.int64)
    cde_hist = np.zeros_like(de_hist)
    dde_hist = np.zeros_like(de_hist)
    chan_num = np.zeros(3)
    chan_den = np.zeros(3)
    en_sum, en_max = 0.0, 0.0
    peak = np.zeros(2)  # decoded, original luminance of the brightest samples
    dark = np.zeros(2)
    n_peak = max(1, int(round(PEAK_FRACTION * SAMPLES)))
    w709 = np.asarray(LUMA_709)
    for t0 in tqdm(range(0, T, chunk), desc="tensor errors", unit="chunk", disable=not progress, leave=False):
        t1 = min(T, t0 + chunk)
        a = np.asarray(ref_rows[t0:t1], dtype=np.float64)
        release_pages(ref_data)
        b = read_dec(t0, t1)
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise ValueError(f"non-finite values in texels {t0}..{t1 - 1} of the "
                             f"{'reference' if not np.all(np.isfinite(a)) else 'decoded tensor'}")
        d = a - b
        se += float(np.einsum("ijk,ijk->", d, d))
        sr += float(np.einsum("ijk,ijk->", a, a))
        max_abs = max(max_abs, float(np.abs(d).max(initial=0.0)))
        ya, _ = colour.rgb_to_lum_chroma(a, model)
        yb, _ = colour.rgb_to_lum_chroma(b, model)
        la709 = a @ w709
        chan_num += np.einsum("ts,tsc->c", la709, b)
        chan_den += np.einsum("ts,tsc->c", la709, a)
        en = np.abs(energy_error(ya, yb))
        en_sum += float(en.sum())
        en_max = max(en_max, float(en.max(initial=0.0)))
        order = np.argsort(ya, axis=1)
        ys, yd = np.take_along_axis(ya, order, 1), np.take_along_axis(yb, order, 1)
        f64 = np.float64  # sums independent of the chunking
        peak += (yd[:, -n_peak:].sum(dtype=f64), ys[:, -n_peak:].sum(dtype=f64))
        dark += (yd[:, :SAMPLES // 2].sum(dtype=f64), ys[:, :SAMPLES // 2].sum(dtype=f64))
        for i in range(t1 - t0):
            s = float(vector_ssim(ya[i:i + 1], yb[i:i + 1])[0, 0])
            ssim_sum += s
            if s < ssim_min:
                ssim_min, ssim_arg = s, t0 + i
        # The CIEDE2000 subset: sample j of texel t when j = t (mod de_stride).
        j = (np.arange(SAMPLES)[None, :] - np.arange(t0, t1)[:, None]) % de_stride == 0
        aj, bj = a[j], b[j]
        la = _lab(aj, exposure)
        de = delta_e_lab(la, _lab(bj, exposure))
        # The decoded sample at the original's luminance: a pure scale error vanishes.
        w = np.asarray(LUMA_709)
        ya_j, yb_j = aj @ w, bj @ w
        k = np.where(yb_j > 0, ya_j / np.where(yb_j > 0, yb_j, 1.0), 1.0)
        cde = delta_e_lab(la, _lab(bj * k[:, None], exposure))
        dde = delta_e_lab(_lab(aj, exposure - DARK_STOPS), _lab(bj, exposure - DARK_STOPS))
        dde_sum += float(dde.sum())
        dde_hist += np.histogram(np.minimum(dde, 100.0), _HIST_BINS)[0]
        de_sum += float(de.sum())
        cde_sum += float(cde.sum())
        n_de += int(de.size)
        de_hist += np.histogram(np.minimum(de, 100.0), _HIST_BINS)[0]
        cde_hist += np.histogram(np.minimum(cde, 100.0), _HIST_BINS)[0]
    n = T * SAMPLES * 3
    bias = np.where(chan_den > 0, chan_num / np.where(chan_den > 0, chan_den, 1.0) - 1.0, 0.0)
    return {
        "rel_rmse": float(np.sqrt(se / sr)) if sr > 0 else (0.0 if se == 0 else float("inf")),
        "rmse": float(np.sqrt(se / n)) if n else 0.0,
        "max_abs": max_abs,
        "ssim_mean": ssim_sum / T if T else 1.0,
        "ssim_min": float(ssim_min) if T else 1.0,
        "ssim_min_texel": int(ssim_arg),
        "chroma_de_mean": cde_sum / n_de if n_de else 0.0,
        "chroma_de_p95": _percentile(cde_hist, 95.0),
        "de_mean": de_sum / n_de if n_de else 0.0,
        "de_p95": _percentile(de_hist, 95.0),
        "de_mean_dark": dde_sum / n_de if n_de else 0.0,
        "de_p95_dark": _percentile(dde_hist, 95.0),
        "channel_bias": bias.tolist(),
        "channel_bias_max": float(bias[np.argmax(np.abs(bias))]),
        "energy_mean": en_sum / T if T else 0.0,
        "energy_max": en_max,
        "peak_ratio": float(peak[0] / peak[1]) if peak[1] > 0 else 1.0,
        "dark_ratio": float(dark[0] / dark[1]) if dark[1] > 0 else 1.0,
        "exposure": exposure,
        "de_samples": n_de,
        "n_texels": T,
        "colour_model": model,
    }


def format_tensor_errors(e: dict) -> str:
    """The result of :func:`tensor_errors` as the lines ``mlvq info --against`` prints."""
    return "\n".join([
        f"tensor errors ({e['n_texels']} texels, colour model {e['colour_model']}):",
        f"  relative RMS of RGB      {e['rel_rmse']:.4f}  (RMSE {e['rmse']:.4g}, max |d| {e['max_abs']:.4g})",
        f"  luminance vector SSIM    mean {e['ssim_mean']:.4f}, worst {e['ssim_min']:.4f} "
        f"(texel {e['ssim_min_texel']})",
        f"  chroma CIEDE2000         mean {e['chroma_de_mean']:.2f}, 95th pct {e['chroma_de_p95']:.2f}  "
        f"(decoded scaled to the original's luminance)",
        f"  CIEDE2000                mean {e['de_mean']:.2f}, 95th pct {e['de_p95']:.2f}  "
        f"(exposure {e['exposure']:+.1f} stops, {e['de_samples']} samples)",
        *([f"  CIEDE2000, {DARK_STOPS:g} stops down  mean {e['de_mean_dark']:.2f}, 95th pct {e['de_p95_dark']:.2f}"]
          if "de_mean_dark" in e else []),
        *([f"  channel means (lum-weighted)  " + " / ".join(f"{100 * v:+.1f} %" for v in e["channel_bias"]) +
           f"  (R / G / B)",
           f"  energy error             mean {e['energy_mean']:.4f}, worst {e['energy_max']:.4f}",
           f"  brightest {100 * PEAK_FRACTION:g} % / darker half  decoded at {e['peak_ratio']:.3f} / "
           f"{e['dark_ratio']:.3f} of the original"] if "channel_bias" in e else []),
    ])
