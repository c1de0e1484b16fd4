"""Live statistics of one network direction, counted from packet stamps (sans-IO).

Every packet of a link carries a stamp in vehicle samples: sensor packets their
``time_boot_ms``, applied commands the stamp ``t - age`` recovered from the echo. Counting
from stamps, not from MAVLink sequence numbers, makes the numbers honest under reordering
and duplication: the expected packets are the stamps from the first seen to ``tau_max + 1``
before the newest (later ones may still be on their way), the received ones are the
*distinct* stamps among them, so a duplicate never hides a loss and a late packet is a
reordering, not a loss (pymavlink's own counter counts one reordered packet as ~255 lost).
Totals cover the whole run; the certified-set test uses the last ``window_samples``
settled stamps, so a link that recovers tests inside again.

:class:`LinkStats` keeps, per link: the delay of each packet in samples (the delay mode) and
ms, a delay histogram, loss with a Wilson confidence interval, reorder and duplicate counts,
the empirical transition matrix of delay modes of consecutive stamps with its counts, and
:meth:`LinkStats.assess`, the test of whether the link measured on a recent window still lies
in the set the gains were certified for (:class:`LinkDesign`):

- loss: the Wilson lower bound of the window loss must not exceed the designed loss
  ``1 - arrival`` plus ``loss_margin`` (so random excursions do not trip it); packets later
  than ``tau_max`` count as lost here (an estimator that waits ``tau_max`` cannot use them);
- delays: more than ``late_tolerance`` of the window's packets (and at least ``min_late``)
  later than ``tau_max`` take the link out of the set (a few late from scheduling jitter
  at either end do not);
- transitions: each *known* entry of the designed partly unknown matrix is watched by a
  sequential test (:class:`TransitionTest`, two one-sided CUSUMs of the transitions out of
  its row) that says the entry has changed once the evidence for a shift of
  ``transition_shift`` reaches ``transition_evidence``; unknown entries can take any value,
  so they are not tested. (A test of the recent window, asked ten times a second of every
  entry, raised a false alarm on a designed link in 6 of 40 simulated one-minute runs; the
  sequential test raised none in 40 ten-minute runs, at the designed arrival and with no
  losses, and finds a lasting shift of 0.15 to 0.2 in one entry in about 14 s, a large
  change in about 1 s.)

Commands (C/A) are seen only through the echo, i.e. only when the vehicle *uses* them. A
command that arrived but was overtaken by a newer one before its first use looks lost, and
a lost echo hides a use. :class:`CommandUseTracker` turns echoes into the fate of each
stamp (used with its first-use delay, unused, or unobserved when echoes that could have
shown its use were lost), and with ``overtaking=True`` :class:`LinkStats` estimates the loss
and the delay-mode transitions with :class:`OvertakingFilter`, an online filter of the
hidden delay chain that weighs, for each unused stamp, "lost" against "delivered late and
overtaken". The C/A transition test is off (the matrix is an estimate, not a count).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from gcs.model.linkmodel import LinkConfig
from gcs.model.linkset import LinkSet
from gcs.model.markov import PartialTransitionMatrix, entry_bounds, entry_text
from gcs.station.receipts import ReceiptCounts
from gcs.station.snapshot import LinkSnapshot

#: Resolution of the stored tail probabilities (overtaking mode).
TAIL_BINS = 200


def _tail_bin(q: float) -> int:
    """Bin of a tail probability: 0 only for q == 0 (a certain loss)."""
    if q <= 0.0:
        return 0
    return max(1, min(TAIL_BINS, round(q * TAIL_BINS)))


def wilson_interval(successes: int, n: int, z: float) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion.

    Parameters
    ----------
    successes
        Number of successes, ``0 <= successes <= n``.
    n
        Number of trials; ``n == 0`` gives the uninformative interval ``(0, 1)``.
    z
        Standard-normal quantile of the two-sided confidence (1.96 for 95 %).

    Returns
    -------
    (lo, hi)
        Interval bounds in ``[0, 1]`` with ``lo <= successes / n <= hi``.
    """
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denom
    # Clamp so rounding never puts the point estimate outside its own interval.
    return (max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half)))


