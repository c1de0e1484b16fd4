"""The I/O shells: UDP endpoints and the asyncio runtime that drives the station cores in
real time."""
