"""Figures drawn before, kept by everything that decides their pixels, so that the same figure is
copied instead of drawn again: a run whose feedforward changed redraws error.png, not bode.png
and the trajectory's figures (most of its drawing time), and a run repeated redraws nothing.

The key of a figure is a SHA-256 of its drawing's name, module and arguments (pickled once, the
bytes the drawing process receives) and of the drawing environment: matplotlib's rcParams, the
versions of Python, NumPy, matplotlib, FreeType, Pillow and its zlib, the identity (size,
modification and change times) of every Python file of this project's packages and of the
drawing's module, and of matplotlib's font list and every font file in it. The drawing process
finds the environment (it has matplotlib; the job's process does not import it) and tells the
job, which copies the figures kept and sends only the others to be drawn (ltvff.drawing). A
PNG is kept in `figures/` of the compile cache folder (blocks.loop_cache.cache_dir), or in
$LTVFF_FIGURE_CACHE (0: none kept, every figure drawn), a folder of the user's alone (a figure
found there is copied as theirs), written atomically, the KEPT most recently used.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import pickle
import shutil
import sys
from pathlib import Path

from blocks.files import atomic_write
from blocks.loop_cache import CACHE_ENV as LOOP_CACHE_ENV
from blocks.loop_cache import cache_dir, reason, usable_folder, warn_once

TYPE_CHECKING = False
if TYPE_CHECKING:
    from ltvff.drawing import FigureTask

CACHE_ENV = "LTVFF_FIGURE_CACHE"
KEPT = 256  # figures, ~100 kB each
PACKAGES = frozenset({"blocks", "controllers", "plants", "ltvff"})  # whose code draws
PNG_END = b"IEND\xaeB`\x82"  # the last chunk of every complete PNG
_NAME_LENGTH = 64 + len(".png")
NONE_KEPT = "every figure drawn, none kept"


def folder() -> Path | None:
    """Where figures are kept: $LTVFF_FIGURE_CACHE, else figures/ in the compile cache, created
    the user's alone and refused (an error naming the variable that chose it) when another
    user may write to it: a figure found there is copied as the user's own. None with
    LTVFF_FIGURE_CACHE=0, and after a warning when it cannot be written to."""
    chosen = os.environ.get(CACHE_ENV)
    if chosen == "0":
        return None
    place = Path(chosen) if chosen else cache_dir() / "figures"
    setting = CACHE_ENV if chosen else LOOP_CACHE_ENV
    return place if usable_folder(place, setting, NONE_KEPT, "figures shown as yours") else None


def payload(task: FigureTask) -> bytes:
    """What of a task decides its figure (not its file), pickled: what the key digests, and
    what the drawing process unpickles."""
    return pickle.dumps((task.drawing, task.module, task.args), protocol=pickle.HIGHEST_PROTOCOL)


def key(environment: bytes, task_payload: bytes) -> str:
    """The key of a task's figure, of its payload and its drawing environment."""
    return hashlib.sha256(environment + task_payload).hexdigest()


def drawing_environment(module: str) -> bytes:
    """The digest of the settings, versions, code and fonts that a figure of `module` is drawn
    with in this process (which imports matplotlib and the module)."""
    import matplotlib as mpl

    settings = repr(sorted(mpl.rcParams.items())).encode()
    return hashlib.sha256(_code_and_fonts(module) + settings).digest()


@functools.cache
def _code_and_fonts(module: str) -> bytes:
    """Versions, code files and font files (once per process: a changed file makes a new
    process, a warm server stops)."""
    import matplotlib as mpl
    import numpy as np
    import PIL
    from matplotlib import font_manager, ft2font
    from PIL import features

    files = {*_source_files(), *(entry.fname for entry in font_manager.fontManager.ttflist)}
    drawing = importlib.util.find_spec(module)
    if drawing is not None and drawing.origin:
        files.add(drawing.origin)
    listed = f"fontlist-v{font_manager.FontManager.__version__}.json"
    facts = [
        sys.version,
        np.__version__,
        mpl.__version__,
        ft2font.__freetype_version__,
        PIL.__version__,
        features.version_codec("zlib"),
        *(_identity(path) for path in sorted(files)),
        _identity(os.path.join(mpl.get_cachedir(), listed)),
    ]
    return repr(facts).encode()


def _source_files() -> list[str]:
    """The Python files of this project's packages, whether loaded or not (so that the key of
    a figure does not depend on what a command happened to import)."""
    found = []
    for package in sorted(PACKAGES):
        spec = importlib.util.find_spec(package)
        for folder in (spec.submodule_search_locations or []) if spec else []:
            for root, folders, names in os.walk(folder):
                folders[:] = sorted(f for f in folders if f != "__pycache__")
                found += [os.path.join(root, n) for n in sorted(names) if n.endswith(".py")]
    return found


def _identity(path: str) -> tuple[str, int, int, int] | tuple[str]:
    try:
        info = os.stat(path)
    except OSError:
        return (path,)
    return path, info.st_size, info.st_mtime_ns, info.st_ctime_ns


def copy_kept(figure_key: str, target: Path) -> bool:
    """Copy the figure kept under `figure_key` to `target`; False when none is kept (or what
    is kept is not a whole PNG, or cannot be read)."""
    place = folder()
    if place is None:
        return False
    kept = place / f"{figure_key}.png"
    try:
        with open(kept, "rb") as handle:
            handle.seek(-len(PNG_END), os.SEEK_END)
            if handle.read() != PNG_END:
                return False
        shutil.copyfile(kept, target)
        os.utime(kept)  # recently used
    except OSError:
        return False
    return True


def keep(figure_key: str, drawn: Path) -> None:
    """Keep the figure drawn in `drawn` under `figure_key` (atomically; beyond KEPT figures the
    least recently used go). A cache that cannot be written is left alone: the figure is
    drawn, only not kept (after a warning)."""
    place = folder()
    if place is None:
        return
    target = place / f"{figure_key}.png"
    try:
        with atomic_write(target, suffix=".png") as tmp:
            shutil.copyfile(drawn, tmp)
        _forget_beyond(place, KEPT)
    except OSError as exc:
        warn_once(f"cannot write {target} ({reason(exc)}): {NONE_KEPT}")


def _forget_beyond(place: Path, kept: int) -> None:
    """Remove the least recently used figures beyond the `kept` newest."""
    figures = []
    for entry in os.scandir(place):
        if entry.name.endswith(".png") and len(entry.name) == _NAME_LENGTH:
            try:
                figures.append((entry.stat().st_mtime_ns, entry.path))
            except OSError:
                continue
    for _, path in sorted(figures, reverse=True)[kept:]:
        try:
            os.unlink(path)
        except OSError:
            continue
