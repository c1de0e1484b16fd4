"""The jump-system model of the loop is the implemented controller, sample by sample."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.control.remote import RemoteController
from gcs.model.actuator import AgeSelector, ApplyMode
from gcs.model.linkmodel import LinkModel
from gcs.verify.closedloop import ClosedLoop
from tests.helpers import PROJECT_ROOT, lqr_schedule

ROOT = PROJECT_ROOT


@pytest.mark.parametrize(("scenario_file", "lag"), [("device.toml", 3), ("paper.toml", 5)])
def test_model_matches_controller_over_a_random_network(scenario_file: str, lag: int) -> None:
    scenario, schedule = lqr_schedule(str(ROOT / "scenarios" / scenario_file), lag)
    ad, bd = scenario.plant.discrete()
    theta = np.array([0.8, 0.9])
    sensor_gain = 0.85
    c_true = scenario.plant.c.copy()
    c_true[scenario.plant.camera_output_index] *= sensor_gain
    loop = ClosedLoop(schedule, ad, bd @ np.diag(theta), c_true)
    lay = loop.layout
    controller = RemoteController(schedule)
    selector = AgeSelector(2, 4, 10**9)
    ca = LinkModel(scenario.ca, 11)
    rng = np.random.default_rng(5)
    x = np.array([0.02, -0.01, 0.03, 0.0])
    z = np.zeros(lay.dim)
    z[:4] = x
    pending: dict[int, list[tuple[int, np.ndarray]]] = {}
    meas: dict[int, np.ndarray] = {}
    for k in range(300):
        for stamp, rows in pending.pop(k, []):
            selector.receive(stamp, rows)
        applied = selector.apply(k)
        age = applied.age if applied.mode is ApplyMode.FRESH else 4
        meas[k] = c_true @ x
        gamma = int(k >= lag and rng.random() < 0.7)
        if gamma:
            controller.on_measurement(k - lag, meas[k - lag])
        controller.on_echo(k, applied.age if applied.mode is ApplyMode.FRESH else None, applied.u)
        cmd = controller.step(k, 0.0)
        fate = ca.decide(k * 0.01 + 0.003)
        if not fate.dropped:
            pending.setdefault(cmd.stamp + fate.mode, []).append((cmd.stamp, cmd.u_by_age))
        z = loop.matrices[age][gamma] @ z
        x = ad @ x + (bd @ np.diag(theta)) @ applied.u
        assert np.allclose(z[:4], x, atol=1e-10), f"plant differs at sample {k}"
        plan = z[lay.offsets["plans"] : lay.offsets["plans"] + lay.plan_size].reshape(4, 2)
        assert np.allclose(plan, cmd.u_by_age, atol=1e-10), f"packet differs at sample {k}"
