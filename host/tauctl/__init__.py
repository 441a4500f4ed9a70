"""tauctl: delay-aware controllers from the paper to the motor driver."""

__all__ = ["__version__"]
__version__ = "0.1.0"
