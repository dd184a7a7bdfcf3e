"""Deprecated: moved to plants.modes_blocks."""

from blocks.deprecation import moved

__getattr__ = moved(__name__, "plants.modes_blocks")
