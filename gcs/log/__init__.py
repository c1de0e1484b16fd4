"""Run logs: MCAP files with JSON messages and jsonschema schemas, written off the loop.

``record`` (typed records and the schema made from them), ``writer`` (the writer thread),
``reader``, ``check`` and ``recover`` (``gcs log check`` / ``gcs log recover``), ``stats``
(the writer's own ``/log/stats``).
"""
