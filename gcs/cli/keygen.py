"""``gcs keygen -o KEY``: make a MAVLink 2 signing key for ``--signing-key-file``.

Writes 32 random bytes (from :mod:`secrets`) as 64 hex characters and a newline, to a new
file readable by its owner only (mode 0600). An existing file is never overwritten: to
rotate keys, make a new one under a new name and hand it to both ends (docs/signing.md).
Prints the key's id (a hash of it), which ``gcs run`` and ``sim-vehicle`` print too, so the
two ends can check they hold the same key without showing it.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from gcs.errors import UsageError
from gcs.wire.signing import format_key, key_id, new_key


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="PATH",
        help="key file to create (refused if it exists)",
    )


def write_new_key(path: Path, key: bytes) -> None:
    """Create ``path`` with mode 0600 holding ``key``; a UsageError if it exists."""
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


def run(args: argparse.Namespace) -> int:
    path = Path(args.output)
    key = new_key()
    write_new_key(path, key)
    print(f"gcs keygen: wrote {path} (32-byte key, mode 0600) id={key_id(key)}")
    return 0
