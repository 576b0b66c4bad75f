"""calib: calibration and design of experiments for LIGGGHTS powder models."""

__version__ = "0.1.0"
