"""A campaign gives the same numbers wherever its pieces run, and says what it has when
stopped."""

from __future__ import annotations

from typing import Any

import pytest

from gcs.errors import UsageError
from gcs.verify.campaign import CampaignStopped, monte_carlo
from gcs.verify.executor import DaskCluster, InProcess, LocalPool, make_executor
from tests.helpers import PROJECT_ROOT, lqr_schedule

DEVICE = str(PROJECT_ROOT / "scenarios" / "device.toml")


def _campaign(executor: Any, chunk_runs: int) -> dict[str, Any]:
    scenario, schedule = lqr_schedule(DEVICE)
    return monte_carlo(schedule, scenario, 6, 21, 2.0, executor=executor, chunk_runs=chunk_runs)


def test_one_process_two_processes_and_a_dask_cluster_agree() -> None:
    pytest.importorskip("distributed")
    alone = _campaign(InProcess(), chunk_runs=6)
    pool = _campaign(LocalPool(2), chunk_runs=2)
    cluster = DaskCluster("local", 2)
    try:
        assert cluster.workers == 2
        dask = _campaign(cluster, chunk_runs=3)
    finally:
        cluster.close()
    assert alone == pool == dask  # every float equal, not just close
    assert {name: row["runs"] for name, row in alone.items()} == {
        "ftc": 6,
        "active": 6,
        "conventional": 6,
        "ideal": 6,
    }


def test_a_stopped_campaign_says_what_it_finished() -> None:
    scenario, schedule = lqr_schedule(DEVICE)
    seen: list[int] = []

    def progress(_what: str, done: int, _total: int) -> None:
        seen.append(done)
        if done >= 4:
            raise KeyboardInterrupt

    with pytest.raises(CampaignStopped) as stop:
        monte_carlo(
            schedule,
            scenario,
            6,
            1,
            1.0,
            progress=progress,
            executor=LocalPool(2),
            chunk_runs=2,
            controllers=("ftc", "ideal"),
        )
    assert (stop.value.done, stop.value.total) == (4, 12)
    partial = stop.value.partial
    assert sum(row["runs"] for row in partial.values()) == 4
    # the rows are the finished runs' own: the same numbers a campaign of those seeds gives
    for name, row in partial.items():
        if row["runs"]:
            assert row["rms"] is not None and row["diverged"] == 0, name


@pytest.mark.parametrize(
    ("cluster", "message"),
    [
        ("http://nowhere", "--cluster: expected tcp://HOST:PORT or local, got 'http://nowhere'"),
        ("tcp://127.0.0.1:1", "--cluster: cannot reach the scheduler at tcp://127.0.0.1:1"),
    ],
)
def test_a_bad_cluster_address_is_one_line(cluster: str, message: str) -> None:
    pytest.importorskip("distributed")
    with pytest.raises(UsageError) as err:
        make_executor(cluster, None)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)
