"""Sans-IO model of one network direction: Markov delay modes, losses, blackouts, timeline.

The delay mode is a Markov chain advanced once per sample period; a packet offered at time
``now_s`` takes the mode of the sample it falls in, so it is delayed by ``mode`` samples
(``mode * dt_s`` seconds). Losses are Bernoulli per packet, or Gilbert-Elliott (a two-state
chain advanced per packet, with a loss probability in each state). Blackouts drop all.
The model never reads a clock: the caller passes ``now_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.markov import PartialTransitionMatrix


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


class LinkModel:
    """Draws each packet's fate from a :class:`LinkConfig`, seeded, on the caller's clock.

    The emulator draws one completion of each partly unknown transition matrix from its
    seed (``completion``); designs must hold for every completion.
    """

    def __init__(self, config: LinkConfig, seed: int) -> None:
        self.config = config
        self._rng = np.random.default_rng(seed)
        self._completions: dict[int, NDArray[np.float64]] = {}
        self._sample = 0
        self._mode = config.initial_mode
        self._bad = False

    def completion_for(self, settings: LinkSettings) -> NDArray[np.float64]:
        key = id(settings.delay_modes)
        if key not in self._completions:
            self._completions[key] = settings.delay_modes.draw_completion(self._rng)
        return self._completions[key]

    @property
    def completion(self) -> NDArray[np.float64]:
        """The completion in use for the initial settings."""
        return self.completion_for(self.config.settings)

    def mode_at(self, now_s: float) -> int:
        """Advance the delay-mode chain to the sample that contains ``now_s``."""
        target = max(0, math.floor(now_s / self.config.dt_s + 1e-9))
        while self._sample < target:
            self._sample += 1
            settings = self.config.settings_at(self._sample * self.config.dt_s)
            p = self.completion_for(settings)
            tau_max = settings.tau_max
            row = p[min(self._mode, tau_max)]
            self._mode = int(self._rng.choice(tau_max + 1, p=row / row.sum()))
        return self._mode

    def decide(self, now_s: float) -> Decision:
        """The fate of a packet offered to the link at ``now_s``."""
        mode = self.mode_at(now_s)
        settings = self.config.settings_at(now_s)
        delay_s = mode * self.config.dt_s
        if any(b.covers(now_s) for b in self.config.blackouts):
            return Decision(self._sample, mode, True, "blackout", delay_s)
        if settings.bursts is not None:
            ge = settings.bursts
            flip = self._rng.random()
            if self._bad:
                self._bad = not (flip < ge.p_bad_to_good)
            else:
                self._bad = flip < ge.p_good_to_bad
            loss = ge.loss_bad if self._bad else ge.loss_good
            if self._rng.random() < loss:
                return Decision(self._sample, mode, True, "burst", delay_s)
        if self._rng.random() >= settings.arrival:
            return Decision(self._sample, mode, True, "loss", delay_s)
        duplicate = (
            settings.duplicate_probability > 0
            and self._rng.random() < settings.duplicate_probability
        )
        return Decision(self._sample, mode, False, "delivered", delay_s, duplicate)
