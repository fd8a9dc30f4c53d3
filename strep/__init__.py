"""strep: a compiler for reusable robot skills acquired from generated videos."""

__version__ = "0.1.0"