@dataclass(frozen=True)
class LinkDesign:
    """What the gains were certified for on one link: delays up to ``tau_max`` with
    delay-mode transitions in ``modes`` (every entry unknown: any chain), and every arrival
    from ``arrival`` up to 1 (:class:`gcs.model.linkset.LinkSet`)."""

    name: str
    tau_max: int
    arrival: float
    modes: PartialTransitionMatrix
    dt_s: float
    loss_margin: float = 0.05

    @classmethod
    def from_config(cls, config: LinkConfig, loss_margin: float) -> LinkDesign:
        """The scenario's own link as the yardstick: its base settings (timeline changes
        are what the link does, not what was designed)."""
        return cls(
            name=config.name,
            tau_max=config.settings.tau_max,
            arrival=config.settings.arrival,
            modes=config.settings.delay_modes,
            dt_s=config.dt_s,
            loss_margin=loss_margin,
        )

    @classmethod
    def certified(cls, name: str, links: LinkSet, dt_s: float, loss_margin: float) -> LinkDesign:
        """A certified link set as the yardstick of one link."""
        return cls(name, links.tau_max, links.arrival_min, links.chains, dt_s, loss_margin)


@dataclass(frozen=True)
class LinkStatsConfig:
    """Tuning of the estimators and of the certified-set test."""

    window_samples: int = 500  #: stamps in the recent window the test uses
    interval_z: float = 1.96  #: confidence of the displayed loss interval (95 %)
    test_z: float = 3.0  #: confidence of the certified-set test (few false alarms)
    min_window_packets: int = 100  #: below this many expected stamps the test says None
    late_tolerance: float = 0.05  #: fraction of packets allowed beyond tau_max
    #: ... and never fewer than this many (a single packet late from scheduling jitter at
    #: either end must not take the link out of the set).
    min_late: int = 3
    check_transitions: bool = True
    #: The shift of a known transition probability the sequential test is tuned to find
    #: (smaller shifts take longer, larger ones less; see :class:`TransitionTest`).
    transition_shift: float = 0.15
    #: Evidence (log-likelihood ratio, nats) at which an entry counts as changed.
    transition_evidence: float = 13.0
    #: Evidence is capped this much above the threshold, so that a link that comes back to
    #: the design tests inside again within a few seconds.
    transition_evidence_margin: float = 3.0
    #: C/A: an unused stamp may have been delivered and overtaken (see module docstring).
    overtaking: bool = False
    #: Overtaking mode: weight (pseudo-counts per row) of the designed matrix as the prior
    #: of the delay-mode transitions, and of the designed arrival as the prior of arrival.
    prior_transition_weight: float = 20.0
    prior_arrival_weight: float = 2.0


class PacketKind(Enum):
    NEW = "new"  #: first packet with this stamp, newest so far
    REORDERED = "reordered"  #: first packet with this stamp, but a newer one came before
    DUPLICATE = "duplicate"  #: stamp already received
    STALE = "stale"  #: older than the memory window: cannot tell late from duplicate
    RESET = "reset"  #: stamps jumped far back (vehicle restarted): statistics restarted


@dataclass(frozen=True)
class Assessment:
    """Result of the certified-set test: ``inside`` is None when there are too few packets."""

    inside: bool | None
    violations: tuple[str, ...]


