"""Diagrams as TOML spec files: read, override with dotted keys, build, write back.

    connect = ["src.y -> sum.u1", "plant.y -> sum.u2"]

    [sim]
    Ts = 1e-4          # base sample time [s]
    t_end = 0.34       # run length [s]
    log = ["plant.y"]  # optional: signals to record (default: every output)

    [blocks.src]
    type = "step"
    final = 1.0

    [subsystems.loop]              # a diagram usable as a block type "loop"
    connect = ["..."]
    inputs = { r = "sum.u1" }      # exported input -> internal input(s)
    outputs = { y = "plant.y" }    # exported output -> internal output
    [subsystems.loop.blocks.sum]
    type = "sum"

Values are data: nothing is evaluated; functions are named 'module:function' and imported.
"""

from __future__ import annotations

import copy
import os
import re
import stat
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from .diagram import Diagram
from .errors import BuildError, LtvffError
from .files import write_text_atomic
from .sampling import seconds
from .spec_writer import diagram_data
from .system import System

SIM_KEYS = ("Ts", "t_end", "log", "name")
PLAIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")  # one path component, never '..'
MAX_SPEC_BYTES = 16 * 2**20  # spec files are text a person writes: far smaller
INT64 = (-(2**63), 2**63 - 1)  # TOML's integers
DIAGRAM_KEYS = ("blocks", "connect", "subsystems")
SUBSYSTEM_KEYS = ("blocks", "connect", "inputs", "outputs")


@dataclass
class Spec:
    """A parsed spec: the raw data (after overrides), where it came from, and the overrides
    applied to it as (dotted key, value) pairs, kept so that tables replaced later (a study's
    variants) can have them applied again."""

    data: dict[str, Any]
    source: str = "<spec>"
    extra_sections: tuple[str, ...] = field(default=())
    overrides: tuple[tuple[str, Any], ...] = field(default=())

    @property
    def name(self) -> str:
        """The scenario name, which names output folders (out/<name>): sim.name, refused
        unless a plain name, or else the file's stem made plain."""
        given = self._given_name()
        if given is None:
            return plain_name(Path(self.source).stem)
        if not (isinstance(given, str) and PLAIN_NAME.fullmatch(given)):
            raise BuildError(
                "must be a plain name (it names the output folder): up to 100 letters, digits, "
                f"'.', '_' or '-', starting with a letter or digit; got {given!r}",
                "sim.name",
            )
        return given

    def _given_name(self) -> Any:
        """sim.name as written, None when there is none (or no [sim] table)."""
        sim = self.data.get("sim")
        return sim.get("name") if isinstance(sim, dict) else None

    def _diagram_name(self) -> str:
        """The diagram's own name: sim.name as written (any text: only a name that makes a
        path must be plain), else the file's stem."""
        given = self._given_name()
        return given if isinstance(given, str) and given else Path(self.source).stem

    def sim(self) -> dict[str, Any]:
        """The [sim] table, checked: Ts and t_end positive numbers, log a list of names."""
        sim = self.data.get("sim")
        if not isinstance(sim, dict):
            raise BuildError("a spec needs a [sim] table with Ts (and usually t_end)", "sim")
        for key in sim:
            if key not in SIM_KEYS:
                raise BuildError(f"unknown key; valid: {', '.join(SIM_KEYS)}", f"sim.{key}")
        if "Ts" not in sim:
            raise BuildError("missing: the base sample time in seconds", "sim.Ts")
        for key in ("Ts", "t_end"):
            if key in sim:
                seconds(sim[key], f"sim.{key}")
        log = sim.get("log")
        if log is not None and not (isinstance(log, list) and all(isinstance(s, str) for s in log)):
            raise BuildError(f"must be a list of 'block.port' names, got {log!r}", "sim.log")
        return sim

    def diagram(self) -> Diagram:
        """The diagram the spec describes (unbuilt)."""
        for key in self.data:
            if key not in ("sim", *DIAGRAM_KEYS, *self.extra_sections):
                valid = ", ".join(("sim", *DIAGRAM_KEYS, *self.extra_sections))
                raise BuildError(f"unknown top-level key; valid: {valid}", key)
        subsystems = _table(self.data, "subsystems", "subsystems")
        return _diagram(self._diagram_name(), self.data, subsystems, "", ())

    def build(self, mode: str = "compiled") -> System:
        """Validate, schedule and compile the spec's diagram."""
        sim = self.sim()
        diagram = self.diagram()
        try:
            return System(
                diagram,
                sim["Ts"],
                mode=mode,
                log=sim.get("log"),
                spec=self.data,
                t_end=sim.get("t_end"),
            )
        except LtvffError as exc:
            if exc.key in ("Ts", "log"):
                raise exc.at("sim") from None
            raise type(exc)(exc.message, self.spec_key(exc.key)) from None

    def spec_key(self, path: str | None) -> str | None:
        """The spec key of a dotted block path ('loop.ctrl.gain' -> the subsystem's table
        'subsystems.p_loop.blocks.ctrl.gain'); other keys unchanged."""
        if not path:
            return path
        parts, table, prefix = path.split("."), self.data, ""
        for depth, part in enumerate(parts):
            blocks = table.get("blocks", {}) if isinstance(table, dict) else {}
            entry = blocks.get(part) if isinstance(blocks, dict) else None
            if not isinstance(entry, dict):
                return path if depth == 0 else f"{prefix}blocks.{'.'.join(parts[depth:])}"
            kind = entry.get("type")
            subsystems = self.data.get("subsystems", {})
            if not (isinstance(subsystems, dict) and kind in subsystems):
                return f"{prefix}blocks.{'.'.join(parts[depth:])}"
            table, prefix = subsystems[kind], f"subsystems.{kind}."
        return path

    def with_overrides(self, assignments: Iterable[str]) -> Spec:
        """A copy with 'dotted.key=value' assignments applied (values parsed as TOML), which
        remembers them after this spec's own overrides."""
        parsed = tuple(parse_assignment(assignment) for assignment in assignments)
        data = copy.deepcopy(self.data)
        for key, value in parsed:
            set_dotted(data, key, value)
        return Spec(data, self.source, self.extra_sections, (*self.overrides, *parsed))

    def to_toml(self) -> str:
        """The spec as TOML text."""
        return tomli_w.dumps(self.data)

    def write(self, path: str | os.PathLike[str]) -> Path:
        """Write the spec as TOML, atomically."""
        return write_text_atomic(Path(path), self.to_toml())


