"""Deprecated: moved to blocks.loggers."""

from blocks.deprecation import moved

__getattr__ = moved(__name__, "blocks.loggers")