class TransitionTest:
    """Sequential test of the known entries of a designed transition matrix (sans-IO).

    Each transition ``i -> k`` observed is a Bernoulli trial for every known entry
    ``p0 = P[i][j]`` of row ``i`` (success when ``k == j``). Per entry two one-sided CUSUMs
    accumulate the log-likelihood ratio of ``p0 + shift`` (and ``p0 - shift``) against
    ``p0``, floored at 0: under the design each drifts down, after a lasting change of about
    ``shift`` or more one climbs at about the Kullback-Leibler divergence per trial (a few
    hundredths of a nat for 0.15). An entry counts as changed while its evidence is at least
    ``threshold``. Unlike a test of a sliding window repeated on every entry at every look,
    the false-alarm rate does not grow with how often it is asked: the evidence of a chance
    run decays again. Capping the evidence at ``threshold + margin`` bounds the time a link
    back to the design takes to test inside.
    """

    def __init__(
        self, modes: PartialTransitionMatrix, shift: float, threshold: float, margin: float
    ) -> None:
        self.threshold = threshold
        self._cap = threshold + margin
        #: per row: [j, log-ratio when the trial hits j, when it misses, evidence]
        self._rows: list[list[list[float]]] = []
        for row in modes.entries:
            sides: list[list[float]] = []
            for j, entry in enumerate(row):
                lo, hi = entry_bounds(entry)
                # an interval's edges are tested outward: above its top, below its bottom
                # (an unknown entry, [0, 1], has nothing to test)
                for p, sign in ((hi, 1.0), (lo, -1.0)):
                    if (sign > 0 and p >= 1.0) or (sign < 0 and p <= 0.0):
                        continue
                    # a designed 0 or 1 would make one observation conclusive: keep it finite
                    p0 = min(max(p, 0.005), 0.995)
                    p1 = p0 + sign * shift
                    if 0.0 < p1 < 1.0:
                        sides.append(
                            [float(j), math.log(p1 / p0), math.log((1.0 - p1) / (1.0 - p0)), 0.0]
                        )
            self._rows.append(sides)

    def observe(self, source: int, target: int) -> None:
        """One transition of the delay mode, ``source -> target``."""
        if not 0 <= source < len(self._rows):
            return
        cap = self._cap
        for side in self._rows[source]:
            step = side[1] if side[0] == target else side[2]
            side[3] = min(cap, max(0.0, side[3] + step))

    def changed(self) -> list[tuple[int, int, float]]:
        """``(row, column, evidence)`` of every entry whose evidence reached the threshold
        (the larger side, once per entry)."""
        out: dict[tuple[int, int], float] = {}
        for i, sides in enumerate(self._rows):
            for side in sides:
                if side[3] >= self.threshold:
                    key = (i, int(side[0]))
                    out[key] = max(out.get(key, 0.0), side[3])
        return [(i, j, e) for (i, j), e in sorted(out.items())]


class OvertakingFilter:
    """Loss and delay modes of commands seen only when used (C/A), as an online HMM filter.

    Hidden per stamp: its delay mode ``d`` (a Markov chain over stamps, transition matrix
    ``P``) and whether it was delivered (Bernoulli ``p``). What the echoes show of a stamp is
    a constraint: *used with delay* ``d0`` (delivered, ``d = d0``), or *unused* with the next
    command first used ``k`` samples after it (lost, or delivered with ``d >= k`` and
    overtaken), or nothing. Together these constraints are exactly the event that the
    observed commands were the ones used (a delivered command is used unless a newer one is
    usable no later), so the filter's likelihood is the model's. ``P`` and ``p`` are learnt
    online from the filter's expected counts, starting from the design as a prior; each
    unused stamp's posterior probability of having been lost is returned.
    """

    def __init__(
        self,
        modes: PartialTransitionMatrix,
        arrival: float,
        transition_weight: float,
        arrival_weight: float,
    ) -> None:
        n = modes.size
        self.n = n
        prior = modes.uniform_completion()
        self.counts = [
            [transition_weight * float(prior[i][j]) + 1e-6 for j in range(n)] for i in range(n)
        ]
        self._prior = [row[:] for row in self.counts]
        self.p = min(1.0 - 1e-3, max(1e-3, arrival))
        self._lost = arrival_weight * (1.0 - arrival)
        self._seen = arrival_weight
        self._alpha = [1.0 / n] * n
        self._matrix = self._normalised()
        self.last_tail = 0.0

    def _normalised(self) -> list[list[float]]:
        return [[c / sum(row) for c in row] for row in self.counts]

    def transition_counts(self) -> list[list[float]]:
        """Expected transition counts learnt from the data (prior removed)."""
        return [
            [max(0.0, c - q) for c, q in zip(row, prow, strict=True)]
            for row, prow in zip(self.counts, self._prior, strict=True)
        ]

    def matrix(self) -> list[list[float]]:
        return [row[:] for row in self._matrix]

    def step(self, kind: str, value: int | None) -> float | None:
        """Advance one stamp.

        ``kind`` is "used" (``value`` = its delay), "unused" (``value`` = k) or "unobserved".
        Returns the posterior probability that the stamp was lost (None when unobserved).
        """
        n, p, m = self.n, self.p, self._matrix
        alpha = self._alpha
        pred = [sum(alpha[i] * m[i][j] for i in range(n)) for j in range(n)]
        if kind == "used":
            e = [p if j == value else 0.0 for j in range(n)]
        elif kind == "unused":
            k = n if value is None else value
            e = [(1.0 - p) + (p if j >= k else 0.0) for j in range(n)]
        else:
            e = [1.0] * n
        z = sum(pr * ej for pr, ej in zip(pred, e, strict=True))
        if kind == "unused":
            k = n if value is None else value
            #: P(delay >= k) predicted for this stamp: how well "overtaken" explains it
            self.last_tail = sum(pred[k:]) if k < n else 0.0
        lost: float | None = None
        if z <= 0.0:  # outside the model (a delay beyond the modes): restart the chain
            self._alpha = [1.0 / n] * n
            if kind == "used":
                lost = 0.0
            elif kind == "unused":
                lost = 1.0
        else:
            if kind == "unused":
                lost = (1.0 - p) / z
            elif kind == "used":
                lost = 0.0
            for i in range(n):
                ai = alpha[i] / z
                if ai:
                    row = self.counts[i]
                    mi = m[i]
                    for j in range(n):
                        row[j] += ai * mi[j] * e[j]
            self._matrix = self._normalised()
            self._alpha = [pr * ej / z for pr, ej in zip(pred, e, strict=True)]
        if lost is not None:
            self._lost += lost
            self._seen += 1.0
            # never exactly 0 or 1: either would lock the estimate
            self.p = min(1.0 - 1e-3, max(1e-3, 1.0 - self._lost / self._seen))
        return lost


