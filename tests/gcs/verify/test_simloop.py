"""The virtual-clock loop and the models it runs, pinned on seeded runs.

The simulation is tuned for speed (:mod:`gcs.verify.simloop`, :mod:`gcs.model.linkmodel`,
:mod:`gcs.model.physics`, :mod:`gcs.model.faults`, :mod:`gcs.model.actuator`); these tests
pin what seeded runs produce, so that any change of the random streams or of the arithmetic
shows. The
plant, faults, links and controller (state feedback on the newest measurement) are written
out here, so the pins do not move when the scenarios or the ground station's controllers
are retuned.
"""

from __future__ import annotations

import hashlib
import math
from bisect import bisect_right
from dataclasses import replace
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from gcs.model.actuator import AgeSelector
from gcs.model.faults import FaultEvent, FaultModel, FaultState, Nonlinearity
from gcs.model.linkmodel import (
    Blackout,
    GilbertElliott,
    LinkChange,
    LinkConfig,
    LinkModel,
    LinkSettings,
    row_cdfs,
)
from gcs.model.markov import PartialTransitionMatrix
from gcs.model.physics import GimbalPhysics
from gcs.model.plant import PlantModel
from gcs.verify.simloop import LoopSetup, run_loop


class FeedbackOnNewest:
    """LQR state feedback on the newest measurement; keeps a digest of the echoes it got."""

    def __init__(
        self, gain: NDArray[np.float64], sensor_rows: tuple[int, ...], n_ages: int = 4
    ) -> None:
        self.gain = gain
        self.rows = list(sensor_rows)
        self.n_ages = n_ages
        self.x = np.zeros(gain.shape[1])
        self.newest = -1
        self.echoes = hashlib.sha256()
        self.echo_u_sum = 0.0

    def on_measurement(self, stamp_sample: int, y: NDArray[np.float64]) -> None:
        if stamp_sample > self.newest:
            self.newest = stamp_sample
            self.x[self.rows] = y

    def on_echo(self, sample: int, age: int | None, u: NDArray[np.float64] | None) -> None:
        self.echoes.update(repr((sample, age, u is None)).encode())
        if u is not None:
            self.echo_u_sum += float(np.sum(u))

    def step(self, sample: int, reference_rad: float) -> Any:
        target = np.zeros_like(self.x)
        target[2] = reference_rad
        u = -self.gain @ (self.x - target)
        rows = np.tile(u, (self.n_ages, 1)) * (1.0 + 0.1 * np.arange(self.n_ages))[:, None]
        return SimpleNamespace(stamp=sample + 1, u_by_age=rows)


# The paper's plant and faults and a network like the scenarios', written out here so that
# the pins do not move when the scenario files are retuned.
A_CONT = ((0.0, 1.0, 0.0, 0.0), (8.96, 0.0, 0.0, 2.43), (0.0, 0.0, 0.0, 1.0), (2.06, 0.0, 2.4, 0.2))
B_CONT = ((0.0, 0.0), (0.15, 0.0), (0.0, 0.0), (0.0, 11.3))
SC_MODES = PartialTransitionMatrix(
    ((0.3, 0.4, None, 0.3), (None, 0.5, 0.3, None), (0.5, 0.1, None, 0.2), (0.4, None, 0.5, None))
)
CA_MODES = PartialTransitionMatrix(
    ((0.3, 0.4, None, 0.3), (None, 0.4, 0.4, None), (0.2, 0.6, None, 0.1), (0.1, None, 0.5, None))
)
SENSORS = {"full": (0, 1, 2, 3), "camera": (2,)}


def _reference(t: float) -> float:
    """Smoothed steps and a sine, as the scenarios' reference."""
    value = 0.0
    previous = 0.0
    for at_s, level in ((1.0, 0.1), (6.0, -0.05), (10.0, 0.0)):
        if at_s <= t:
            value += (level - previous) * -math.expm1(-(t - at_s) / 0.3)
        previous = level
    if t >= 12.0:
        value += 0.05 * math.sin(2 * math.pi * 0.2 * (t - 12.0))
    return value


