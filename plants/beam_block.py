"""Deprecated: moved to plants.beam_blocks (the bank kernel to plants.beam_kernels, TABLE_I to
plants.parameters)."""

from blocks.deprecation import moved_names

__getattr__ = moved_names(
    __name__,
    {
        "bank_arrays": "plants.beam_kernels",
        "bank_update": "plants.beam_kernels",
        "TABLE_I": "plants.parameters",
    },
    rest="plants.beam_blocks",
)
