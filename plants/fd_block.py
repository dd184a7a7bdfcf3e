"""Deprecated: moved to plants.fd_blocks."""

from blocks.deprecation import moved

__getattr__ = moved(__name__, "plants.fd_blocks")
