"""The image pairs of an experiment: which frames, in which order, paired how.

A sequence is built from one of

- two patterns, one for the A frames and one for the B frames (``run/*_a.tif`` and
  ``run/*_b.tif``, or numbered: ``run/A%04d.tif``, ``run/A{:04d}.tif``, ``run/A####.tif``),
  paired by their number (or, for globs without numbers, by their sorted position);
- one pattern: a single run of frames, paired ``1-2/3-4`` (frames 1 and 2 are a pair,
  then 3 and 4...) or time-resolved ``1-2/2-3`` (1 and 2, then 2 and 3...);
- a folder: the naming is recognised (``*_a.tif``/``*_b.tif`` or ``*a.tif``/``*b.tif``
  pairs, else a numbered run, else double-frame TIFFs);
- a list file (``.txt``/``.lst``): one pair ``A B`` per line, or one frame per line (a run);
  paths relative to the list file, ``#`` starts a comment;
- double-frame TIFFs: a multi-page TIFF is a run of its pages (two pages: one pair).

``first``/``count``/``step`` then select among the pairs; each pair keeps its index in the
whole sequence (the ``pair`` coordinate of a result), so a selection can be resumed or
extended into the same store.

Numbers in frame names are read as integers (``A9.tif`` comes before ``A10.tif``); a gap in
a numbered run and an A frame without its B frame are refused with their names.
"""

from __future__ import annotations

import glob
import hashlib
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError

__all__ = ["Frame", "Pair", "Sequence", "PAIRINGS", "from_patterns", "from_folder",
           "from_list", "from_paths", "sequence_from_args", "read_frame", "file_hash"]

#: pairing modes of a single run of frames
PAIRINGS = ("1-2/3-4", "1-2/2-3")

_IMAGE_SUFFIXES = (".tif", ".tiff", ".png", ".bmp", ".jpg", ".jpeg")
_LIST_SUFFIXES = (".txt", ".lst", ".list")
_NUMBER = re.compile(r"(\d+)(?!.*\d)")  # the last number of a name
_PRINTF = re.compile(r"%0?(\d*)d")
_FORMAT = re.compile(r"\{(?::0?(\d*)d)?\}")
_HASHES = re.compile(r"#+")


@dataclass(frozen=True)
class Frame:
    """One exposure: an image file, or one page of a multi-page TIFF (``page`` from 0)."""

    path: Path
    page: int | None = None

    @property
    def name(self) -> str:
        """The file path as given, with ``[page]`` for a page of a multi-page TIFF."""
        return str(self.path) if self.page is None else f"{self.path}[{self.page}]"


@dataclass(frozen=True)
class Pair:
    """Pair ``index`` (from 0, in the whole sequence) of frames ``a`` and ``b``."""

    index: int
    a: Frame
    b: Frame


@dataclass(frozen=True)
class Sequence:
    """The selected pairs of an experiment, in order, with where they came from."""

    pairs: tuple[Pair, ...]
    source: str
    total: int  # pairs in the whole sequence, before first/count/step

    def __len__(self) -> int:
        return len(self.pairs)

    def __iter__(self) -> Iterator[Pair]:
        return iter(self.pairs)

    def __getitem__(self, i: int) -> Pair:
        return self.pairs[i]

    def frames(self) -> list[Frame]:
        """Every distinct frame of the selected pairs, in order."""
        seen: dict[Frame, None] = {}
        for p in self.pairs:
            seen.setdefault(p.a)
            seen.setdefault(p.b)
        return list(seen)

    def check(self) -> Sequence:
        """Refuse (InputError) a sequence with missing or unreadable files, naming them."""
        paths = list(dict.fromkeys(f.path for f in self.frames()))
        missing = [str(p) for p in paths if not p.is_file()]
        unreadable = [str(p) for p in paths if p.is_file() and not os.access(p, os.R_OK)]
        for bad, what in ((missing, "does not exist or is not a file"),
                          (unreadable, "is not readable")):
            if bad:
                more = (f" (nor {len(bad) - 1} more: {', '.join(bad[1:6])}"
                        f"{' ...' if len(bad) > 6 else ''})" if len(bad) > 1 else "")
                raise InputError(f"frame file {bad[0]!r} {what}{more}")
        return self

    def select(self, first: int = 0, count: int | None = None, step: int = 1) -> Sequence:
        """Pairs ``first``, ``first + step``, ... (at most ``count``), indices kept."""
        n = len(self.pairs)
        if first < 0 or (n and first >= n):
            raise InputError(f"--first must be in 0..{n - 1} (the sequence has {n} pairs); "
                             f"got {first}")
        if step < 1:
            raise InputError(f"--step must be 1 or more; got {step}")
        if count is not None and count < 1:
            raise InputError(f"--count must be 1 or more; got {count}")
        chosen = self.pairs[first::step]
        if count is not None:
            chosen = chosen[:count]
        return Sequence(tuple(chosen), self.source, self.total)


