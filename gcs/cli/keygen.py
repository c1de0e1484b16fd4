"""``gcs keygen -o KEY``: make a MAVLink 2 signing key for ``--signing-key-file``.

Writes 32 random bytes (from :mod:`secrets`) as 64 hex characters and a newline, to a new
file readable by its owner only (mode 0600). An existing file is never overwritten: to
rotate keys, make a new one under a new name and hand it to both ends (docs/signing.md).
Prints the key's id (a hash of it), which ``gcs run`` and ``sim-vehicle`` print too, so the
two ends can check they hold the same key without showing it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from gcs.wire.keyfile import write_new_key
from gcs.wire.signing import key_id, new_key


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="PATH",
        help="key file to create (refused if it exists)",
    )


def run(args: argparse.Namespace) -> int:
    path = Path(args.output)
    key = new_key()
    write_new_key(path, key)
    print(f"gcs keygen: wrote {path} (32-byte key, mode 0600) id={key_id(key)}")
    return 0
