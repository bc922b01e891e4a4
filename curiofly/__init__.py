"""curiofly: curiosity-driven RL for low-level quadcopter flight control."""

__version__ = "0.1.0"
