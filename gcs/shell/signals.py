"""SIGINT and SIGTERM as a stop request for a shell's event loop."""

from __future__ import annotations

import asyncio
import contextlib
import signal
from collections.abc import Iterator

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def stop_on_signals(
    loop: asyncio.AbstractEventLoop, stop: asyncio.Event, enabled: bool = True
) -> Iterator[None]:
    """SIGINT and SIGTERM set ``stop`` while inside. Enter it before anything is announced
    (from then on a signal stops cleanly) and leave it after the shell has closed its log (a
    second signal then changes nothing)."""
    if enabled:
        for sig in STOP_SIGNALS:
            loop.add_signal_handler(sig, stop.set)
    try:
        yield
    finally:
        if enabled:
            for sig in STOP_SIGNALS:
                loop.remove_signal_handler(sig)
