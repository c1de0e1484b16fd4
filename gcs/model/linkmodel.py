"""Sans-IO model of one network direction: Markov delay modes, losses, blackouts, timeline.

The delay mode is a Markov chain advanced once per sample period; a packet offered at time
``now_s`` takes the mode of the sample it falls in, so it is delayed by ``mode`` samples
(``mode * dt_s`` seconds). Losses are Bernoulli per packet, or Gilbert-Elliott (a two-state
chain advanced per packet, with a loss probability in each state). Blackouts drop all.
The model never reads a clock: the caller passes ``now_s``.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.model.markov import PartialTransitionMatrix


@dataclass(frozen=True)
class GilbertElliott:
    """Bursty losses: per-packet transitions Good->Bad and Bad->Good, loss in each state."""

    p_good_to_bad: float
    p_bad_to_good: float
    loss_good: float = 0.0
    loss_bad: float = 1.0


@dataclass(frozen=True)
class LinkSettings:
    """What can change along a link's timeline."""

    arrival: float
    delay_modes: PartialTransitionMatrix
    bursts: GilbertElliott | None = None
    duplicate_probability: float = 0.0

    @property
    def tau_max(self) -> int:
        return self.delay_modes.size - 1


@dataclass(frozen=True)
class LinkChange:
    """From ``at_s`` on, the link runs with ``settings``."""

    at_s: float
    settings: LinkSettings


@dataclass(frozen=True)
class Blackout:
    start_s: float
    duration_s: float

    def covers(self, now_s: float) -> bool:
        return self.start_s <= now_s < self.start_s + self.duration_s


@dataclass(frozen=True)
class LinkConfig:
    """One direction of the network (S/C or C/A) as the scenario file gives it."""

    name: str
    dt_s: float
    settings: LinkSettings
    initial_mode: int = 0
    timeline: tuple[LinkChange, ...] = ()
    blackouts: tuple[Blackout, ...] = ()

    def settings_at(self, now_s: float) -> LinkSettings:
        settings = self.settings
        for change in self.timeline:
            if change.at_s <= now_s:
                settings = change.settings
            else:
                break
        return settings


@dataclass(frozen=True)
class Decision:
    """The fate of one packet: dropped, or delivered after ``delay_samples`` samples."""

    sample: int
    mode: int
    dropped: bool
    reason: str  # "delivered", "loss", "burst", "blackout"
    delay_s: float
    duplicate: bool = False

    @property
    def delay_ms(self) -> float:
        return self.delay_s * 1e3


#: Reasons of :class:`Decision`, indexed by the code :meth:`LinkModel.draw` returns.
REASONS = ("delivered", "loss", "burst", "blackout")


def row_cdfs(p: NDArray[np.float64]) -> list[list[float]]:
    """Per row, the cumulative sums ``Generator.choice(n, p=row / row.sum())`` searches.

    Built with the same numpy operations as ``choice`` (normalise, ``cumsum``, divide by the
    last entry), so that ``bisect_right(cdf, rng.random())`` draws the very same index from
    the very same uniform: the random streams stay as they were, only faster.
    """
    out = []
    for row in p:
        q = row / row.sum()
        if not (np.all(np.isfinite(q)) and np.all(q >= 0)):
            raise ValueError(f"transition row {row!r} is not a probability vector")
        cdf = q.cumsum()
        cdf /= cdf[-1]
        out.append([float(v) for v in cdf])
    return out


