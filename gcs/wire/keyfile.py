"""A new signing key file: created, never overwritten, readable by its owner only."""

from __future__ import annotations

import os
from pathlib import Path

from gcs.errors import UsageError
from gcs.wire.signing import format_key


def write_new_key(path: Path, key: bytes) -> None:
    """Create ``path`` with mode 0600 holding ``key`` (:func:`gcs.wire.signing.format_key`);
    a UsageError when it exists or cannot be created."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise UsageError(
            f"{path}: already exists; not overwritten (choose a new name to rotate keys)"
        ) from None
    except OSError as exc:
        raise UsageError(f"{path}: cannot create ({exc.strerror or exc})") from None
    try:
        os.fchmod(fd, 0o600)  # whatever the umask
        os.write(fd, format_key(key).encode("ascii"))
        os.fsync(fd)
    finally:
        os.close(fd)
