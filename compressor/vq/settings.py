"""What shapes the codebooks: :class:`EncoderSettings`, one frozen record from the command line to the walk.

Every field changes the result (the codebooks and the file); nothing that
only changes how the work is run (the scoring backend, processes,
checkpoints, progress) is in it, since those build the same codebooks.  The
record is what ``mlvq compress`` builds from its options, what
:func:`compressor.vq.compress` and the walk read, and, through :meth:`key`,
what ``mlvq evaluate`` files a finished compression under.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from btfcore.errors import ConfigError

from .chroma import DEFAULT_MODE, MODES
from .thresholds import (OVERRIDE_KEYS, DEFAULT_PRESELECT, DEFAULT_QUALITY, TEXEL_BATCH, parse_scheme,
                         thresholds_for)


def _overrides(thresholds) -> tuple:
    """Expert threshold overrides as sorted ``(key, value)`` pairs (hashable, one spelling per setting)."""
    items = dict(thresholds or {}).items()
    return tuple(sorted(((k, float(v)) for k, v in items), key=lambda kv: str(kv[0])))


@dataclass(frozen=True)
class EncoderSettings:
    """The settings of one compression; every field is part of the result's definition.

    Parameters
    ----------
    scheme : int or str
        Level 1..4 of codebook ``M`` (``"1d"`` .. ``"4d"`` accepted), or ``"best"``: all four, the
        smallest C.R.4 kept.
    quality : float
        The one quality knob, in (0, 1] (:func:`compressor.vq.thresholds.thresholds_for`).
    thresholds : dict or tuple of pairs
        Expert overrides of what ``quality`` sets (``{1..4: ssim, "chroma": tol, ...}``); kept as sorted pairs.
    chroma_mode : str
        The chroma error (:data:`compressor.vq.chroma.MODES`).
    preselect : int
        Candidates the search index proposes per node before exact scoring; 0: exhaustive search.
    batch : int
        Texels encoded together (the walk's breadth-first unit).
    bands : int
        Row bands, each with codebooks of its own (1: one codebook set for the whole input).
    refine : int
        Refinement passes after the online pass (:func:`compressor.vq.refine.refine`: Lloyd moves and
        merges in the luminance books, every promise kept); 0: none.  Time for ratio.

    Examples
    --------
    >>> s = EncoderSettings(scheme="4d", thresholds={"chroma": 0.01})
    >>> s.scheme, s.quality, s.overrides()
    (4, 0.9, {'chroma': 0.01})
    >>> s.replace(quality=0.6).quality
    0.6
    >>> EncoderSettings(quality=1.5)
    Traceback (most recent call last):
    ...
    btfcore.errors.ConfigError: --quality must be in (0, 1], got 1.5
    """

    scheme: int | str = 2
    quality: float = DEFAULT_QUALITY
    thresholds: tuple = field(default=())
    chroma_mode: str = DEFAULT_MODE
    preselect: int = DEFAULT_PRESELECT
    batch: int = TEXEL_BATCH
    bands: int = 1
    refine: int = 0

    def __post_init__(self):
        best = str(self.scheme).lower() == "best"
        set_ = object.__setattr__  # a frozen record normalises its fields once, here
        set_(self, "scheme", "best" if best else parse_scheme(self.scheme))
        set_(self, "quality", float(DEFAULT_QUALITY if self.quality is None else self.quality))
        set_(self, "thresholds", _overrides(self.thresholds))
        set_(self, "preselect", int(DEFAULT_PRESELECT if self.preselect is None else self.preselect))
        set_(self, "batch", int(self.batch))
        set_(self, "bands", int(1 if self.bands is None else self.bands))
        set_(self, "refine", int(0 if self.refine is None else self.refine))
        if self.refine < 0:
            raise ConfigError(f"--refine must be >= 0, got {self.refine}")
        if self.chroma_mode not in MODES:
            raise ConfigError(f"--chroma-error {self.chroma_mode!r}: use {', '.join(MODES)}")
        if self.preselect < 0:
            raise ConfigError(f"--preselect must be >= 0, got {self.preselect}")
        if self.batch < 1 or self.bands < 1:
            raise ConfigError(f"batch and --bands must be >= 1, got {self.batch} and {self.bands}")
        if best and self.bands > 1:
            raise ConfigError("--scheme best already runs the four schemes in parallel processes; "
                              "use --jobs/--bands with one scheme")
        for k, _ in self.thresholds:
            if k not in (1, 2, 3, 4) + OVERRIDE_KEYS:
                raise ConfigError(f"--threshold: unknown level {k!r}; use 1, 2, 3, 4, {', '.join(OVERRIDE_KEYS)}")
        thresholds_for(self.quality, self.overrides(), self.chroma_mode)  # every other option error, now

    def overrides(self) -> dict:
        """The expert overrides as the dict :func:`~compressor.vq.thresholds.thresholds_for` takes."""
        return dict(self.thresholds)

    def resolved(self, hdr: bool = False, noise: float = 0.0) -> dict:
        """The thresholds these settings give an input (its dynamic range and its chroma noise)."""
        return thresholds_for(self.quality, self.overrides(), self.chroma_mode, hdr, noise=noise)

    def replace(self, **changes) -> "EncoderSettings":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def key(self) -> dict:
        """Plain JSON of every field and of the thresholds ``quality`` resolves to for an LDR input without
        noise (so a changed default rule changes the key even where the fields do not)."""
        out = dataclasses.asdict(self)
        if not self.refine:  # files made before the knob existed keep their keys
            del out["refine"]
        out["thresholds"] = {str(k): v for k, v in self.thresholds}
        out["resolved_thresholds"] = {str(a): b for a, b in self.resolved().items()}
        return out
