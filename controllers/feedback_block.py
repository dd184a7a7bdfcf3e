"""Deprecated: moved to controllers.pid_blocks."""

from blocks.deprecation import moved

__getattr__ = moved(__name__, "controllers.pid_blocks")
