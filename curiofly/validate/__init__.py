"""Checks of the simulator against SPEC and against an independent MuJoCo reference."""