class LinkModel:
    """Draws each packet's fate from a :class:`LinkConfig`, seeded, on the caller's clock.

    The emulator draws one completion of each partly unknown transition matrix from its
    seed (``completion``); designs must hold for every completion.
    """

    def __init__(self, config: LinkConfig, seed: int) -> None:
        self.config = config
        self._rng = np.random.default_rng(seed)
        self._completions: dict[int, NDArray[np.float64]] = {}
        self._cdfs: dict[int, tuple[NDArray[np.float64], list[list[float]]]] = {}
        self._sample = 0
        self._mode = config.initial_mode
        self._bad = False
        # Hot path (a Monte Carlo run asks ~6000 times): no timeline means fixed settings.
        self._fixed = config.settings if not config.timeline else None
        self._fixed_cdfs: list[list[float]] | None = None

    def completion_for(self, settings: LinkSettings) -> NDArray[np.float64]:
        key = id(settings.delay_modes)
        if key not in self._completions:
            self._completions[key] = settings.delay_modes.draw_completion(self._rng)
        return self._completions[key]

    def _cdf_rows(self, settings: LinkSettings) -> list[list[float]]:
        p = self.completion_for(settings)
        cached = self._cdfs.get(id(settings.delay_modes))
        if cached is None or cached[0] is not p:
            cached = (p, row_cdfs(p))
            self._cdfs[id(settings.delay_modes)] = cached
        return cached[1]

    @property
    def completion(self) -> NDArray[np.float64]:
        """The completion in use for the initial settings."""
        return self.completion_for(self.config.settings)

    def mode_at(self, now_s: float) -> int:
        """Advance the delay-mode chain to the sample that contains ``now_s``."""
        dt_s = self.config.dt_s
        target = max(0, math.floor(now_s / dt_s + 1e-9))
        while self._sample < target:
            self._sample += 1
            if self._fixed is None:
                cdfs = self._cdf_rows(self.config.settings_at(self._sample * dt_s))
            else:
                cdfs = self._fixed_cdfs or self._cdf_rows(self._fixed)
                self._fixed_cdfs = cdfs
            # row of the current mode (clipped to this matrix), one uniform per sample
            self._mode = bisect_right(cdfs[min(self._mode, len(cdfs) - 1)], self._rng.random())
        return self._mode

    def draw(self, now_s: float) -> tuple[int, int, bool]:
        """The fate of a packet offered at ``now_s`` as ``(mode, reason code, duplicate)``:
        what :meth:`decide` returns, without building the record (``REASONS[code]``;
        0 = delivered)."""
        mode = self.mode_at(now_s)
        config = self.config
        settings = self._fixed or config.settings_at(now_s)
        for b in config.blackouts:
            if b.covers(now_s):
                return mode, 3, False
        rng = self._rng
        if settings.bursts is not None:
            ge = settings.bursts
            flip = rng.random()
            if self._bad:
                self._bad = not (flip < ge.p_bad_to_good)
            else:
                self._bad = flip < ge.p_good_to_bad
            loss = ge.loss_bad if self._bad else ge.loss_good
            if rng.random() < loss:
                return mode, 2, False
        if rng.random() >= settings.arrival:
            return mode, 1, False
        duplicate = (
            settings.duplicate_probability > 0 and rng.random() < settings.duplicate_probability
        )
        return mode, 0, duplicate

    def draw_many(
        self, times_s: NDArray[np.float64]
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
        """``[draw(t) for t in times_s]`` as arrays ``(modes, reason codes, duplicates)``,
        the same fates from the same random stream; ``times_s`` in time order.

        A link with fixed settings, no bursts, blackouts or duplicates uses exactly one
        uniform per sample the chain advances and one per packet, so those are drawn as one
        block (``Generator.random(n)`` gives the numbers ``n`` calls would) and only the
        chain is stepped in Python. Any other link draws packet by packet.
        """
        n = len(times_s)
        modes = np.zeros(n, dtype=np.int64)
        codes = np.zeros(n, dtype=np.int64)
        dups = np.zeros(n, dtype=bool)
        settings = self._fixed
        simple = (
            settings is not None
            and settings.bursts is None
            and settings.duplicate_probability == 0
            and not self.config.blackouts
        )
        i = 0
        # until the completion is drawn (at the chain's first step) its draws interleave
        while i < n and (not simple or self._fixed_cdfs is None):
            modes[i], codes[i], dups[i] = self.draw(float(times_s[i]))
            i += 1
        if i == n or settings is None:
            return modes, codes, dups
        dt_s = self.config.dt_s
        targets = np.maximum(0, np.floor(times_s[i:] / dt_s + 1e-9)).astype(np.int64)
        reached = np.maximum.accumulate(np.maximum(targets, self._sample))
        steps = np.diff(reached, prepend=self._sample)
        # per packet: its chain steps' uniforms, then its arrival uniform
        ends = np.cumsum(steps + 1)
        uniforms = self._rng.random(int(ends[-1]))
        arrival_at = ends - 1
        cdfs = self._fixed_cdfs or self._cdf_rows(settings)
        last = len(cdfs) - 1
        is_step = np.ones(uniforms.size, dtype=bool)
        is_step[arrival_at] = False
        mode = self._mode
        chain = [mode]  # the mode after each step of the chain, from before the first
        for u in uniforms[is_step].tolist():
            mode = bisect_right(cdfs[min(mode, last)], u)
            chain.append(mode)
        modes[i:] = np.asarray(chain)[np.cumsum(steps)]
        self._mode = mode
        self._sample = int(reached[-1])
        codes[i:] = np.where(uniforms[arrival_at] >= settings.arrival, 1, 0)
        return modes, codes, dups

    def decide(self, now_s: float) -> Decision:
        """The fate of a packet offered to the link at ``now_s``."""
        mode, code, duplicate = self.draw(now_s)
        return Decision(
            self._sample, mode, code != 0, REASONS[code], mode * self.config.dt_s, duplicate
        )
