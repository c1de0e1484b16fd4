"""Simulated gimbal vehicle and MAVLink link emulator."""
