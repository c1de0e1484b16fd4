"""Suite-wide settings: how many workers ``-n auto`` starts, and one BLAS thread each."""

from __future__ import annotations

import os

import pytest

# Workers share the cores; a BLAS pool per worker would oversubscribe them and slow the
# real-time processes of the end-to-end tests. Children inherit it.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

#: More workers than this crowd the real-time end-to-end tests on a machine whose CPU
#: count is not what it may use (a container's quota), and gain little elsewhere: their
#: files are few and long, so the suite's wall time is theirs.
MAX_WORKERS = 2


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(MAX_WORKERS, usable or 1))
