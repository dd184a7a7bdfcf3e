"""The commands of `ltvff`, one module each: NAME, HELP, add_arguments(subparser), run(args).

A new command is a module here with those four names, listed in COMMANDS (the order of
`ltvff -h`); ltvff.cli assembles them.
"""

from . import blocks, bode, check, compare, learn, run, serve, sweep

COMMANDS = (run, compare, learn, sweep, check, blocks, bode, serve)

__all__ = ["COMMANDS"]