def overlay(base: Mapping[str, Any], changes: Mapping[str, Any], key: str) -> dict[str, Any]:
    """`base` with the tables of `changes` replacing its own, section by section: a changed
    [blocks.ff] replaces the whole block (its type may change), a changed sim.t_end that key.
    Lists of wires (connect) are replaced whole. `key` names `changes` in errors."""
    data = copy.deepcopy(dict(base))
    for section, tables in changes.items():
        if isinstance(tables, dict) and isinstance(data.get(section, {}), dict):
            data[section] = {**data.get(section, {}), **copy.deepcopy(tables)}
        elif isinstance(tables, dict) or isinstance(data.get(section), dict):
            raise BuildError(
                f"must be a table like the one it replaces, got {tables!r}", f"{key}.{section}"
            )
        else:
            data[section] = copy.deepcopy(tables)
    return data


def load_spec(
    path: str | os.PathLike[str],
    extra_sections: tuple[str, ...] = (),
    _within: tuple[str, ...] = (),
) -> Spec:
    """Read a TOML spec file; whatever makes it unreadable is a BuildError naming the file.

    `extends = "other.toml"` (relative to this file) takes that spec and overlays this one.
    """
    spec = parse_spec(read_spec_text(Path(path)), str(path), extra_sections)
    parent = spec.data.pop("extends", None)
    if parent is None:
        return spec
    if not isinstance(parent, str):
        raise BuildError(f"must be the path of a spec file, got {parent!r}", "extends")
    parent_path = (Path(path).parent / parent).resolve()
    if str(parent_path) in _within:
        raise BuildError(f"spec files extend each other in a circle: {parent_path}", "extends")
    base = load_spec(parent_path, extra_sections, (*_within, str(Path(path).resolve())))
    return Spec(overlay(base.data, spec.data, "extends"), str(path), extra_sections)


