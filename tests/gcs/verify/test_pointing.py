"""Pointing per step, on traces whose answers are known."""

from __future__ import annotations

import numpy as np

from gcs.model.scenario import Reference, Sine, Step
from gcs.verify.pointing import pointing_summary, step_pointing, step_windows, worst_step

DT = 0.01


def test_windows_end_at_the_next_change_and_skip_short_holds() -> None:
    ref = Reference(
        steps=(Step(1.0, 0.1), Step(6.0, -0.05), Step(6.5, 0.0)),
        sine=Sine(0.05, 0.2, 12.0),
    )
    windows = step_windows(ref, 20.0)
    assert [(w.at_s, w.end_s, w.size_rad) for w in windows] == [
        (1.0, 6.0, 0.1),
        (6.5, 12.0, 0.05),
    ]  # the 6.0 s step is held 0.5 s: too short for the 1 s window


def test_error_overshoot_and_settling_of_a_known_trace() -> None:
    ref = Reference(steps=(Step(1.0, 0.1),))
    windows = step_windows(ref, 4.0)
    t = np.arange(400) * DT
    # rises to 0.112 (12 % over) by 1.5 s, back within 5 % at 2.0 s, settles 3 % short
    angle = np.where(t < 1.0, 0.0, np.where(t < 1.5, 0.112, np.where(t < 2.0, 0.106, 0.097)))
    (p,) = step_pointing(angle, DT, windows)
    assert abs(p.error_share - 0.03) < 1e-9
    assert abs(p.overshoot_share - 0.12) < 1e-9
    assert p.settling_s is not None and abs(p.settling_s - 1.0) < 1e-9
    (never,) = step_pointing(np.zeros(400), DT, windows)
    assert never.settling_s is None and abs(never.error_share - 1.0) < 1e-12


def test_summary_over_runs() -> None:
    ref = Reference(steps=(Step(1.0, 0.1),))
    windows = step_windows(ref, 4.0)
    runs = [step_pointing(np.full(400, v), DT, windows) for v in (0.099, 0.101, 0.090)]
    (s,) = pointing_summary(windows, runs)
    assert s["runs"] == 3
    assert abs(s["error_share"]["worst"] - 0.1) < 1e-9
    assert abs(s["error_share"]["mean"] - 0.04) < 1e-9
    assert abs(s["error_share_signed_mean"] - 0.0333333333) < 1e-6
    assert worst_step([s]) == s["error_share"]["mean"]
