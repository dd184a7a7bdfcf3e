"""`ltvff blocks`: the registered block types with their parameters, defaults and ports."""

from __future__ import annotations

import argparse

from blocks import Block, LtvffError, block_types

from .common import EXIT_OK

NAME = "blocks"
HELP = "list block types, parameters and ports"


def add_arguments(sub: argparse.ArgumentParser) -> None:
    """The block types to list (default: every one)."""
    sub.add_argument("names", nargs="*", metavar="TYPE", help="only these types")


def block_summary(cls: type[Block]) -> str:
    """The first paragraph of a block type's docstring on one line: a summary never cut short."""
    paragraph = (cls.__doc__ or "").strip().split("\n\n")[0]
    return " ".join(paragraph.split())


def describe_ports(cls: type[Block]) -> str:
    """The ports of a block type with its default parameters (none: they need parameters)."""
    try:
        block = cls()
    except LtvffError:
        return "    ports: depend on the parameters"
    ins = ", ".join(f"{p}[{w}]" for p, w in block.input_widths().items()) or "none"
    outs = ", ".join(f"{p}[{w}]" for p, w in block.output_widths().items()) or "none"
    return f"    inputs: {ins}; outputs: {outs} (with default parameters)"


def run(args: argparse.Namespace) -> int:
    """List the registered block types with parameters, defaults and ports."""
    types = block_types()
    chosen = args.names or list(types)
    for name in chosen:
        if name not in types:
            raise LtvffError(f"unknown block type {name!r}; known: {', '.join(types)}")
        cls = types[name]
        print(f"{name}: {block_summary(cls)}")
        for param_name, param in cls.declared_params().items():
            print(f"    {param_name}: {param.describe()}")
        print("    rate: integer >= 1 and <= 2^31, default 1: multiple of the base sample time")
        print(describe_ports(cls))
    return EXIT_OK
