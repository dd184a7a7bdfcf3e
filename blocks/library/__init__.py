"""The generic block library: sources, arithmetic, discrete and continuous LTI blocks."""

from . import arithmetic, continuous, discrete, sources

__all__ = ["arithmetic", "continuous", "discrete", "sources"]
