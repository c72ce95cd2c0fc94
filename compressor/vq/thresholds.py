"""The one quality knob and what it sets: per-level SSIM thresholds and the chroma tolerances.

Thresholds from ``quality`` (measurements in docs/compressor.md, "Quality")::

    t_l = 1 - SSIM_UNIT[model] (1 - quality)           every level l = 1..4 (vector SSIM)
    energy bound = ENERGY_PER_Q (1 - quality)           every level (|1 - sum xy / sum x^2|)
    chroma tolerance = clip(per_q(mode) * (1 - quality), CHROMA_MIN, CHROMA_MAX)
    chroma RMS tolerance = max(RMS_RATIO * chroma tolerance, NOISE_RMS * input chroma noise)   ("bias" only)
    texel-level chroma (C4, 4d) RMS = CHROMA_RMS_RATIO_LEVEL[4] * chroma tolerance

Why one SSIM threshold for every level: the vector SSIM is a mean over
windows of 11 samples, and the windows of a node are its children's, so a
node built from children that each keep ``t`` keeps about ``t`` itself (the
walk checks it and re-encodes the rare node that falls short; only the
nodes of that last, unshared fallback are not scored again).  Stricter thresholds below (shrinking towards the lower levels)
buy texel SSIM far above the promise at a larger size; looser ones below
would break the promise at every level.

The chroma tolerance is in units of the LDR model's ratios (0.01 is about
0.7 CIEDE2000 for a colour shifted by it everywhere, ``bench/chroma_unit.py``)
and means what the chroma error (:mod:`compressor.vq.chroma`) measures: for
the default error ``"bias"`` the largest colour *shift* (luminance-weighted
mean difference) of a node, with the sample-to-sample RMS difference allowed
:data:`~compressor.vq.chroma.RMS_RATIO` times more; for ``"wrms"`` the RMS
difference itself.  Chosen on the renders of the 64 x 64 wool, metal and
fabric (``bench/calibrate.py``, docs/compressor.md "The default quality"):
on wool at q 0.9, ``"wrms"`` at 0.015 gave C.R.4 1:26.0 at mean ΔE00 0.78
and at 0.03 1:43.6 at 1.48, while ``"bias"`` with a shift of 0.0075 and an
RMS of 0.03 gave 1:41.6 at 0.79: the renders see the shift, not differences
at the level of the material's own chroma noise (about 0.013 per sample).
"""
from __future__ import annotations

from btfcore.errors import ConfigError
from .chroma import DEFAULT_MODE, MODES, RMS_RATIO