def _setup(sensors: str) -> LoopSetup:
    plant = PlantModel(A_CONT, B_CONT, SENSORS[sensors], 0.01)
    omega = (0.6,) if sensors == "camera" else (1.0, 1.0, 0.6, 1.0)
    faults = FaultModel(
        FaultState((1.0, 0.7), omega),
        (),
        Nonlinearity("v_cos_v", 0.6),
        Nonlinearity("v_cos_v", 0.7, None if sensors == "camera" else (2,)),
    )
    sc = LinkConfig("sc", 0.01, LinkSettings(0.7, SC_MODES))
    ca = LinkConfig("ca", 0.01, LinkSettings(0.7, CA_MODES))
    return LoopSetup(plant, faults, sc, ca, _reference, np.array([20.0, 2.0]), 4, 20)


def _controller(plant: PlantModel) -> FeedbackOnNewest:
    ad, bd = plant.discrete()
    p = scipy.linalg.solve_discrete_are(ad, bd, np.eye(4), np.diag([1.0, 10.0]))
    k = np.linalg.solve(np.diag([1.0, 10.0]) + bd.T @ p @ bd, bd.T @ p @ ad)
    return FeedbackOnNewest(k, plant.sensor_rows)


ROUGH_MODES = PartialTransitionMatrix(((0.5, None, 0.2), (None, 0.3, None), (0.1, 0.1, None)))


def _rough(setup: LoopSetup) -> LoopSetup:
    """Every path the scenarios do not take: bursts, duplicates, link and fault timelines,
    blackouts, a nonlinearity on one channel only."""
    bursty = LinkSettings(0.9, ROUGH_MODES, GilbertElliott(0.02, 0.3, 0.01, 0.8), 0.05)
    sc = replace(setup.sc, timeline=(LinkChange(7.0, bursty),), blackouts=(Blackout(12.0, 0.15),))
    ca = replace(
        setup.ca,
        settings=replace(setup.ca.settings, duplicate_probability=0.1),
        initial_mode=2,
        blackouts=(Blackout(3.0, 0.05), Blackout(15.0, 0.3)),
    )
    faults = replace(
        setup.faults,
        timeline=(FaultEvent(5.0, FaultState((0.8, 0.6), (0.9, 1.0, 0.7, 1.0))),),
        actuator_nonlinearity=Nonlinearity("v_cos_v", 0.3, (1,)),
    )
    return replace(setup, sc=sc, ca=ca, faults=faults)


def _run(name: str, seed: int) -> tuple[Any, FeedbackOnNewest]:
    setup = _setup(name.removesuffix("+rough"))
    if name.endswith("+rough"):
        setup = _rough(setup)
    ctl = _controller(setup.plant)
    return run_loop(setup, ctl, 20.0, seed, keep_trace=True), ctl


# Pinned from the straightforward implementation (numpy per sample, ``Generator.choice``).
PINNED: dict[tuple[str, int], dict[str, Any]] = {
    ("full", 3): {
        "diverged": False,
        "samples": 2000,
        "safe": 4,
        "rms": 0.048965025341902536,
        "hold": 0.066,
        "max_u": (0.03288135257789604, 0.015559382272707433),
        "max_y": 0.05107832335740679,
        "cam_sum": 17.50155933259554,
        "cam_sq": 1.0659065484779207,
        "echoes": "6b6cfeec80ad63fb",
        "echo_u": -6.826388977362036,
    },
    ("camera", 3): {
        "diverged": True,
        "samples": 293,
        "safe": 4,
        "rms": None,
        "hold": 0.08191126279863481,
        "max_u": (0.5737519267556102, 0.18545321647429983),
        "max_y": 1.4021038558378527,
        "cam_sum": -46.46799771782049,
        "cam_sq": 33.79922165064235,
        "echoes": "b4bcc377e6784f5f",
        "echo_u": -27.0730287561052,
    },
    ("full+rough", 11): {
        "diverged": False,
        "samples": 2000,
        "safe": 16,
        "rms": 0.04800669511063595,
        "hold": 0.0785,
        "max_u": (0.03334719473560458, 0.019348659334159177),
        "max_y": 0.04161978423460358,
        "cam_sum": 12.84908030028126,
        "cam_sq": 0.8994172893768937,
        "echoes": "e487b1f747ca1aa1",
        "echo_u": -7.627127903584333,
    },
}


