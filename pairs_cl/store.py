"""The results of a sequence in one Zarr store, a pair at a time.

Why Zarr (format 2, through ``zarr``) rather than netCDF-4 with an unlimited dimension:

- **Crash safety.** Every chunk is its own file, written to a temporary name and renamed
  (zarr's ``LocalStore``); one pair is one chunk along ``t`` of each variable. A process
  killed mid-pair leaves the earlier pairs' files untouched; the pair in progress is
  recognised by its ``done`` flag (written last) and redone. An HDF5 file being appended
  to can be left unreadable as a whole when its writer dies (its metadata cache is
  written back lazily), and h5py's SWMR mode does not cover adding attributes or
  variables.
- **Many writers.** Workers of a cluster (issue 14's Dask part) can each write their own
  pairs' chunks at the same time without a lock; HDF5 needs MPI or one writer.
- **Readers.** ``xarray.open_zarr(path)`` opens it as one Dataset with the time
  dimension (consolidated metadata, CF-style attributes); Dask reads it lazily; netCDF-C
  (NCZarr) reads format 2. ``pairs-cl export RESULT --format netcdf`` writes one netCDF-4
  file for the tools that want one.

Layout: dimensions ``t`` (one entry per pair of the selection, in order), ``y``, ``x``.
Per pair (along ``t``): every field of the engine's result (``u``, ``v``, ``flags``, ...;
``U``, ``V`` when scaled), ``pair`` (its index in the whole sequence), ``frame_a``,
``frame_b`` (paths as given), ``path_a``, ``path_b`` (resolved), ``stamp_a``, ``stamp_b``
(size and modification time), ``hash_a``, ``hash_b`` (sha256 of the files), ``seconds`` (engine
time) and ``done`` (1 once the pair is complete). Attributes: ``Conventions``, the
configuration, the package version, the time between frames, the scaling, the source.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import re
import shutil
from pathlib import Path

import numpy as np

from .errors import InputError

__all__ = ["ResultStore", "is_store", "open_store", "iter_pairs", "remove_store", "STORE_TITLE",
           "PAIR_QUALITY"]

STORE_TITLE = "pairs-cl 2C PIV results of a sequence"
#: the engine's quality attributes of a result, kept per pair along ``t`` (each describes
#: one pair: as the store's attributes they said the first pair's alone)
PAIR_QUALITY = {
    "valid_fraction": ("f4", np.nan, {"units": "1", "long_name": "share of the vectors that "
                                      "passed validation"}),
    "mostly_invalid": ("u1", None, {"long_name": "1 when fewer than half of the vectors "
                                    "passed validation"}),
    "no_signal_fraction": ("f4", np.nan, {"units": "1", "long_name": "share of the windows "
                                          "holding no image signal"}),
    # set only when the configuration asks for the step (NaN where a pair has none)
    "stationary_share": ("f4", np.nan, {"units": "1", "long_name": "share of the frame "
                                        "whose stationary light was taken away"}),
    "sparse_window_judged": ("f4", np.nan, {"units": "1", "long_name": "share of the "
                                            "vectors judged against windows twice their "
                                            "size (last pass)"}),
    "sparse_window_taken": ("f4", np.nan, {"units": "1", "long_name": "share of the vectors "
                                           "that took the larger window's corrector (last "
                                           "pass)"}),
    "denoise_noise_px": ("f4", np.nan, {"units": "px", "long_name": "noise floor of the "
                                        "field that denoising measured"}),
    "denoise_change_px": ("f4", np.nan, {"units": "px", "long_name": "RMS change denoising "
                                         "made to the field"}),
}
_NAME_WIDTH = 1024  # characters kept of a frame path
_HASH_WIDTH = 71  # "sha256:" + 64 hex
_STAMP_WIDTH = 48  # "SIZE:MTIME_NS"


def is_store(path) -> bool:
    """Whether ``path`` is a result store written by pairs-cl."""
    attrs = Path(path) / ".zattrs"
    try:
        return json.loads(attrs.read_text()).get("title") == STORE_TITLE
    except (OSError, ValueError):
        return False


_PAGE = re.compile(r"^(.*)\[(\d+)\]$")

#: the per-pair arrays of where each frame's file is and how it looked when read: (dtype,
#: fill, attributes); a store of an older pairs-cl lacks them until a resume adds them
_LOCATION_ARRAYS = {
    "path_a": (f"<U{_NAME_WIDTH}", None, {"long_name": "frame A file, resolved"}),
    "path_b": (f"<U{_NAME_WIDTH}", None, {"long_name": "frame B file, resolved"}),
    "stamp_a": (f"<U{_STAMP_WIDTH}", None, {"long_name": "frame A file's size and "
                                            "modification time (bytes:ns)"}),
    "stamp_b": (f"<U{_STAMP_WIDTH}", None, {"long_name": "frame B file's size and "
                                            "modification time (bytes:ns)"}),
}


def frame_stamp(path) -> str:
    """``SIZE:MTIME_NS`` of a file: recorded with each pair, so that resuming a store
    tells a file changed in place (or another file of the same name) without hashing
    every frame again; "" when it cannot be read."""
    try:
        st = os.stat(path)
    except OSError:
        return ""
    return f"{st.st_size}:{st.st_mtime_ns}"


def _resolved(frame) -> str:
    """The frame's absolute path (symbolic links resolved), with ``[page]``."""
    path = str(Path(frame.path).resolve())
    return (path if frame.page is None else f"{path}[{frame.page}]")[:_NAME_WIDTH]


