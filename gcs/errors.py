"""Errors that command-line tools report as one line with exit status 2."""

from __future__ import annotations


class UsageError(Exception):
    """Bad input from the user (file, field, value); the message is the line to print."""