def _outcome(name: str, seed: int) -> dict[str, Any]:
    res, ctl = _run(name, seed)
    return {
        "diverged": res.diverged,
        "samples": res.samples,
        "safe": res.safe_samples,
        "rms": res.rms_error_rad,
        "hold": res.hold_fraction,
        "max_u": res.max_abs_input,
        "max_y": res.max_abs_output_rad,
        "cam_sum": float(np.sum(res.camera_rad)),
        "cam_sq": float(np.sum(np.square(res.camera_rad))),
        "echoes": ctl.echoes.hexdigest()[:16],
        "echo_u": ctl.echo_u_sum,
    }


#: Floats are pinned loosely: BLAS kernels and numpy's SIMD paths differ by CPU, and a run
#: of 2000 samples on an unstable plant carries their last-digit differences up to about
#: 1e-12 relative (seen between an Intel Xeon and an AMD EPYC). A change of the random
#: streams or of the arithmetic moves these sums by far more than 1e-9.
FLOAT_REL = 1e-9


@pytest.mark.parametrize(("name", "seed"), list(PINNED))
def test_seeded_run_is_pinned(name: str, seed: int) -> None:
    got = _outcome(name, seed)
    want = PINNED[(name, seed)]
    for key, value in want.items():
        if isinstance(value, float):
            assert got[key] == pytest.approx(value, rel=FLOAT_REL, abs=1e-300), key
        elif isinstance(value, tuple):
            assert got[key] == pytest.approx(value, rel=FLOAT_REL), key
        else:  # counts, decisions and the digest of the echoes (integers) exactly
            assert got[key] == value, key


@pytest.mark.parametrize("name", ["full", "full+rough"])
def test_same_seed_same_run_bit_for_bit(name: str) -> None:
    """On one machine a seed gives the same run to the last bit (what pinning to another
    machine's digits cannot test)."""
    first, second = _outcome(name, 5), _outcome(name, 5)
    assert first == second
    assert _outcome(name, 6) != first


def _rough_link() -> LinkConfig:
    base = LinkSettings(
        0.8,
        PartialTransitionMatrix(
            (
                (0.3, 0.4, None, 0.3),
                (None, 0.5, 0.3, None),
                (0.5, 0.1, None, 0.2),
                (0.4, None, 0.5, None),
            )
        ),
        duplicate_probability=0.05,
    )
    bursty = LinkSettings(0.95, ROUGH_MODES, GilbertElliott(0.05, 0.2, 0.02, 0.9))
    return LinkConfig(
        "sc",
        0.01,
        base,
        initial_mode=1,
        timeline=(LinkChange(4.0, bursty), LinkChange(8.0, base)),
        blackouts=(Blackout(2.0, 0.5), Blackout(9.0, 0.01)),
    )


def _decisions(config: LinkConfig, seed: int, times: list[float]) -> list[tuple[Any, ...]]:
    model = LinkModel(config, seed)
    out = []
    for t in times:
        d = model.decide(t)
        out.append((d.sample, d.mode, d.dropped, d.reason, d.delay_s, d.duplicate))
    return out