#: Default user quality: the largest ratio whose close-ups stay faithful (mean ΔE00 <= 1.0, MSSIM >= 0.95,
#: channel means within 2 %) on every calibration material with the energy bound (docs/fidelity.md,
#: ``bench/criterion.py``); at 0.875 the glazed tiles' close-up erred 1.12 and the wool's 1.03.
DEFAULT_QUALITY = 0.9
#: SSIM freedom ``1 - t`` per unit of ``1 - quality``, per colour model (the model tells LDR from HDR).
#: One unit for both: the vector SSIM's constants scale with a node's data range, which an HDR highlight
#: dominates, so the SSIM alone let metal's highlights fade (HDR had a stricter unit, 0.8, for it); the
#: energy bound now bounds that loss directly (metal 32 x 32 at t 0.9: channel means 9.2 % low without
#: it, 0.7 % with it; docs/fidelity.md).
SSIM_UNIT = {"ycbcr-ratio": 1.0, "luv-ratio": 1.0}
#: Chroma tolerance per unit of (1 - quality) for the chroma error "bias" (the default; the shift).
CHROMA_PER_Q = 0.06
#: The same for the other chroma errors ("wrms", "max"; their earlier defaults are in CHANGELOG.md).
CHROMA_PER_Q_OTHER = {"wrms": 0.15, "max": 0.5}
CHROMA_MIN, CHROMA_MAX = 0.002, 0.05
#: Default candidates proposed by the search index per node before exact scoring (0: exhaustive).
#: 32, not 16: at 64 x 64 wool (2d, q 0.875) K 16 gave C.R.4 2.8 % below exhaustive search, K 32 0.5 %
#: above it with errors at or below exhaustive's, for 0.79x the texels/s (docs/compressor.md,
#: "Candidate search").
DEFAULT_PRESELECT = 32
#: Texels encoded together (breadth-first: each level of the batch is scored in one call).
TEXEL_BATCH = 16
#: In mode "bias", the RMS tolerance is at least this many times the input's own chroma noise per sample
#: (:func:`compressor.vq.chroma.input_noise`): two noisy copies of one node differ by sqrt(2) times the
#: noise, and a tolerance below that keeps every node of a noisy input (JPEG-stored, or a fabric) from
#: sharing. Chosen on the JPEG-stored metal, the most sensitive input measured (noise 0.039: RMS 0.06
#: gave mean dE00 0.98, 0.098 gave 1.11); the rendered wool (0.0106) and metal keep 4 x the shift
#: (docs/compressor.md, "Noisy inputs").
NOISE_RMS = 1.5
#: Chroma-only books of whole or near-whole texels (``C3``, ``C4`` of the 3d and 4d schemes): the RMS
#: difference they allow, per unit of the allowed shift, where it differs from :data:`RMS_RATIO`.
#: Why: a lower-level entry is shared inside texels, where sample-to-sample chroma differences average
#: over the directions a pixel integrates; a texel-level chroma entry replaces the colour pattern of whole
#: texels, with no luminance SSIM to tie it to the texel's structure (the joint books ``U`` have one), and
#: its differences show as texel-to-texel colour error. Measured on wool 64 x 64, 4d at q 0.875
#: (docs/compressor.md, "Every scheme").
CHROMA_RMS_RATIO_LEVEL = {4: 2.0}
#: Levels whose chroma-only book ``C_L`` may have an RMS tolerance of its own (``chroma_rms_L``).
CHROMA_RMS_LEVELS = (3, 4)
#: Overrides of the RMS tolerance, chroma mode "bias" only (``chroma_rms_L``: that of ``C_L`` alone).
CHROMA_RMS_KEYS = ("chroma_rms",) + tuple(f"chroma_rms_{lv}" for lv in CHROMA_RMS_LEVELS)
#: Keys of expert overrides besides the levels 1-4.
CHROMA_KEYS = ("chroma",) + CHROMA_RMS_KEYS
#: Energy bound per unit of (1 - quality): the largest energy error ``|1 - sum(xy) / sum(x^2)|`` of a
#: node's luminance (both at mean one) that sharing may cost, at every level
#: (:meth:`compressor.vq.score.NumpyScorer.energy_pairs`).  Why a second luminance bound: the vector
#: SSIM's contrast and luminance terms barely see a flattened highlight (a decoded standard deviation at
#: 85 % of the source's still scores 0.987), while the energy error is the loss of exactly that energy and
#: is blind to noise uncorrelated with the source.  Calibrated on the calibration materials
#: (``bench/criterion.py``).
ENERGY_PER_Q = 0.32
#: Every key of an override besides the levels 1-4.
OVERRIDE_KEYS = CHROMA_KEYS + ("energy",)


