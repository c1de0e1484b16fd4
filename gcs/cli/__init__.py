"""The ``gcs`` command line: each subcommand parses its arguments and calls library code."""