def _natural_key(path: str) -> tuple:
    parts = re.split(r"(\d+)", str(path))
    return tuple(int(p) if p.isdigit() else p for p in parts)


def _number_regex(pattern: str) -> tuple[str, re.Pattern] | None:
    """(glob, regex) of a numbered pattern (``%04d``, ``{:04d}``, ``####``), or None."""
    name = os.path.basename(pattern)
    for rx in (_PRINTF, _FORMAT, _HASHES):
        m = rx.search(name)
        if m:
            head, tail = name[:m.start()], name[m.end():]
            if rx is _HASHES:
                digits = f"{{{len(m.group(0))}}}"
            else:
                digits = f"{{{m.group(1)}}}" if m.group(1) else "+"
            regex = re.compile(re.escape(head) + rf"(\d{digits})" + re.escape(tail) + "$")
            directory = os.path.dirname(pattern)
            return os.path.join(directory, glob.escape(head) + "*" + glob.escape(tail)), regex
    return None


_MAGIC = re.compile(r"[*?[]")


def _wildcard_text(pattern: str, path: str) -> str:
    """The part of ``path`` that the wildcards of the glob ``pattern`` matched: the path
    less the pattern's fixed head (before the first wildcard) and tail (after the last),
    so that ``2image_?0.tif`` numbers ``2image_30.tif`` 3, not 30 (the basename of a path
    that does not share them; the whole basename without a wildcard)."""
    first = _MAGIC.search(pattern)
    if first is None:
        return os.path.basename(path)
    head = pattern[:first.start()]
    last = max(pattern.rfind("*"), pattern.rfind("?"), pattern.rfind("]"))
    tail = pattern[last + 1:]
    if path.startswith(head) and path.endswith(tail) and len(head) + len(tail) <= len(path):
        return path[len(head):len(path) - len(tail)]
    return os.path.basename(path)


def _expand(pattern: str) -> dict[int | str, Path]:
    """Files matching ``pattern``, keyed by their number (numbered pattern, or a glob whose
    matches all carry a distinct number in the part its wildcards match) or by their
    sorted position."""
    numbered = _number_regex(pattern)
    if numbered is not None:
        globbed, regex = numbered
        found = {}
        for p in glob.glob(globbed):
            m = regex.match(os.path.basename(p))
            if m:
                found[int(m.group(1))] = Path(p)
        return dict(sorted(found.items()))
    if glob.has_magic(pattern):
        paths = sorted(glob.glob(pattern), key=_natural_key)
        paths = [p for p in paths if os.path.isfile(p)]
    else:
        paths = [pattern]
    numbers = [_NUMBER.search(_wildcard_text(pattern, p)) for p in paths]
    if all(numbers) and len({int(m.group(1)) for m in numbers}) == len(paths):
        return {int(m.group(1)): Path(p) for m, p in zip(numbers, paths, strict=True)}
    return {f"#{i}": Path(p) for i, p in enumerate(paths)}


def _pages(path: Path) -> int:
    """The number of pages of a TIFF (1 for other images and unreadable files)."""
    if path.suffix.lower() not in (".tif", ".tiff") or not path.is_file():
        return 1
    try:
        import tifffile

        with tifffile.TiffFile(path) as tif:
            series = tif.series[0]
            shape, axes = series.shape, series.axes
    except Exception:  # unreadable: reported when read
        return 1
    # the axes before Y X (and the colour samples S) count the frames
    lead = axes.rstrip("S")[:-2]
    return int(np.prod(shape[:len(lead)])) if lead else 1


def _run_frames(paths: list[Path]) -> list[Frame]:
    """The frames of a run of files: each page of a multi-page TIFF is a frame."""
    frames = []
    for p in paths:
        n = _pages(p)
        frames.extend([Frame(p)] if n == 1 else [Frame(p, k) for k in range(n)])
    return frames