def frame_record(pair, hashes: bool = True) -> dict:
    """What a store records of ``pair``'s files besides their names: each one's resolved
    path, its :func:`frame_stamp` and (``hashes``) its sha256. Taken before the frames are
    read, so that a file changed while it is processed reads as changed on resuming."""
    from .sequence import file_hash

    rec = {}
    for side, frame in (("a", pair.a), ("b", pair.b)):
        rec[f"path_{side}"] = _resolved(frame)
        rec[f"stamp_{side}"] = frame_stamp(frame.path)
    for side, frame in (("a", pair.a), ("b", pair.b)):
        rec[f"hash_{side}"] = file_hash(frame.path) if hashes else ""
    return rec


def _frame_differs(frame, name: str, digest: str, path: str, stamp: str) -> str | None:
    """Why ``frame`` (a sequence's Frame) is not the frame a store recorded with the name
    ``name`` (as given then), the sha256 ``digest``, the resolved ``path`` and the
    ``stamp`` (the last two "" in a store of an older pairs-cl), or None when it is the
    same: the same file unchanged (its path and stamp), else the same bytes (a folder
    moved, or named from elsewhere)."""
    here = _resolved(frame)
    if path and stamp and path == here and frame_stamp(frame.path) == stamp:
        return None
    m = _PAGE.match(path or name)
    if (int(m.group(2)) if m else None) != frame.page:
        return f"is page {frame.page}, the store's {path or name} another"
    if digest:
        from .sequence import file_hash

        if file_hash(frame.path) == digest:
            return None
        if path == here:
            return "has changed since the store's run (other bytes)"
        return f"holds other bytes than the store's {path or name}"
    if path:
        if path == here:
            return ("has changed since the store's run (its size or time), and the store "
                    "has no hash to compare its bytes")
        return f"is another file than the store's {path}, which has no hash to compare its bytes"
    # a store of an older pairs-cl without hashes: by the name, or the same file
    if name == frame.name[:_NAME_WIDTH]:
        return None
    try:
        if os.path.samefile(m.group(1) if m else name, frame.path):
            return None
    except OSError:  # not there (a relative name of another working directory)
        pass
    return f"is another file than the store's {name}"


def _dims(name_dims):
    return {"_ARRAY_DIMENSIONS": list(name_dims)}


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


