"""The input model: which image files of a folder make the pairs of a process.

Two ways to name the frames:

``pattern``
    frame A and frame B by file-name patterns (``fnmatch`` wildcards, e.g. ``*_a.tif`` and
    ``*_b.tif``), paired in sorted order;
``sequence``
    one numbered sequence: a ``{}`` (or ``{:05d}``) in ``template`` stands for the number;
    ``first``, ``count`` and ``step`` choose the numbers; ``pairing`` ``"pairs"`` makes
    pairs 1-2, 3-4, ... and ``"time-resolved"`` makes 1-2, 2-3, ...

:meth:`InputSpec.pairs` lists the pairs with each missing or unreadable file marked (the
files are checked by their headers only when ``check=True``: size and readability).
"""

from __future__ import annotations

import fnmatch
import os
import re
import string
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pairs_cl.errors import ConfigError, InputError
from pairs_cl.images import IMAGE_SUFFIXES

__all__ = ["folder_here", "stored_path", "loaded_path", "InputSpec", "PairEntry",
           "detect_pattern", "image_size"]

_PAIRINGS = ("pairs", "time-resolved")



def folder_here(folder: str | os.PathLike) -> bool:
    """Whether this machine can list ``folder`` itself (a remote daemon's folder it
    cannot: its listing then comes from the daemon, ``list_request``)."""
    try:
        p = Path(folder).expanduser()
        return p.is_dir() and os.access(p, os.R_OK | os.X_OK)
    except (OSError, ValueError):
        return False


def stored_path(path: str, base: Path | None) -> str:
    """``path`` as a project file stores it: relative to the project folder ``base`` with
    ``/`` separators when it is absolute (kept as it is on another drive), else as given."""
    if base is None or not path or not Path(path).is_absolute():
        return path
    try:
        return Path(os.path.relpath(path, base)).as_posix()
    except ValueError:  # another drive (Windows)
        return path


def loaded_path(path: str, base: Path | None) -> str:
    """A path of a project file in memory: absolute (a relative one from the project
    folder ``base``) and normalised; an empty one stays empty."""
    if base is None or not path:
        return path
    return os.path.normpath(path if Path(path).is_absolute() else base / path)

@dataclass
class PairEntry:
    """One pair of the input: the two paths and what is wrong with them (``""``: fine)."""

    index: int
    a: Path
    b: Path
    problem: str = ""
    shape: tuple[int, int] | None = None

    @property
    def ok(self) -> bool:
        return not self.problem


def _nonneg_int(name: str, value: Any, lo: int = 0, optional: bool = False) -> int | None:
    if optional and (value is None or value == ""):
        return None
    try:
        if isinstance(value, bool):
            raise ValueError
        v = int(str(value).strip()) if isinstance(value, str) else int(value)
        if v != value and not isinstance(value, str):
            raise ValueError
    except (TypeError, ValueError):
        raise ConfigError(f"input {name} must be an integer >= {lo}; got {value!r}") from None
    if v < lo:
        raise ConfigError(f"input {name} must be an integer >= {lo}; got {value!r}")
    return v