class LinkStats:
    """Per-link statistics from ``(stamp, delay)`` of each received packet.

    ``on_packet`` is O(1); ``snapshot`` and ``assess`` scan the recent window (call them
    at a few Hz, not per packet).
    """

    def __init__(self, design: LinkDesign, config: LinkStatsConfig | None = None) -> None:
        self.design = design
        self.config = config or LinkStatsConfig()
        self._certified_text = LinkSet(design.tau_max, design.modes, design.arrival).describe()
        self._n_modes = design.tau_max + 1
        # Stamps kept in memory: the window, the settling horizon and some slack.
        self._keep = self.config.window_samples + 4 * self._n_modes + 64
        self._reset_span = max(1000, 4 * self._keep)
        self._reset()
        self.resets = 0

    def _reset(self) -> None:
        n = self._n_modes
        self._delays: dict[int, int] = {}
        self._unused_k: dict[int, int] = {}  # overtaking mode: unused stamp -> t2 - s
        self._min_stamp: int | None = None
        self._max_stamp: int | None = None
        self.received = 0
        self.duplicates = 0
        self.reordered = 0
        self.stale = 0
        self.last_delay: int | None = None
        self.histogram = [0] * (n + 1)
        self.transition_counts = [[0] * n for _ in range(n)]
        self.unused = 0
        self.unobserved = 0
        self._lost_post: dict[int, float] = {}  # overtaking mode: stamp -> P(lost)
        self._tails: dict[int, float] = {}  # overtaking mode: unused stamp -> P(d >= k)
        self._tail_hist = [0] * (TAIL_BINS + 1)
        #: The receiver's own counts (:mod:`gcs.station.receipts`): when given, they replace the
        #: loss inferred from which packets were used.
        self._receipts_total: ReceiptCounts | None = None
        self._receipts_window: ReceiptCounts | None = None
        self._filter = (
            OvertakingFilter(
                self.design.modes,
                self.design.arrival,
                self.config.prior_transition_weight,
                self.config.prior_arrival_weight,
            )
            if self.config.overtaking
            else None
        )
        cfg = self.config
        self._transition_test = (
            TransitionTest(
                self.design.modes,
                cfg.transition_shift,
                cfg.transition_evidence,
                cfg.transition_evidence_margin,
            )
            if cfg.check_transitions
            else None
        )

    # ------------------------------------------------------------------ input

    def on_packet(self, stamp: int, delay_samples: int) -> PacketKind:
        """Count one received packet with its stamp and its delay in samples."""
        if self._max_stamp is not None and stamp < self._max_stamp - self._reset_span:
            self._reset()
            self.resets += 1
            kind_on_reset = PacketKind.RESET
        else:
            kind_on_reset = None
        if stamp in self._delays:
            self.duplicates += 1
            return PacketKind.DUPLICATE
        if self._max_stamp is not None and stamp < self._max_stamp - self._keep:
            self.stale += 1
            return PacketKind.STALE
        kind = PacketKind.NEW
        if self._max_stamp is None:
            self._min_stamp = self._max_stamp = stamp
        elif stamp > self._max_stamp:
            self._max_stamp = stamp
        else:
            kind = PacketKind.REORDERED
            self.reordered += 1
            self._unused_k.pop(stamp, None)
            if self._min_stamp is not None and stamp < self._min_stamp:
                self._min_stamp = stamp
        self._delays[stamp] = delay_samples
        self.received += 1
        self.last_delay = delay_samples
        self.histogram[self._bin(delay_samples)] += 1
        if self._filter is not None:
            self._filter.step("used", delay_samples)
            self._lost_post[stamp] = 0.0
        n = self._n_modes
        if 0 <= delay_samples < n:
            test = self._transition_test
            before = self._delays.get(stamp - 1)
            if before is not None and 0 <= before < n:
                self.transition_counts[before][delay_samples] += 1
                if test is not None:
                    test.observe(before, delay_samples)
            after = self._delays.get(stamp + 1)
            if after is not None and 0 <= after < n:
                self.transition_counts[delay_samples][after] += 1
                if test is not None:
                    test.observe(delay_samples, after)
        if len(self._delays) > 2 * self._keep:
            self._prune()
        return kind_on_reset or kind

    def on_unused(self, stamp: int, k: int) -> None:
        """Overtaking mode: command ``stamp`` was never used although every echo that could
        show its use arrived; the next command was first used ``k`` samples after ``stamp``."""
        if stamp in self._delays or stamp in self._unused_k:
            return
        self._extend(stamp)
        self._unused_k[stamp] = k
        self.unused += 1
        lost = 1.0 if self._filter is None else self._filter.step("unused", k)
        lost = 1.0 if lost is None else lost
        self._lost_post[stamp] = lost
        tail = 0.0 if self._filter is None else self._filter.last_tail
        self._tails[stamp] = tail
        self._tail_hist[_tail_bin(tail)] += 1

    def on_unobserved(self, stamp: int) -> None:
        """Overtaking mode: whether ``stamp`` was used cannot be told (echoes were lost);
        it counts neither as received nor as lost."""
        self._extend(stamp)
        self.unobserved += 1
        if self._filter is not None:
            self._filter.step("unobserved", None)

    def use_receipts(self, total: ReceiptCounts | None, window: ReceiptCounts | None) -> None:
        """The receiver's counts of what it got, overall and on the recent window; they
        replace the inferred loss (overtaking mode) wherever they cover enough packets."""
        self._receipts_total = total if total is not None and total.sent > 0 else None
        self._receipts_window = window if window is not None and window.sent > 0 else None

    def _extend(self, stamp: int) -> None:
        if self._max_stamp is None or self._min_stamp is None:
            self._min_stamp = self._max_stamp = stamp
        else:
            self._max_stamp = max(self._max_stamp, stamp)
            self._min_stamp = min(self._min_stamp, stamp)

    def _bin(self, delay: int) -> int:
        return min(max(delay, 0), self._n_modes)

    def _prune(self) -> None:
        assert self._max_stamp is not None
        floor = self._max_stamp - self._keep
        self._delays = {s: d for s, d in self._delays.items() if s >= floor}
        self._unused_k = {s: k for s, k in self._unused_k.items() if s >= floor}
        self._lost_post = {s: v for s, v in self._lost_post.items() if s >= floor}
        self._tails = {s: v for s, v in self._tails.items() if s >= floor}

    # ------------------------------------------------------------------ counts

    @property
    def expected(self) -> int:
        """Settled stamps from the oldest seen to ``tau_max + 1`` before the newest (later
        ones may still be on their way); in overtaking mode the observed stamps (used or
        unused)."""
        if self._min_stamp is None or self._max_stamp is None:
            return 0
        if self.config.overtaking:
            return self.received + self.unused
        return max(0, self._max_stamp - self._n_modes - self._min_stamp + 1)

    @property
    def received_settled(self) -> int:
        """Distinct stamps received among the settled ones (see :attr:`expected`)."""
        if self._max_stamp is None or self.config.overtaking:
            return self.received
        top = self._max_stamp - self._n_modes
        recent = sum(1 for s in range(top + 1, self._max_stamp + 1) if s in self._delays)
        return self.received - recent

    @property
    def lost(self) -> int:
        """Settled stamps never received (stale arrivals count as lost: too late to use).
        Never negative; unchanged by duplicates and by the order packets arrive in."""
        return max(0, self.expected - self.received_settled)

    @property
    def newest_stamp(self) -> int | None:
        return self._max_stamp

    def loss_rate(self) -> float | None:
        """Estimated loss probability over everything counted (None before the first stamp).

        Overtaking mode: the mean posterior probability that an observed stamp was lost.
        """
        if self._receipts_total is not None:
            return self._receipts_total.loss_rate
        if self.expected == 0:
            return None
        if self.config.overtaking:
            return self._mle_loss(self.received, self._tail_hist)
        return self.lost / self.expected

    def _mle_loss(self, used: int, tail_hist: list[int]) -> float:
        """Maximum-likelihood loss given the unused stamps' predicted tails.

        ``L(p) = p^used * prod_s ((1 - p) + p q_s)`` (``q_s`` = P(delay >= k_s) as the filter
        predicted it) is log-concave in ``p``; EM steps climb to its maximum. Re-solving with
        all the evidence corrects the online filter's early guesses (made with the prior).
        """
        bins = [(i, c) for i, c in enumerate(tail_hist) if c]
        unused = sum(c for _, c in bins)
        n = used + unused
        if n == 0:
            return 0.0
        p = 1.0 - unused / n if self._filter is None else self._filter.p
        for _ in range(40):
            lost = 0.0
            for i, c in bins:
                q = i / TAIL_BINS
                lost += c * ((1.0 - p) / ((1.0 - p) + p * q) if q > 0 else 1.0)
            p_new = min(1.0 - 1e-6, max(1e-6, 1.0 - lost / n))
            if abs(p_new - p) < 1e-7:
                p = p_new
                break
            p = p_new
        return 1.0 - p

    def loss_interval(self) -> tuple[float, float] | None:
        rate = self.loss_rate()
        if rate is None:
            return None
        n = self.expected if self._receipts_total is None else self._receipts_total.sent
        return wilson_interval(round(rate * n), n, self.config.interval_z)

    def estimated_transition_counts(self) -> list[list[float]]:
        """Transition counts of the delay modes: observed pairs, or (overtaking mode) the
        expected counts the filter learnt, downward transitions included."""
        if self._filter is not None:
            return self._filter.transition_counts()
        return [[float(c) for c in row] for row in self.transition_counts]

    # ------------------------------------------------------------------ window

    def _window(self) -> tuple[int, int] | None:
        """``[lo, hi]`` stamps of the settled recent window (packets there had time to come)."""
        if self._max_stamp is None or self._min_stamp is None:
            return None
        hi = self._max_stamp - self._n_modes
        lo = max(self._min_stamp, hi - self.config.window_samples + 1)
        if hi < lo:
            return None
        return lo, hi

    def window_counts(self) -> tuple[int, int, int, list[list[int]], float | None]:
        """``(expected, received, late, transition counts, loss estimate)`` on the window."""
        n = self._n_modes
        counts = [[0] * n for _ in range(n)]
        span = self._window()
        if span is None:
            return 0, 0, 0, counts, None
        lo, hi = span
        # Runs on both links every 10th sample over 500 stamps: what does not change from
        # one stamp to the next is looked up once, and tails are binned only where the
        # loss is inferred from them (no receipts).
        overtaking = self.config.overtaking
        bin_tails = overtaking and self._receipts_window is None
        tau_max = self.design.tau_max
        delay_of, tail_of = self._delays.get, self._tails.get
        received = late = tails = 0
        tail_hist = [0] * (TAIL_BINS + 1)
        prev: int | None = None
        for s in range(lo, hi + 1):
            d = delay_of(s)
            if d is None:
                if overtaking:
                    tail = tail_of(s)
                    if tail is not None:
                        tails += 1
                        if bin_tails:
                            tail_hist[_tail_bin(tail)] += 1
                prev = None
                continue
            received += 1
            if d > tau_max:
                late += 1
            if prev is not None and 0 <= prev < n and 0 <= d < n:
                counts[prev][d] += 1
            prev = d
        expected = received + tails if overtaking else hi - lo + 1
        if expected == 0:
            loss: float | None = None
        elif overtaking and self._receipts_window is not None:
            expected = self._receipts_window.sent
            loss = self._receipts_window.loss_rate
        elif self.config.overtaking:
            loss = self._mle_loss(received, tail_hist)
        else:
            # a packet later than tau_max is of no use to an estimator that waits tau_max
            loss = (expected - received + late) / expected
        return expected, received, late, counts, loss

    # ------------------------------------------------------------------ the test

    def assess(self) -> Assessment:
        """Is the link, on the recent window, inside the set the gains were certified for?"""
        expected, received, late, counts, loss = self.window_counts()
        return self._assess(expected, received, late, counts, loss)

    def _assess(
        self, expected: int, received: int, late: int, counts: list[list[int]], loss: float | None
    ) -> Assessment:
        cfg = self.config
        if expected < cfg.min_window_packets or loss is None:
            return Assessment(None, ())
        violations: list[str] = []
        allowed = (1.0 - self.design.arrival) + self.design.loss_margin
        lo, _ = wilson_interval(round(loss * expected), expected, cfg.test_z)
        if lo > allowed:
            violations.append(
                f"loss {loss:.0%} above certified {1 - self.design.arrival:.0%}"
                f" + margin {self.design.loss_margin:.0%}"
            )
        if received and late > cfg.late_tolerance * received and late >= cfg.min_late:
            violations.append(
                f"{late} of {received} packets later than tau_max {self.design.tau_max}"
            )
        if self._transition_test is not None:
            entries = self.design.modes.entries
            for i, j, evidence in self._transition_test.changed():
                n_i = sum(counts[i])
                seen = f"{counts[i][j] / n_i:.2f} ({counts[i][j]}/{n_i})" if n_i else "-"
                violations.append(
                    f"transition {i}->{j}: {seen} vs certified "
                    f"{entry_text(entries[i][j])} (evidence {evidence:.1f})"
                )
        return Assessment(not violations, tuple(violations))

    # ------------------------------------------------------------------ snapshot

    def snapshot(self) -> LinkSnapshot:
        """Everything the screen and the log show for this link (scans the window once)."""
        expected, received, late, counts, window_loss = self.window_counts()
        assessment = self._assess(expected, received, late, counts, window_loss)
        receipts = self._receipts_total
        dt_ms = self.design.dt_s * 1e3
        # C/A: the filter's expected counts (downward transitions are hidden from the echoes)
        total = [[round(c) for c in row] for row in self.estimated_transition_counts()]
        matrix = tuple(tuple((c / sum(row)) if sum(row) else 0.0 for c in row) for row in total)
        return LinkSnapshot(
            name=self.design.name,
            tau_max=self.design.tau_max,
            dt_ms=dt_ms,
            delay_now_samples=self.last_delay,
            delay_now_ms=None if self.last_delay is None else self.last_delay * dt_ms,
            delay_histogram=tuple(self.histogram),
            received=self.received,
            duplicates=self.duplicates,
            reordered=self.reordered,
            expected=self.expected if receipts is None else receipts.sent,
            lost=self.lost if receipts is None else receipts.lost,
            loss_rate=self.loss_rate(),
            loss_ci=self.loss_interval(),
            window_loss_rate=window_loss,
            window_samples=expected,
            transition_counts=tuple(tuple(r) for r in total),
            transition_matrix=matrix,
            designed_arrival=self.design.arrival,
            certified=self._certified_text,
            designed_matrix=self.design.modes.entries,
            loss_margin=self.design.loss_margin,
            inside_certified_set=assessment.inside,
            violations=assessment.violations,
            stale=self.stale,
            unobserved=self.unobserved,
        )


