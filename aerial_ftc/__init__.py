"""aerial_ftc: observer-based adaptive fault-tolerant flight control of an aerial robot."""

__version__ = "0.1.0"
