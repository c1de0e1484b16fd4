import random

from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.model.scenario import load_scenario
from gcs.station.receipts import CommandReceipts
from tests.harness import Setup, VirtualLoop
from tests.helpers import PROJECT_ROOT
from tests.standin import StandInController

ROOT = PROJECT_ROOT


def simulate(
    n: int, loss: float, tau_max: int, seed: int, every: int = 10
) -> tuple[CommandReceipts, set[int]]:
    """Commands 0..n-1, each lost with ``loss`` or delayed 0..tau_max samples (so they
    overtake each other), some duplicated; the receiver reports every ``every`` samples its
    distinct count among the stamps that can no longer arrive (up to sample - settle)."""
    rng = random.Random(seed)
    settle = tau_max + 1
    receipts = CommandReceipts(window_samples=500, report_every=every, settle_samples=settle)
    arrivals: dict[int, list[int]] = {}
    lost: set[int] = set()
    got: set[int] = set()
    for sample in range(n + settle + every):
        if sample < n:
            receipts.on_sent(sample)
            if rng.random() < loss:
                lost.add(sample)
            else:
                arrivals.setdefault(sample + rng.randint(0, tau_max), []).append(sample)
                if rng.random() < 0.1:  # a duplicate, later
                    arrivals.setdefault(sample + tau_max, []).append(sample)
        got.update(arrivals.pop(sample, ()))
        if sample % every == 0:
            receipts.on_report(sample, sum(1 for t in got if t <= sample - settle))
    return receipts, lost


@settings(derandomize=True, max_examples=60, deadline=None)
@given(
    n=st.integers(200, 3000),
    loss=st.floats(0.0, 0.9),
    tau_max=st.integers(0, 5),
    seed=st.integers(0, 10_000),
)
def test_loss_is_exact_whatever_the_reordering(
    n: int, loss: float, tau_max: int, seed: int
) -> None:
    receipts, lost = simulate(n, loss, tau_max, seed)
    total = receipts.total()
    assert total is not None and total.loss_rate is not None
    settle = tau_max + 1
    span = range(total.first_sample - settle + 1, total.last_sample - settle + 1)
    assert total.sent == len([s for s in span if 0 <= s < n])
    assert total.lost == len([s for s in span if s in lost])
    window = receipts.window()
    assert window is not None and 0 < window.sent <= 500 + 10
    assert window.lost == len(
        [
            s
            for s in range(window.first_sample - settle + 1, window.last_sample - settle + 1)
            if s in lost
        ]
    )


def test_restart_and_stale_reports() -> None:
    r = CommandReceipts(window_samples=100)
    for s in range(100):
        r.on_sent(s)
    r.on_report(10, 8)
    r.on_report(50, 40)
    r.on_report(30, 20)  # arrived late: older than the newest
    assert r.stale_reports == 1
    total = r.total()
    assert total is not None and (total.sent, total.received) == (40, 32)
    r.on_report(60, 3)  # the count began again: the vehicle restarted
    assert r.resets == 1 and r.total() is None


def test_station_ca_loss_from_receipts_matches_the_link() -> None:
    """On a virtual clock with the paper's C/A matrix (one command in five is overtaken),
    the C/A loss the station shows is the link's realised loss to within 0.01."""
    scenario = load_scenario(ROOT / "scenarios" / "device.toml")
    run = VirtualLoop(scenario, StandInController(), Setup(seed=3)).run(30.0)
    snap = run.station.ca.snapshot()
    truth = [m for s, m in sorted(run.ca_fate.items())]
    realised = sum(1 for m in truth if m is None) / len(truth)
    assert snap.loss_rate is not None
    assert abs(snap.loss_rate - realised) < 0.01, (snap.loss_rate, realised)
    assert abs(snap.loss_rate - (1 - scenario.ca.settings.arrival)) < 0.05
    assert snap.expected > 2500
