"""Sketch2Motion pipeline: the method as a library (no HTTP, no SQL, no Celery)."""

__version__ = "0.1.0"