def _pair_run(frames: list[Frame], pairing: str, source: str) -> Sequence:
    if pairing not in PAIRINGS:
        raise InputError(f"pairing must be one of {', '.join(map(repr, PAIRINGS))}; "
                         f"got {pairing!r}")
    if pairing == "1-2/3-4":
        if len(frames) % 2:
            raise InputError(f"{source}: an odd number of frames ({len(frames)}) cannot be "
                             f"paired 1-2/3-4; the last, {frames[-1].name}, has no partner "
                             f"(remove it, or pair time-resolved with --pairing 1-2/2-3)")
        pairs = [Pair(i, frames[2 * i], frames[2 * i + 1]) for i in range(len(frames) // 2)]
    else:
        pairs = [Pair(i, frames[i], frames[i + 1]) for i in range(len(frames) - 1)]
    if not pairs:
        raise InputError(f"{source}: fewer than two frames, no pair to process")
    return Sequence(tuple(pairs), source, len(pairs))


def _refuse_time_resolved(pairing: str, source: str) -> None:
    """Time-resolved pairing applies to a run of frames, not to given A/B pairs."""
    if pairing == "1-2/2-3":
        raise InputError(f"{source} gives A and B frames in pairs; the time-resolved pairing "
                         f"1-2/2-3 applies to a single run of frames (give one pattern, or "
                         f"leave --pairing out)")


def _check_gaps(found: dict, source: str, hint: str = "") -> None:
    keys = [k for k in found if isinstance(k, int)]
    if len(keys) == len(found) and len(keys) > 1:
        missing = sorted(set(range(keys[0], keys[-1] + 1)) - set(keys))
        if missing:
            shown = ", ".join(map(str, missing[:5])) + (" ..." if len(missing) > 5 else "")
            raise InputError(f"{source}: frame number(s) {shown} missing from the numbered "
                             f"run {keys[0]}..{keys[-1]} (the pairing would shift){hint}")


def from_patterns(pattern_a: str, pattern_b: str | None = None, *,
                  pairing: str = "1-2/3-4") -> Sequence:
    """The pairs of one pattern (a run, paired by ``pairing``) or of two (A and B frames,
    paired by number, or by sorted position when the names carry no distinct numbers)."""
    found_a = _expand(str(pattern_a))
    if not found_a:
        raise InputError(f"no file matches {str(pattern_a)!r}")
    if pattern_b is None:
        _check_gaps(found_a, str(pattern_a))
        return _pair_run(_run_frames(list(found_a.values())), pairing, str(pattern_a))
    _refuse_time_resolved(pairing, f"{pattern_a} + {pattern_b}")
    found_b = _expand(str(pattern_b))
    if not found_b:
        raise InputError(f"no file matches {str(pattern_b)!r}")
    if set(found_a) != set(found_b):
        only_a = [str(found_a[k]) for k in found_a if k not in found_b]
        only_b = [str(found_b[k]) for k in found_b if k not in found_a]
        parts = []
        if only_a:
            parts.append(f"A frames without a B frame: {', '.join(only_a[:5])}")
        if only_b:
            parts.append(f"B frames without an A frame: {', '.join(only_b[:5])}")
        raise InputError(f"{pattern_a} and {pattern_b} do not pair up; " + "; ".join(parts))
    pairs = tuple(Pair(i, Frame(found_a[k]), Frame(found_b[k])) for i, k in enumerate(found_a))
    return Sequence(pairs, f"{pattern_a} + {pattern_b}", len(pairs))


_AB = re.compile(r"^(.*?)[_\-.]?([abAB])$")


def from_folder(folder, *, pairing: str = "1-2/3-4") -> Sequence:
    """The pairs of a folder, its naming recognised: ``X_a``/``X_b`` (or ``Xa``/``Xb``)
    pairs, else a numbered run (paired by ``pairing``), else double-frame TIFFs."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{str(folder)!r} is not a folder")
    files = sorted((p for p in folder.iterdir()
                    if p.is_file() and p.suffix.lower() in _IMAGE_SUFFIXES
                    and not p.name.startswith(".")), key=lambda p: _natural_key(p.name))
    if not files:
        raise InputError(f"folder {str(folder)!r} holds no image files "
                         f"({', '.join(_IMAGE_SUFFIXES)})")
    groups: dict[tuple[str, str], dict[str, Path]] = {}
    for p in files:
        m = _AB.match(p.stem)
        if m:
            groups.setdefault((m.group(1), p.suffix.lower()), {})[m.group(2).lower()] = p
    complete = {k: g for k, g in groups.items() if set(g) == {"a", "b"}}
    if complete and len(complete) * 2 >= len(files) - len(files) % 2 and \
            len({k[0] for k in complete}) == len(complete):
        lonely = [str(p) for k, g in groups.items() if k not in complete for p in g.values()]
        if lonely:
            raise InputError(f"folder {str(folder)!r}: frame(s) without a partner: "
                             f"{', '.join(lonely[:5])}")
        _refuse_time_resolved(pairing, f"folder {str(folder)!r} (A/B named pairs)")
        keys = sorted(complete, key=lambda k: _natural_key(k[0]))
        pairs = tuple(Pair(i, Frame(complete[k]["a"]), Frame(complete[k]["b"]))
                      for i, k in enumerate(keys))
        return Sequence(pairs, f"{folder} (A/B named pairs)", len(pairs))
    numbers = {}
    for p in files:
        m = _NUMBER.search(p.stem)
        if m:
            numbers[int(m.group(1))] = p
    if len(numbers) == len(files) and len(files) > 1:
        found = dict(sorted(numbers.items()))
        _check_gaps(found, str(folder), "; if its files are A and B frames named "
                    "otherwise, give them as two patterns ('DIR/*0.tif' 'DIR/*1.tif') or a "
                    "list file")
        return _pair_run(_run_frames(list(found.values())), pairing, f"{folder} (numbered run)")
    pages = [_pages(p) for p in files]
    if all(n == 2 for n in pages):
        _refuse_time_resolved(pairing, f"folder {str(folder)!r} (double-frame TIFFs)")
        pairs = tuple(Pair(i, Frame(p, 0), Frame(p, 1)) for i, p in enumerate(files))
        return Sequence(pairs, f"{folder} (double-frame TIFFs)", len(pairs))
    return _pair_run(_run_frames(files), pairing, f"{folder} (sorted files)")


def from_list(list_file, *, pairing: str = "1-2/3-4") -> Sequence:
    """The pairs of a list file: lines ``A B`` (a pair each) or ``FRAME`` (a run)."""
    list_file = Path(list_file)
    try:
        text = list_file.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read list file {str(list_file)!r}: {exc}") from None
    base = list_file.parent
    rows = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split("\t") if "\t" in line else line.split()
        if len(parts) > 2:
            raise InputError(f"{list_file}:{n}: expected one or two paths (A B); got "
                             f"{len(parts)} fields (quote-free paths, tab-separated if they "
                             f"hold spaces)")
        rows.append([base / p.strip() for p in parts])
    if not rows:
        raise InputError(f"list file {str(list_file)!r} names no frames")
    widths = {len(r) for r in rows}
    if widths == {2}:
        _refuse_time_resolved(pairing, f"list file {str(list_file)!r}")
        pairs = tuple(Pair(i, Frame(a), Frame(b)) for i, (a, b) in enumerate(rows))
        return Sequence(pairs, str(list_file), len(pairs))
    if widths == {1}:
        return _pair_run(_run_frames([r[0] for r in rows]), pairing, str(list_file))
    raise InputError(f"list file {str(list_file)!r} mixes lines of one and two paths; use "
                     f"one form")


def from_paths(paths: list[str], *, pairing: str = "1-2/3-4") -> Sequence:
    """The sequence named by command-line arguments: a folder, a list file, one pattern,
    two patterns (A and B), or two or more files (a run)."""
    paths = [str(p) for p in paths]
    if len(paths) == 1:
        p = Path(paths[0])
        if p.is_dir():
            return from_folder(p, pairing=pairing)
        if p.suffix.lower() in _LIST_SUFFIXES:
            return from_list(p, pairing=pairing)
        if not glob.has_magic(paths[0]) and _number_regex(paths[0]) is None and \
                not p.is_file():
            raise InputError(f"{paths[0]!r} does not exist (a folder, a list file, a pattern "
                             f"or a double-frame TIFF is expected)")
        return from_patterns(paths[0], pairing=pairing)
    patterned = [glob.has_magic(p) or _number_regex(p) is not None for p in paths]
    if len(paths) == 2 and any(patterned):
        return from_patterns(paths[0], paths[1], pairing=pairing)
    if any(patterned):
        raise InputError("give at most two patterns (frames A and B), or a list of files")
    if len(paths) == 2:  # one pair of files: A and B, whatever the pairing
        pair = Pair(0, Frame(Path(paths[0])), Frame(Path(paths[1])))
        return Sequence((pair,), f"{paths[0]} + {paths[1]}", 1)
    return _pair_run(_run_frames([Path(p) for p in paths]), pairing, "the files given")


def sequence_from_args(paths, *, pairing="1-2/3-4", first=0, count=None, step=1) -> Sequence:
    """:func:`from_paths`, then ``select(first, count, step)``, then ``check()``."""
    return from_paths(paths, pairing=pairing).select(first, count, step).check()


def read_frame(frame: Frame) -> np.ndarray:
    """The pixels of a frame (a page of a multi-page TIFF, or an image file), unchanged;
    an InputError names the file when it cannot be read."""
    if frame.page is None:
        from .images import read_image

        return read_image(frame.path)
    try:
        import tifffile

        with tifffile.TiffFile(frame.path) as tif:
            series = tif.series[0]
            if len(series.pages) == series.shape[0]:  # a page per frame: read only it
                return np.asarray(series.pages[frame.page].asarray())
            return np.asarray(series.asarray()[frame.page])
    except Exception as exc:
        raise InputError(f"cannot read page {frame.page} of {str(frame.path)!r}: "
                         f"{exc}") from None


def file_hash(path) -> str:
    """``sha256:HEX`` of a file's bytes (the content hash recorded with each pair)."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError as exc:
        raise InputError(f"cannot read {str(path)!r}: {exc.strerror or exc}") from None
    return "sha256:" + h.hexdigest()
