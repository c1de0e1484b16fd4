"""Ground station for remote fault-tolerant gimbal control over MAVLink."""

__version__ = "0.1.0"
