"""FastAPI service: ensemble averages, live model fits and overload predictions."""

__version__ = "0.1.0"
