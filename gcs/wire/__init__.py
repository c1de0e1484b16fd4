"""The wire: MAVLink 2 messages of the remote loop (building and parsing), the codec with
its counters, and MAVLink 2 signing. Used by both ends (``gcs`` and ``sim_vehicle``)."""
