"""qftsynth: automatic synthesis and certification of QFT controllers."""

__version__ = "0.1.0"