def parse_spec(text: str, source: str = "<spec>", extra_sections: tuple[str, ...] = ()) -> Spec:
    """Parse TOML spec text; what cannot be read is a BuildError naming `source`."""
    try:
        data = read_toml(text, source)
    except tomllib.TOMLDecodeError as exc:
        raise BuildError(f"not valid TOML: {exc}", source) from None
    _check_integers(data, source)
    return Spec(data, source, extra_sections)


def parse_assignment(assignment: str) -> tuple[str, Any]:
    """'a.b=value' as ('a.b', value): value read as a TOML value, else kept as a string; a
    value TOML reads but cannot hold (an integer beyond 64 bits) is a BuildError naming a.b."""
    key, sep, raw = assignment.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise BuildError(f"an override must read KEY=VALUE with a dotted KEY, got {assignment!r}")
    try:
        table = read_toml(f"value = {raw.strip()}", key)
    except tomllib.TOMLDecodeError:
        return key, raw.strip()
    if list(table) != ["value"]:
        raise BuildError(f"must be one TOML value, got {raw.strip()!r}", key)
    _check_integers({key: table["value"]}, key)
    return key, table["value"]


def read_spec_text(path: Path) -> str:
    """The text of a spec file: a regular file of at most MAX_SPEC_BYTES, in UTF-8; else a
    BuildError naming it."""
    try:
        data = _read_regular(path, MAX_SPEC_BYTES + 1)
    except OSError as exc:
        raise BuildError(f"cannot read spec file: {exc.strerror or exc}", str(path)) from None
    if len(data) > MAX_SPEC_BYTES:
        raise BuildError(f"larger than {MAX_SPEC_BYTES // 2**20} MiB: not a spec file", str(path))
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise BuildError(
            f"not UTF-8 text: byte {data[exc.start]:#04x} at offset {exc.start} (line {line})",
            str(path),
        ) from None


def _read_regular(path: Path, limit: int) -> bytes:
    """At most `limit` bytes of a regular file, opened without blocking so that a FIFO or a
    device is refused (a BuildError naming it), not read."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise BuildError("not a regular file: a spec is a TOML text file", str(path))
        with open(fd, "rb", closefd=False) as file:
            return file.read(limit)
    finally:
        os.close(fd)


def read_toml(text: str, key: str) -> dict[str, Any]:
    """tomllib.loads; its syntax errors (TOMLDecodeError) raised as they are, the other
    failures of its reader a BuildError naming `key`."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        raise
    except ValueError:  # int() refuses more digits than sys.get_int_max_str_digits()
        raise BuildError(
            "an integer of thousands of digits: TOML integers are 64-bit", key
        ) from None
    except RecursionError:
        raise BuildError("arrays or tables nested too deeply to read", key) from None


def _check_integers(data: Mapping[str, Any], key: str) -> None:
    """Refuse an integer outside TOML's 64-bit range anywhere in `data`, naming where."""
    stack: list[tuple[str, Any]] = list(data.items())
    while stack:
        path, value = stack.pop()
        if isinstance(value, dict):
            stack += [(f"{path}.{k}", v) for k, v in value.items()]
        elif isinstance(value, list):
            stack += [(f"{path}[{i}]", v) for i, v in enumerate(value)]
        elif isinstance(value, int) and not INT64[0] <= value <= INT64[1]:
            message = f"the integer at {path} is beyond TOML's 64-bit integers (-2^63 to 2^63 - 1)"
            raise BuildError(message, key)


def plain_name(text: str) -> str:
    """`text` made a plain name (see PLAIN_NAME): other characters become '_', leading and
    trailing '._-' dropped, at most 100 characters; 'spec' when nothing is left."""
    plain = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._-")[:100]
    return plain or "spec"


def set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    """Set data[a][b][c] = value for key 'a.b.c'; every table on the way must exist."""
    parts = key.split(".")
    node: Any = data
    for depth, part in enumerate(parts[:-1]):
        if not isinstance(node, dict) or part not in node:
            where = ".".join(parts[:depth]) or "the spec"
            known = ", ".join(node) if isinstance(node, dict) else "none"
            raise BuildError(f"{where} has no {part!r}; there: {known}", key)
        node = node[part]
    if not isinstance(node, dict):
        raise BuildError(f"{'.'.join(parts[:-1])} is a value, not a table", key)
    node[parts[-1]] = value