def _times(n: int, seed: int) -> list[float]:
    """Offer times of two packets per sample, with gaps of several samples now and then."""
    rng = np.random.default_rng(seed)
    gaps = rng.choice([0.0, 0.01, 0.01, 0.01, 0.05], size=n)
    return [float(t) + 0.003 * (i % 2) for i, t in enumerate(np.cumsum(gaps))]


PINNED_LINK = {"decisions": 3000, "digest": "5fdf43d5096f90e4"}


def test_link_decisions_are_pinned() -> None:
    got = _decisions(_rough_link(), 7, _times(3000, 1))
    digest = hashlib.sha256(repr(got).encode()).hexdigest()[:16]
    reasons = {
        r: sum(1 for d in got if d[3] == r) for r in ("delivered", "loss", "burst", "blackout")
    }
    assert reasons == {"delivered": 2377, "loss": 571, "burst": 30, "blackout": 22}
    assert sum(d[5] for d in got) == 104
    assert len(got) == PINNED_LINK["decisions"]
    assert digest == PINNED_LINK["digest"]


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(0.0, 1.0), min_size=1, max_size=6).filter(lambda r: sum(r) > 1e-3),
    st.integers(0, 2**32 - 1),
)
def test_mode_draw_is_generator_choice(row: list[float], seed: int) -> None:
    """The link model draws the next delay mode by bisecting its own cumulative sums; that
    must give what ``Generator.choice(n, p=row / row.sum())`` gives from the same stream."""
    p = np.array([row])
    cdf = row_cdfs(p)[0]
    mine, numpys = np.random.default_rng(seed), np.random.default_rng(seed)
    for _ in range(40):
        assert bisect_right(cdf, mine.random()) == numpys.choice(len(row), p=p[0] / p[0].sum())


def test_apply_and_choose_agree() -> None:
    a, b = AgeSelector(2, 4, 5), AgeSelector(2, 4, 5)
    for k in range(40):
        if k % 7 in (0, 3):
            for sel in (a, b):
                sel.receive(k + 1, np.arange(8.0).reshape(4, 2) + k)
        applied = a.apply(k)
        mode, age, u = b.choose(k)
        assert (applied.mode, applied.age, applied.stamp) == (mode, age, b.newest_stamp)
        assert np.array_equal(applied.u, u)


def test_physics_matches_its_formula() -> None:
    """Saturation, faults on a timeline and one-channel nonlinearities, against the model's
    equations written out with numpy."""
    plant = PlantModel(A_CONT, B_CONT, SENSORS["full"], 0.01)
    faults = FaultModel(
        FaultState((1.0, 0.7), (1.0, 1.0, 0.6, 1.0)),
        (FaultEvent(0.05, FaultState((0.5, 0.9), (0.8, 1.0, 0.5, 1.0))),),
        Nonlinearity("v_cos_v", 0.6),
        Nonlinearity("v_cos_v", 0.7, (2,)),
    )
    limit = np.array([20.0, 2.0])
    phys = GimbalPhysics(plant, faults, limit)
    ad, bd = plant.discrete()
    x = np.zeros(4)
    rng = np.random.default_rng(3)
    for k in range(20):
        u = rng.normal(scale=5.0, size=2)
        state = faults.at(k * 0.01)
        y = x.copy()
        want_y = np.asarray(state.omega) * y + np.where(
            [False, False, True, False], 0.7 * y * np.cos(y), 0.0
        )
        assert np.array_equal(phys.measure(), want_y)
        uc = np.clip(u, -limit, limit)
        x = ad @ x + bd @ (np.asarray(state.theta) * uc + 0.6 * uc * np.cos(uc))
        phys.step(u)
        assert np.array_equal(phys.x, x)
    assert not phys.diverged()
    phys.x = np.array([0.0, math.nan, 0.0, 0.0])
    assert phys.diverged()
    phys.x = np.array([0.0, 0.0, -10.5, 0.0])
    assert phys.diverged()
    assert not phys.diverged(11.0)