class CommandUseTracker:
    """Turns the echo stream into the fate of each command stamp, for the C/A statistics.

    Echoes travel on the sensor link: they can be late, reordered, duplicated or lost. An
    echo at sample ``t`` with age ``a`` (fresh mode) says command ``t - a`` was in use at
    ``t``; its first use is the smallest such ``t``. Between two commands seen in use,
    ``s_a`` and the next one ``s_b`` (first used at ``f_b``), every stamp ``s`` in between was
    never used. A stamp is *observed* only when the echoes of every sample at which it could
    have been used arrived (otherwise its use may have fallen in a lost echo): ``s`` to
    ``min(s + n_ages, f_b) - 1``, as the actuator uses a packet at ages ``0 .. n_ages - 1``
    only and never once a newer one is in use. Only observed stamps are counted, so lost
    echoes do not look like lost commands; and a long gap (a blackout of the command link,
    whose samples in the safe state echo no history) still has its stamps counted, as each
    needs only its own few samples. Stamps are settled (reported in stamp order) once every
    echo that could still change them must have come.
    """

    #: Stamps of a gap longer than this before the next use are not classified at all.
    MAX_SPAN = 2000

    def __init__(self, ca_tau_max: int, sc_tau_max: int, n_ages: int = 4) -> None:
        """``n_ages``: rows of a command packet (the wire carries 4), i.e. the ages at which
        the actuator can use it."""
        self._settle = ca_tau_max + sc_tau_max + 3
        self._n_ages = n_ages
        self._best: dict[int, int] = {}
        self._seen: set[int] = set()
        self._prev: tuple[int, int] | None = None  # last used stamp and its delay
        self._floor: int | None = None  # stamps below this are classified
        self.echoes = 0

    def on_echo(self, sample: int, age: int | None, fresh: bool) -> None:
        """One echo (duplicates and any order are fine)."""
        self.echoes += 1
        self._seen.add(sample)
        if age is None or not fresh or age < 0:
            return
        stamp = sample - age
        if self._floor is not None and stamp < self._floor:
            return  # already classified
        best = self._best.get(stamp)
        if best is None or age < best:
            self._best[stamp] = age

    def _covered(self, start: int, stop: int) -> bool:
        if stop - start > self.MAX_SPAN:
            return False
        seen = self._seen
        return all(t in seen for t in range(start, stop))

    def settle_into(self, tick_sample: int, stats: LinkStats) -> list[tuple[int, int]]:
        """Classify the settled stamps into ``stats`` (``on_packet`` for observed used ones,
        ``on_unused`` / ``on_unobserved`` for the others); returns the observed used
        ``(stamp, first-use delay)``, in stamp order."""
        limit = tick_sample - self._settle
        ready = sorted(s for s in self._best if s <= limit)
        used: list[tuple[int, int]] = []
        for s_b in ready:
            d_b = self._best.pop(s_b)
            f_b = s_b + d_b
            if self._prev is not None:
                s_a, d_a = self._prev
                if self._covered(s_a, min(s_a + self._n_ages, f_b)):
                    stats.on_packet(s_a, d_a)
                    used.append((s_a, d_a))
                else:
                    stats.on_unobserved(s_a)
                for s in range(max(s_a + 1, s_b - self.MAX_SPAN), s_b):
                    if self._covered(s, min(s + self._n_ages, f_b)):
                        stats.on_unused(s, f_b - s)
                    else:
                        stats.on_unobserved(s)
            self._prev = (s_b, d_b)
            self._floor = s_b + 1
        if self._floor is not None and len(self._seen) > 4 * self.MAX_SPAN:
            low = self._floor - self.MAX_SPAN
            self._seen = {t for t in self._seen if t >= low}
        return used
