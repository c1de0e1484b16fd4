"""Errors that command-line tools report as one line with exit status 2."""

from __future__ import annotations

from typing import Any


class UsageError(Exception):
    """Bad input from the user (file, field, value); the message is the line to print."""


def short_repr(value: Any) -> str:
    """``repr`` of a bad value, cut to fit in a one-line message."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
