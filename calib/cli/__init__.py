"""The ``calib`` command line (entry point ``calib.cli:main``)."""

from .app import main

__all__ = ["main"]