class ResultStore:
    """Writer of a sequence's store: open (or create at the first result), skip the pairs
    done, write one pair at a time.

    Parameters
    ----------
    path : path
        The store (a folder, by convention ``*.zarr``).
    pairs : list of pairs_cl.sequence.Pair
        The pairs this run will write.
    attrs : dict
        Global attributes (configuration JSON under ``config``, ``dt_s``, ``scaling``...);
        an existing store must have been made with the same ``config`` and ``scaling``.
    """

    def __init__(self, path, pairs, attrs: dict):
        self.path = Path(path)
        self.pairs = list(pairs)
        self.attrs = dict(attrs)
        self._root = None
        self._slot: dict[int, int] = {}
        self._done: set[int] = set()
        if self.path.exists():
            self._open_existing()

    # -- opening -------------------------------------------------------------------
    def _open_existing(self):
        import zarr

        if not is_store(self.path):
            raise InputError(f"{str(self.path)!r} exists and is not a pairs-cl result store; "
                             f"choose another output, or --force to replace it")
        root = zarr.open_group(self.path, mode="r+", zarr_format=2, use_consolidated=False)
        for key, what in (("config", "config"), ("scaling", "scaling"),
                          ("dt_s", "time between frames (--dt)")):
            if root.attrs.get(key) != self.attrs.get(key):
                raise InputError(
                    f"{str(self.path)!r} holds results made with another {what}; choose "
                    f"another output, or --force to start it again")
        pair_index = np.asarray(root["pair"][:])
        done = np.asarray(root["done"][:])
        self._slot = {int(p): k for k, p in enumerate(pair_index) if p >= 0}
        self._done = {int(p) for p, d in zip(pair_index, done, strict=True) if d}
        self._check_frames(root)
        new = [p.index for p in self.pairs if p.index not in self._slot]
        if new:  # a wider selection than before: more slots along t
            n0 = pair_index.size
            n = n0 + len(new)
            for name in root.array_keys():
                arr = root[name]
                if arr.attrs.get("_ARRAY_DIMENSIONS", [None])[0] == "t":
                    arr.resize((n, *arr.shape[1:]))
            root["pair"][n0:] = np.asarray(new, np.int64)
            for k, index in enumerate(new):
                self._slot[index] = n0 + k
            zarr.consolidate_metadata(self.path, zarr_format=2)
            root = zarr.open_group(self.path, mode="r+", zarr_format=2, use_consolidated=False)
        self._use(root)

    def _check_frames(self, root) -> None:
        """Refuse (InputError) a store whose pairs done were made of other frames than
        this run's pairs of the same index (another recording of the same names, a file
        changed in place, A and B swapped): they would be skipped as done."""
        mine = [p for p in self.pairs if p.index in self._done]
        if not mine:
            return
        rec: dict = {}

        def recorded(key, k):  # each array read once, and only if needed (a chunk file
            if key not in rec:  # per pair each): names and hashes only off the fast path
                rec[key] = np.asarray(root[key][:]) if key in root else None
            return "" if rec[key] is None else str(rec[key][k])

        fresh = []  # (slot, side, frame) recognised off the fast path
        for p in mine:
            k = self._slot[p.index]
            for side, frame in (("a", p.a), ("b", p.b)):
                path, stamp = recorded(f"path_{side}", k), recorded(f"stamp_{side}", k)
                if path and stamp and path == _resolved(frame) and \
                        frame_stamp(frame.path) == stamp:
                    continue  # the same file, unchanged
                got = [recorded(f"frame_{side}", k), recorded(f"hash_{side}", k), path, stamp]
                why = _frame_differs(frame, *got)
                if why is not None:
                    raise InputError(
                        f"{str(self.path)!r} holds pair {p.index} of other frames: frame "
                        f"{side.upper()} {frame.name} {why}; choose another output, or "
                        f"--force to start it again")
                fresh.append((k, side, frame))
        if fresh:
            self._record_locations(root, fresh)

    def _record_locations(self, root, fresh) -> None:
        """Record where the frames recognised off the fast path (by their hash: a folder
        moved or copied, a file touched; or a store of an older pairs-cl) are now, and
        their stamps, so that the next resume takes the fast path again instead of hashing
        them every time; a store of an older pairs-cl gets the arrays first."""
        import zarr

        missing = [name for name in _LOCATION_ARRAYS if name not in root]
        n = root["pair"].shape[0]
        for name in missing:
            dtype, fill, attrs = _LOCATION_ARRAYS[name]
            root.create_array(name, shape=(n,), chunks=(1,), dtype=dtype, fill_value=fill,
                              attributes={**_dims(("t",)), **attrs})
        if missing:
            zarr.consolidate_metadata(self.path, zarr_format=2)
        for k, side, frame in fresh:
            root[f"path_{side}"][k] = _resolved(frame)
            root[f"stamp_{side}"][k] = frame_stamp(frame.path)

    def _use(self, root) -> None:
        self._root = root
        # the array handles, opened once (each look-up reads metadata from disk)
        self._arrays = {name: root[name] for name in root.array_keys()}

    def todo(self) -> list:
        """The pairs of this run not yet in the store."""
        return [p for p in self.pairs if p.index not in self._done]

    @property
    def done_count(self) -> int:
        """The pairs of this run's selection done, as the store on disk says (the pairs
        that Dask workers wrote through their own ResultStore included)."""
        arrays = getattr(self, "_arrays", {})
        if "done" not in arrays:
            return sum(p.index in self._done for p in self.pairs)
        done = np.asarray(arrays["done"][:])
        slots = (self._slot.get(p.index) for p in self.pairs)
        return sum(bool(done[k]) for k in slots if k is not None)

    # -- creation at the first result ------------------------------------------------
    def _create(self, ds):
        import zarr

        from .fileio import atomic_path

        n = len(self.pairs)
        ny, nx = ds.sizes["y"], ds.sizes["x"]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(self.path) as tmp:
            try:
                self._skeleton(tmp, ds, n, ny, nx)
            except BaseException:  # a folder: atomic_path removes only files
                shutil.rmtree(tmp, ignore_errors=True)
                raise
        self._use(zarr.open_group(self.path, mode="r+", zarr_format=2, use_consolidated=False))
        self._slot = {p.index: k for k, p in enumerate(self.pairs)}

    def _skeleton(self, tmp, ds, n, ny, nx):
        import zarr

        root = zarr.open_group(tmp, mode="w", zarr_format=2)
        for name, var in ds.data_vars.items():
            if var.dims != ("y", "x"):
                continue
            floating = np.issubdtype(var.dtype, np.floating)
            attrs = {k: _jsonable(v) for k, v in var.attrs.items()}
            root.create_array(name, shape=(n, ny, nx), chunks=(1, ny, nx),
                              dtype=var.dtype, fill_value=np.nan if floating else None,
                              attributes={**_dims(("t", "y", "x")), **attrs})
        for name, coord in ds.coords.items():
            if not coord.dims or not set(coord.dims) <= {"x", "y"}:  # x, y, x_mm, X_mm...
                continue
            arr = root.create_array(name, shape=coord.shape, chunks=coord.shape,
                                    dtype=coord.dtype, fill_value=None,
                                    attributes={**_dims(coord.dims),
                                                **{k: _jsonable(v)
                                                   for k, v in coord.attrs.items()}})
            arr[:] = coord.values
        per_pair = {
            "pair": ("i8", None, {"long_name": "index of the pair in the whole sequence"}),
            "frame_a": (f"<U{_NAME_WIDTH}", None, {"long_name": "frame A file"}),
            "frame_b": (f"<U{_NAME_WIDTH}", None, {"long_name": "frame B file"}),
            "hash_a": (f"<U{_HASH_WIDTH}", None, {"long_name": "sha256 of frame A's file"}),
            "hash_b": (f"<U{_HASH_WIDTH}", None, {"long_name": "sha256 of frame B's file"}),
            **_LOCATION_ARRAYS,
            "seconds": ("f8", np.nan, {"units": "s", "long_name": "engine time"}),
            "done": ("u1", None, {"long_name": "1 once the pair is written"}),
            **PAIR_QUALITY,
        }
        for name, (dtype, fill, attrs) in per_pair.items():
            root.create_array(name, shape=(n,), chunks=(1,), dtype=dtype, fill_value=fill,
                              attributes={**_dims(("t",)), **attrs})
        root["pair"][:] = np.asarray([p.index for p in self.pairs], np.int64)
        tcoord = root.create_array("t", shape=(n,), chunks=(max(n, 1),), dtype="i8",
                                   fill_value=None,
                                   attributes={**_dims(("t",)), "units": "1",
                                               "long_name": "position in the store"})
        tcoord[:] = np.arange(n)
        # pair, frame names and hashes are coordinates of t
        coords = " ".join(["pair", "frame_a", "frame_b"] +
                          [c for c in ("x_mm", "y_mm", "X_mm", "Y_mm") if c in ds.coords])
        for name in root.array_keys():  # CF: the auxiliary coordinates of each field
            if root[name].ndim == 3:
                root[name].attrs["coordinates"] = coords
        root.attrs.update({
            "title": STORE_TITLE,
            "Conventions": "CF-1.10",
            "history": f"{_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')}"
                       f" created by pairs-cl",
            **{k: _jsonable(v) for k, v in self.attrs.items()},
            **{k: _jsonable(v) for k, v in ds.attrs.items()
               if k not in self.attrs and k not in ("seconds", "passes_run", "title")
               and k not in PAIR_QUALITY},
        })
        zarr.consolidate_metadata(tmp, zarr_format=2)

    # -- writing -----------------------------------------------------------------------
    def write(self, pair, ds, record: dict | None = None) -> None:
        """Write the result ``ds`` of ``pair`` into its slot; ``done`` last. ``record``:
        :func:`frame_record` of the pair, taken when its frames were read (default: none:
        on resuming, the pair's frames are then recognised by their names alone)."""
        if self._root is None:
            self._create(ds)
        arrays = self._arrays
        k = self._slot[pair.index]
        shape = arrays["u"].shape[1:]
        if (ds.sizes["y"], ds.sizes["x"]) != shape:
            raise InputError(f"pair {pair.index} ({pair.a.name}) gives a {ds.sizes['y']}x"
                             f"{ds.sizes['x']} grid, the store's is {shape[0]}x{shape[1]}: "
                             f"every frame of a sequence needs the same size")
        for name, arr in arrays.items():
            if name in ds.data_vars and arr.ndim == 3:
                arr[k] = ds[name].values.astype(arr.dtype)
        arrays["frame_a"][k] = pair.a.name[:_NAME_WIDTH]
        arrays["frame_b"][k] = pair.b.name[:_NAME_WIDTH]
        for key, value in (record or {}).items():
            if key in arrays:  # (a store of an older pairs-cl: no path_*, stamp_*)
                arrays[key][k] = value
        arrays["seconds"][k] = float(ds.attrs.get("seconds", np.nan))
        for name in PAIR_QUALITY:
            if name in arrays and name in ds.attrs:  # (a store of an older pairs-cl: none)
                arrays[name][k] = ds.attrs[name]
        arrays["done"][k] = 1  # last: the pair is complete
        self._done.add(pair.index)


    def mostly_invalid(self) -> list[tuple[int, str, float]]:
        """(pair index, frame A, share of valid vectors) of the pairs of this run's
        selection that the store holds and the engine found mostly invalid."""
        arrays = getattr(self, "_arrays", {})
        if "mostly_invalid" not in arrays:
            return []
        flag, done = np.asarray(arrays["mostly_invalid"][:]), np.asarray(arrays["done"][:])
        share = np.asarray(arrays["valid_fraction"][:])
        slots = [(p, self._slot.get(p.index)) for p in self.pairs]
        return [(p.index, Path(p.a.name).name, float(share[k])) for p, k in slots
                if k is not None and done[k] and flag[k]]


def remove_store(path) -> None:
    """Remove a store (``--force``): only a folder that is one of ours, or a file."""
    path = Path(path)
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        os.unlink(path)


def open_store(path, *, done_only: bool = True):
    """The store as an xarray Dataset (lazy), by default only the pairs done."""
    import xarray as xr

    if not is_store(path):
        raise InputError(f"{str(path)!r} is not a pairs-cl result store")
    ds = xr.open_zarr(path, consolidated=True)
    ds = ds.set_coords([c for c in ("pair", "frame_a", "frame_b", "hash_a", "hash_b",
                                    "path_a", "path_b", "stamp_a", "stamp_b",
                                    "x_mm", "y_mm", "X_mm", "Y_mm") if c in ds])
    if done_only:
        done = ds["done"].values.astype(bool)
        ds = ds.isel(t=np.flatnonzero(done))
    return ds


def iter_pairs(path):
    """The completed pairs of a store, one Dataset (y, x) in memory at a time, in order."""
    ds = open_store(path)
    for k in range(ds.sizes["t"]):
        yield ds.isel(t=k).load()