def thresholds_for(quality: float, overrides: dict | None = None, chroma_mode: str = DEFAULT_MODE,
                   hdr: bool = False, noise: float = 0.0) -> dict:
    """Per-level SSIM thresholds and the chroma tolerances of a ``quality`` in (0, 1].

    Parameters
    ----------
    quality : float
        Target vector SSIM of a whole texel (level 4).
    overrides : dict, optional
        ``{1..4: ssim, "chroma": tol, "chroma_rms": tol, "chroma_rms_3": tol, "chroma_rms_4": tol,
        "energy": bound}``:
        expert overrides (an overridden ``chroma`` moves the default RMS tolerances with it;
        ``chroma_rms_L`` applies to the chroma-only book ``C_L`` alone).
    chroma_mode : str
        The chroma error (:data:`compressor.vq.chroma.MODES`) the tolerance is for.
    hdr : bool
        HDR input: SSIM thresholds ``1 - SSIM_UNIT["luv-ratio"] (1 - quality)``.
    noise : float
        The input's chroma noise per sample (:func:`compressor.vq.chroma.input_noise`): the default
        ``chroma_rms`` is at least :data:`NOISE_RMS` times it (not ``chroma_rms_4``).

    Returns
    -------
    dict
        Keys ``1, 2, 3, 4``, ``"chroma"``, ``"energy"`` and, for the error ``"bias"``, ``"chroma_rms"`` and the
        ``"chroma_rms_L"`` of :data:`CHROMA_RMS_RATIO_LEVEL` (and of the overrides).

    Examples
    --------
    >>> t = thresholds_for(0.875)
    >>> t[4], t[1], round(t["chroma"], 4), round(t["chroma_rms"], 4), round(t["chroma_rms_4"], 4)
    (0.875, 0.875, 0.0075, 0.03, 0.015)
    >>> round(thresholds_for(0.875, hdr=True)[4], 4), round(thresholds_for(0.875)["energy"], 4)
    (0.875, 0.04)
    >>> round(thresholds_for(0.875, noise=0.04)["chroma_rms"], 4)    # a noisy (JPEG-stored) input
    0.06
    """
    if not (0.0 < quality <= 1.0):
        raise ConfigError(f"--quality must be in (0, 1], got {quality}")
    if chroma_mode not in MODES:
        raise ConfigError(f"--chroma-error {chroma_mode!r}: use {', '.join(MODES)}")
    over = dict(overrides or {})
    for k in over:
        if k not in (1, 2, 3, 4) + OVERRIDE_KEYS:
            raise ConfigError(f"--threshold: unknown level {k!r}; use 1, 2, 3, 4, {', '.join(OVERRIDE_KEYS)}")
    for k in CHROMA_RMS_KEYS:
        if k in over and chroma_mode != "bias":
            raise ConfigError(f"--threshold {k} applies to --chroma-error bias only, not {chroma_mode}")
    from btfcore.colour import default_model

    unit = SSIM_UNIT[default_model(hdr)]
    t = {lv: float(1.0 - unit * (1.0 - quality)) for lv in (1, 2, 3, 4)}
    per_q = CHROMA_PER_Q if chroma_mode == "bias" else CHROMA_PER_Q_OTHER[chroma_mode]
    t["chroma"] = float(min(CHROMA_MAX, max(CHROMA_MIN, per_q * (1.0 - quality))))
    t["energy"] = float(ENERGY_PER_Q * (1.0 - quality))
    for k, v in over.items():
        if not str(k).startswith("chroma_rms"):
            t[k] = float(v)
    if chroma_mode == "bias":
        t["chroma_rms"] = float(over.get("chroma_rms", max(RMS_RATIO * t["chroma"], NOISE_RMS * float(noise))))
        for lv, r in CHROMA_RMS_RATIO_LEVEL.items():
            t[f"chroma_rms_{lv}"] = r * t["chroma"]
        for lv in CHROMA_RMS_LEVELS:
            if f"chroma_rms_{lv}" in over:
                t[f"chroma_rms_{lv}"] = float(over[f"chroma_rms_{lv}"])
    return t


def parse_threshold(spec: str):
    """Parse ``LEVEL=VALUE`` (``--threshold 2=0.99``, ``--threshold chroma=0.01``)."""
    try:
        k, v = spec.split("=", 1)
        k = k.strip().lower()
        key = k if k in OVERRIDE_KEYS else int(k)
        return key, float(v)
    except ValueError:
        raise ConfigError(f"--threshold {spec!r}: expected LEVEL=VALUE with LEVEL 1-4, "
                          f"{', '.join(OVERRIDE_KEYS)}") from None


def parse_scheme(scheme) -> int:
    """``1..4`` from ``1``, ``"2"``, ``"3d"``, ...; ConfigError otherwise."""
    s = str(scheme).lower().rstrip("d")
    if s in ("1", "2", "3", "4"):
        return int(s)
    raise ConfigError(f"--scheme {scheme!r}: expected 1d, 2d, 3d, 4d or best")
