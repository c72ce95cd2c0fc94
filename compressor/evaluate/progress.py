"""One progress bar over a whole evaluation, with the time left.

The plan is every step the run will take (material renders, resampling,
compressions, scene renders, tensor errors, baselines), each with a size in
the unit its cost grows with (texels, or pixels x samples).  Time left is
the sum over the steps not done of size x seconds per unit of its kind:
measured on this run's own steps of that kind once one has finished, and
before that a prior (figures of this 2-core machine) scaled by how far the
kinds measured so far ran from their priors.  Steps served from the cache
count as done at no cost, so a resumed run's estimate covers only what is
left.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

from tqdm.auto import tqdm

#: Prior seconds per unit of each kind of step, so the first estimate is of
#: the right order (one core of a 2-core machine; texels or pixel samples).
PRIOR_S_PER_UNIT = {
    "synth": 0.04,          # per texel: 256 x 256 wool about 44 min
    "resample": 0.002,      # per texel
    "compress": 0.01,       # per texel
    "render": 2e-6,         # per pixel sample
    "mask": 2e-6,           # per pixel (16 rays)
    "tensor": 0.003,        # per texel
    "baselines": 0.02,      # per texel, every method and budget
}


@dataclass
class Step:
    kind: str
    units: float
    done: bool = False


def fmt_seconds(s: float) -> str:
    """``1 h 05 min``, ``4 min 10 s``, ``12 s``."""
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    if s >= 3600:
        return f"{s // 3600} h {s % 3600 // 60:02d} min"
    if s >= 60:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s} s"


class Plan:
    """The steps of a run and a tqdm bar over them (``enabled=False``: bookkeeping only).

    Steps are added up front with :meth:`add` (kind, size, how many) and
    marked with :meth:`finish` (measured seconds, or ``cached=True``) in any
    order; :meth:`left_s` is the estimate shown on the bar.
    """

    def __init__(self, enabled: bool = True, desc: str = "evaluation"):
        self.steps: dict[str, list[Step]] = {}
        self.spent: dict[str, list[float]] = {}  # kind -> [seconds, units] of measured steps
        self.t0 = time.perf_counter()
        self.enabled = enabled
        self.desc = desc
        self.bar = None

    # --- the plan
    def add(self, kind: str, units: float, count: int = 1) -> None:
        self.steps.setdefault(kind, []).extend(Step(kind, float(units)) for _ in range(int(count)))
        if self.bar is not None:
            self.bar.total = self.total
            self.bar.refresh()

    def resize(self, kind: str, count: int, units: float) -> None:
        """Set the size of the next ``count`` open steps of ``kind`` (known once a material is read)."""
        for s in [s for s in self.steps.get(kind, ()) if not s.done][:int(count)]:
            s.units = float(units)
        if self.bar is not None:
            self._show()

    @property
    def total(self) -> int:
        return sum(len(v) for v in self.steps.values())

    @property
    def n_done(self) -> int:
        return sum(s.done for v in self.steps.values() for s in v)

    def start(self):
        if self.enabled and self.bar is None:
            self.bar = tqdm(total=self.total, desc=self.desc, unit="step", position=0, smoothing=0,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} steps "
                                       "[{elapsed} elapsed{postfix}]")
            self._show()
        return self

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    # --- progress
    def finish(self, kind: str, units: float | None = None, seconds: float | None = None,
               cached: bool = False, label: str | None = None) -> None:
        """Mark one step of ``kind`` done (the first open one; added on the fly if the plan had none left)."""
        steps = self.steps.setdefault(kind, [])
        step = next((s for s in steps if not s.done), None)
        if step is None:
            step = Step(kind, float(units or 0.0))
            steps.append(step)
            if self.bar is not None:
                self.bar.total = self.total
        if units is not None:
            step.units = float(units)
        step.done = True
        if not cached and seconds is not None and step.units > 0:
            sp = self.spent.setdefault(kind, [0.0, 0.0])
            sp[0] += float(seconds)
            sp[1] += step.units
        if self.bar is not None:
            self.bar.update(1)
            self._show(label)

    def note(self, label: str) -> None:
        """Say what is running now (shown after the time left)."""
        if self.bar is not None:
            self._show(label)

    def say(self, message: str) -> None:
        """A line to read, not a status: above the bar, or on stderr when there is none (also disabled)."""
        if self.bar is not None:
            tqdm.write(message, file=sys.stderr)
        else:
            print(message, file=sys.stderr, flush=True)

    def rate(self, kind: str) -> float:
        """Seconds per unit of ``kind``: measured, else the prior scaled by the measured kinds' ratio to theirs."""
        sp = self.spent.get(kind)
        if sp and sp[1] > 0:
            return sp[0] / sp[1]
        prior = PRIOR_S_PER_UNIT.get(kind, 0.0)
        ratios = [s / u / PRIOR_S_PER_UNIT[k] for k, (s, u) in self.spent.items()
                  if u > 0 and s > 0 and PRIOR_S_PER_UNIT.get(k)]
        if ratios:
            prior *= math.exp(sum(map(math.log, ratios)) / len(ratios))
        return prior

    def left_s(self) -> float:
        """Estimated seconds for the steps not done."""
        return sum(s.units * self.rate(k) for k, v in self.steps.items() for s in v if not s.done)

    def _show(self, label: str | None = None) -> None:
        text = f"about {fmt_seconds(self.left_s())} left"
        if label:
            text += f"; {label}"
        self.bar.postfix = text
        self.bar.refresh()


class Timer:
    """``with Timer() as t: ...; t.s`` (seconds)."""

    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.s = time.perf_counter() - self.t0
        return False
