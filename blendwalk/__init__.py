"""blendwalk: plan humanlike actions for Dynamixel humanoids, dry-run them on a simulated bus, review the logs."""

__version__ = "0.1.0"

__all__ = ["__version__"]