@dataclass
class InputSpec:
    """Where the frames of a process come from (see the module docstring)."""

    folder: str = ""
    mode: str = "pattern"
    pattern_a: str = "*_a.tif"
    pattern_b: str = "*_b.tif"
    template: str = "img_{:05d}.tif"
    first: int = 0
    count: int | None = None
    step: int = 1
    pairing: str = "pairs"

    def __post_init__(self):
        if self.mode not in ("pattern", "sequence"):
            raise ConfigError(f"input mode must be 'pattern' or 'sequence'; got {self.mode!r}")
        if self.pairing not in _PAIRINGS:
            raise ConfigError(f"input pairing must be 'pairs' (1-2, 3-4, ...) or "
                              f"'time-resolved' (1-2, 2-3, ...); got {self.pairing!r}")
        self.first = _nonneg_int("first", self.first)
        self.count = _nonneg_int("count", self.count, lo=1, optional=True)
        self.step = _nonneg_int("step", self.step, lo=1)
        if self.mode == "sequence":
            _check_template(self.template)

    def to_dict(self, base: Path | None = None) -> dict[str, Any]:
        return {"folder": stored_path(self.folder, base), "mode": self.mode,
                "pattern_a": self.pattern_a, "pattern_b": self.pattern_b,
                "template": self.template, "first": self.first, "count": self.count,
                "step": self.step, "pairing": self.pairing}

    @classmethod
    def from_dict(cls, data: dict[str, Any], base: Path | None = None) -> InputSpec:
        data = dict(data)
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"input has no field(s) {', '.join(unknown)}; known: "
                              f"{', '.join(sorted(known))}")
        if "folder" in data:
            data["folder"] = loaded_path(data["folder"], base)
        return cls(**data)

    # -- the pairs ------------------------------------------------------------------------
    def folder_key(self) -> str:
        """The folder as a key of the listings (``pairs(listing=...)``)."""
        return str(Path(self.folder).expanduser()) if self.folder else ""

    def _folder(self, listed: bool = False) -> Path:
        if not self.folder:
            raise InputError("no input folder chosen: choose the folder holding the images "
                             "(Input tab)")
        folder = Path(self.folder).expanduser()
        if not listed and not folder.is_dir():
            raise InputError(f"input folder {str(folder)!r} does not exist or is not a folder")
        return folder

    def _select(self, items: list) -> list:
        items = items[self.first::self.step] if self.mode == "pattern" else items
        return items[:self.count] if self.count is not None else items

    def pairs(self, *, check: bool = False, listing=None) -> list[PairEntry]:
        """The pairs this input names, each with its problem (``""`` when fine).

        ``listing``: the folder's regular files as another machine lists them (a remote
        daemon's ``list_request``: name -> ``{"size", "mtime"}``) instead of this machine's
        file system; a file is then missing when it is not listed, and (``check``)
        unreadable when it is empty (its header is not read: no frame size).

        Raises :class:`~pairs_cl.errors.InputError` when no pair can be made at all (no
        folder, a folder without images, a pattern that matches nothing)."""
        folder = self._folder(listed=listing is not None)

        def here(p: Path) -> bool:
            return p.name in listing if listing is not None else p.is_file()

        if self.mode == "pattern":
            names = sorted(listing) if listing is not None else \
                sorted(f.name for f in folder.iterdir() if f.is_file())
            a = [n for n in names if fnmatch.fnmatchcase(n, self.pattern_a)]
            b = [n for n in names if fnmatch.fnmatchcase(n, self.pattern_b)]
            images = [n for n in names if n.lower().endswith(IMAGE_SUFFIXES)]
            if not images:
                raise InputError(f"input folder {str(folder)!r} holds no images "
                                 f"({', '.join(IMAGE_SUFFIXES)})")
            for pat, found in ((self.pattern_a, a), (self.pattern_b, b)):
                if not found:
                    raise InputError(f"pattern {pat!r} matches no file in {str(folder)!r} "
                                     f"(it has e.g. {images[0]!r}; try 'Detect')")
            n = max(len(a), len(b))
            rows = []
            for i in range(n):
                pa = folder / a[i] if i < len(a) else folder / f"<no frame A #{i}>"
                pb = folder / b[i] if i < len(b) else folder / f"<no frame B #{i}>"
                rows.append((pa, pb))
            rows = self._select(rows)
        else:
            count = self.count
            if count is None:  # as many as exist, from first on
                count = 0
                k = self.first
                while here(folder / self.template.format(k)):
                    count += 1
                    k += self.step
                if count == 0:
                    raise InputError(f"no file {self.template.format(self.first)!r} in "
                                     f"{str(folder)!r}: the sequence template matches nothing")
            numbers = [self.first + k * self.step for k in range(count)]
            if self.pairing == "pairs":
                numbers = numbers[: len(numbers) // 2 * 2]
                idx = [(numbers[i], numbers[i + 1]) for i in range(0, len(numbers), 2)]
            else:
                idx = list(zip(numbers[:-1], numbers[1:], strict=True))
            if not idx:
                raise InputError(f"the sequence from {self.first} (count {count}, step "
                                 f"{self.step}) makes no pair; give at least 2 frames")
            rows = [(folder / self.template.format(i), folder / self.template.format(j))
                    for i, j in idx]
        entries = [PairEntry(i, pa, pb) for i, (pa, pb) in enumerate(rows)]
        if not entries:
            raise InputError(f"the input of {str(folder)!r} makes no pair (first "
                             f"{self.first}, step {self.step}, count {self.count})")
        shapes: dict[Path, tuple[int, int] | None] = {}
        for e in entries:
            problems = []
            for label, p in (("frame A", e.a), ("frame B", e.b)):
                if not here(p):
                    problems.append(f"{label} {p.name} missing")
                elif check and listing is not None:
                    if not listing[p.name].get("size"):
                        problems.append(f"{label} {p.name} unreadable: an empty file")
                elif check:
                    if p not in shapes:
                        try:
                            shapes[p] = image_size(p)
                        except InputError as exc:
                            shapes[p] = None
                            problems.append(f"{label} unreadable: {exc}")
                    elif shapes[p] is None:
                        problems.append(f"{label} {p.name} unreadable")
            if check and not problems and listing is None:
                sa, sb = shapes.get(e.a), shapes.get(e.b)
                if sa != sb:
                    problems.append(f"frames of different sizes {sa} and {sb}")
                e.shape = sa
            e.problem = "; ".join(problems)
        if check:
            sizes = {e.shape for e in entries if e.ok}
            if len(sizes) > 1:
                first = entries[0].shape
                for e in entries:
                    if e.ok and e.shape != first:
                        e.problem = f"size {e.shape} differs from the first pair's {first}"
        return entries


def _check_template(template: str) -> None:
    try:
        fields = [f for _, f, _, _ in string.Formatter().parse(template) if f is not None]
        template.format(0)
    except (ValueError, IndexError, KeyError) as exc:
        raise ConfigError(f"input template {template!r} is not valid: {exc}; write the "
                          "number as {} or {:05d}, e.g. img_{:05d}.tif") from None
    if len(fields) != 1:
        raise ConfigError(f"input template {template!r} must hold one {{}} (or {{:05d}}) for "
                          "the frame number, e.g. img_{:05d}.tif")


def image_size(path: Path) -> tuple[int, int]:
    """(rows, columns) of an image file from its header, or an InputError."""
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix in (".tif", ".tiff"):
            import tifffile

            with tifffile.TiffFile(path) as tif:
                shape = tif.pages[0].shape
        else:
            import imageio.v3 as iio

            shape = iio.improps(path.read_bytes(), extension=suffix).shape
    except Exception as exc:
        raise InputError(f"cannot read image {str(path)!r}: {exc}") from None
    return int(shape[0]), int(shape[1])


_NUM = re.compile(r"(\d+)")


def detect_pattern(folder: str | os.PathLike, listing=None) -> dict[str, Any]:
    """Guess the input of a folder from its file names: ``{"mode": ..., ...}`` fields of
    :class:`InputSpec`, or an InputError when it holds no images.

    Names that differ only by an ``a``/``b`` (or ``1``/``2``) before the suffix give the
    pattern mode; one numbered series gives the sequence mode.  ``listing``: the folder's
    regular files as another machine (a remote daemon) lists them, instead of this
    machine's file system (as :meth:`InputSpec.pairs`)."""
    folder = Path(folder).expanduser()
    if listing is not None:
        names = sorted(n for n in listing if n.lower().endswith(IMAGE_SUFFIXES))
    elif not folder_here(folder):
        raise InputError(f"input folder {str(folder)!r} does not exist or is not a folder")
    else:
        names = sorted(f.name for f in folder.iterdir()
                       if f.is_file() and f.name.lower().endswith(IMAGE_SUFFIXES))
    if not names:
        raise InputError(f"input folder {str(folder)!r} holds no images "
                         f"({', '.join(IMAGE_SUFFIXES)})")
    for ta, tb in (("a", "b"), ("A", "B"), ("1", "2")):
        for sep in ("_", "-", "") if ta.isalpha() else ("_", "-"):
            ea, eb = f"{sep}{ta}", f"{sep}{tb}"
            sa = [n for n in names if Path(n).stem.endswith(ea)]
            sb = [n for n in names if Path(n).stem.endswith(eb)]
            if sa and {Path(n).stem[:-len(ea)] for n in sa} == \
                    {Path(n).stem[:-len(eb)] for n in sb}:
                suffix = Path(sa[0]).suffix
                return {"mode": "pattern", "pattern_a": f"*{ea}{suffix}",
                        "pattern_b": f"*{eb}{suffix}"}
    # one numbered series: the last run of digits varies
    m = list(_NUM.finditer(names[0]))
    if m:
        last = m[-1]
        prefix, suffix = names[0][:last.start()], names[0][last.end():]
        width = len(last.group(1))
        numbers = []
        for n in names:
            if n.startswith(prefix) and n.endswith(suffix):
                mid = n[len(prefix):len(n) - len(suffix)]
                if mid.isdigit():
                    numbers.append(int(mid))
        if len(numbers) >= 2:
            fmt = f"{{:0{width}d}}" if names[0][last.start()] == "0" or width > 1 else "{}"
            return {"mode": "sequence", "template": f"{prefix}{fmt}{suffix}",
                    "first": min(numbers), "count": None, "step": 1}
    raise InputError(f"cannot tell frame A from frame B in {str(folder)!r}: give the "
                     "patterns (e.g. *_a.tif, *_b.tif) or a numbered template")
