"""Errors that command-line tools report as one line with exit status 2."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


class UsageError(Exception):
    """Bad input from the user (file, field, value); the message is the line to print."""


def short_repr(value: Any) -> str:
    """``repr`` of a bad value, cut to fit in a one-line message."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def load_json_object(path: str | Path) -> dict[str, Any]:
    """The JSON object in a user's file; a missing or unreadable file, text that is not
    JSON or a value that is not an object is a :class:`UsageError` naming the file."""
    p = str(path)
    try:
        data = json.loads(Path(p).read_text())
    except FileNotFoundError:
        raise UsageError(f"{p}: file: no such file") from None
    except OSError as exc:
        raise UsageError(f"{p}: file: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise UsageError(f"{p}: json: not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise UsageError(f"{p}: json: {exc}") from None
    except RecursionError:
        raise UsageError(f"{p}: json: nested too deeply") from None
    if not isinstance(data, dict):
        raise UsageError(f"{p}: json: expected an object")
    return data