def _table(data: Mapping[str, Any], name: str, key: str) -> dict[str, Any]:
    table = data.get(name, {})
    if not isinstance(table, dict):
        raise BuildError(f"must be a table, got {table!r}", key)
    return table


def _diagram(
    name: str,
    data: Mapping[str, Any],
    subsystems: Mapping[str, Any],
    prefix: str,
    within: tuple[str, ...],
) -> Diagram:
    diagram = Diagram(name)
    for block_name, table in _table(data, "blocks", f"{prefix}blocks").items():
        key = f"{prefix}blocks.{block_name}"
        if not isinstance(table, dict) or not isinstance(table.get("type"), str):
            raise BuildError('must be a table with type = "<block type>"', key)
        params = {k: v for k, v in table.items() if k != "type"}
        kind = table["type"]
        try:
            if kind in subsystems:
                if params:
                    raise BuildError(
                        f"a subsystem takes no parameters here; set them in "
                        f"[subsystems.{kind}.blocks...]",
                        next(iter(params)),
                    )
                if kind in within:
                    raise BuildError(f"subsystem {kind!r} contains itself", "type")
                diagram.add(block_name, _subsystem(kind, subsystems, (*within, kind)))
            else:
                diagram.add(block_name, kind, **params)
        except LtvffError as exc:
            raise _under(exc, key, block_name) from None
    wires = data.get("connect", [])
    if not isinstance(wires, list):
        raise BuildError('must be a list of "block.port -> block.port" strings', f"{prefix}connect")
    for index, wire in enumerate(wires):
        source, destination = _parse_wire(wire, f"{prefix}connect[{index}]")
        diagram.connect(source, destination)
    return diagram


def _under(exc: LtvffError, key: str, block_name: str) -> LtvffError:
    """Re-key an error raised while adding block `block_name` under spec key `key`."""
    inner = exc.key or ""
    if inner.startswith(f"{block_name}."):
        inner = inner[len(block_name) + 1 :]
    elif inner == block_name:
        inner = ""
    return type(exc)(exc.message, f"{key}.{inner}" if inner else key)


def _subsystem(kind: str, subsystems: Mapping[str, Any], within: tuple[str, ...]) -> Diagram:
    key = f"subsystems.{kind}"
    table = subsystems[kind]
    if not isinstance(table, dict):
        raise BuildError("must be a table", key)
    for name in table:
        if name not in SUBSYSTEM_KEYS:
            raise BuildError(f"unknown key; valid: {', '.join(SUBSYSTEM_KEYS)}", f"{key}.{name}")
    inner = _diagram(kind, table, subsystems, f"{key}.", within)
    for exported, targets in _table(table, "inputs", f"{key}.inputs").items():
        listed = [targets] if isinstance(targets, str) else targets
        if not (isinstance(listed, list) and listed and all(isinstance(t, str) for t in listed)):
            raise BuildError(
                "must be an internal 'block.port' or a list of them", f"{key}.inputs.{exported}"
            )
        inner.export_input(exported, *listed)
    for exported, target in _table(table, "outputs", f"{key}.outputs").items():
        if not isinstance(target, str):
            raise BuildError("must be an internal 'block.port'", f"{key}.outputs.{exported}")
        inner.export_output(exported, target)
    return inner


def _parse_wire(wire: Any, key: str) -> tuple[str, str]:
    if not isinstance(wire, str) or wire.count("->") != 1:
        raise BuildError(f'must read "block.port -> block.port", got {wire!r}', key)
    source, destination = (part.strip() for part in wire.split("->"))
    for part in (source, destination):
        if part.count(".") < 1 or " " in part or part.startswith(".") or part.endswith("."):
            raise BuildError(f'must read "block.port -> block.port", got {wire!r}', key)
    return source, destination


def diagram_to_spec(
    diagram: Diagram, Ts: float, t_end: float | None = None, log: list[str] | None = None
) -> Spec:
    """The spec that reads back into this diagram (subsystems become [subsystems.NAME])."""
    return Spec(diagram_data(diagram, Ts, t_end, log), diagram.name)
