"""The project model: a plain, versioned JSON file holding every process's full configuration.

A project is a list of processes run in order.  Each process has a ``kind``:

``background``
    the historical minimum (or mean) of the frames of its input, written as two images
    (frame A, frame B) that later PIV processes may subtract;
``piv``
    two-component PIV; its ``config`` is ``PIVConfig.to_dict()`` (the same serialisation
    as ``pairs-cl piv --config``), never a second schema;
``calibration``
    a CalVi calibration: its target images, clicks and options (:mod:`.calvi_session`);
    run from the queue, it writes the camera model file;
``stereo``
    stereo PIV: camera 1's frames in ``input``, camera 2's and the calibration in
    ``options`` (:mod:`.stereo`), the 2C configuration of each camera's run in ``config``;
    run as the daemon's stereo job.

Paths are stored relative to the project file's folder (``/`` separators), so a project
folder that is moved or copied still loads and reruns.  The file is written atomically.

>>> proj = Project.new("jet")                                   # doctest: +SKIP
>>> proc = proj.add_process("piv", name="PIV 1")                 # doctest: +SKIP
>>> proj.save("jet.pairs.json")                                  # doctest: +SKIP
"""

from __future__ import annotations

import copy
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pairs_cl.checks import positive_number
from pairs_cl.config import PIVConfig
from pairs_cl.errors import ConfigError
from pairs_cl.fileio import atomic_write_text
from pairs_cl.presets import preset

from .inputs import InputSpec, loaded_path, stored_path

__all__ = ["PROJECT_FORMAT", "PROJECT_VERSION", "PROCESS_KINDS", "Process", "Project",
           "OutputSpec", "Workspace"]

PROJECT_FORMAT = "pairs-cl-project"
PROJECT_VERSION = 1
PROCESS_KINDS = ("background", "piv", "calibration", "stereo")
_PIV_KINDS = ("piv", "stereo")  # kinds with a PIVConfig
_KIND_NAMES = {"background": "Minimum background", "piv": "2C PIV",
               "calibration": "Calibration", "stereo": "Stereo PIV"}


@dataclass
class OutputSpec:
    """Where and how a process writes its results.

    Parameters
    ----------
    folder : str
        Output folder (relative to the project folder when stored).
    px_per_mm : float, optional
        Physical scale of the images; with ``dt_s`` the plots show mm and m/s.
    dt_s : float, optional
        Time between frame A and frame B, in s.
    """

    folder: str = "results"
    px_per_mm: float | None = None
    dt_s: float | None = None

    def __post_init__(self):
        for name in ("px_per_mm", "dt_s"):
            value = getattr(self, name)
            if value is None or value == "":
                setattr(self, name, None)
                continue
            setattr(self, name, positive_number(value, f"output {name}"))

    def to_dict(self) -> dict[str, Any]:
        return {"folder": self.folder, "px_per_mm": self.px_per_mm, "dt_s": self.dt_s}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> OutputSpec:
        known = {"folder", "px_per_mm", "dt_s"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"output has no field(s) {', '.join(unknown)}; known: "
                              f"{', '.join(sorted(known))}")
        return cls(**data)


@dataclass
class Process:
    """One process of a project (see the module docstring for the kinds)."""

    name: str
    kind: str = "piv"
    enabled: bool = True
    input: InputSpec = field(default_factory=InputSpec)
    output: OutputSpec = field(default_factory=OutputSpec)
    preset: str | None = "fast"
    level: str = "simple"
    config: dict[str, Any] = field(default_factory=lambda: preset("fast").to_dict())
    background: str | None = None  # name of a background process whose images to subtract
    options: dict[str, Any] = field(default_factory=dict)  # background / calibration options

    def __post_init__(self):
        if self.kind not in PROCESS_KINDS:
            raise ConfigError(f"process kind must be one of {', '.join(PROCESS_KINDS)}; "
                              f"got {self.kind!r}")
        if not isinstance(self.name, str) or not self.name.strip():
            raise ConfigError(f"a process needs a name; got {self.name!r}")
        if self.level not in ("simple", "advanced", "expert"):
            raise ConfigError(f"process level must be simple, advanced or expert; got "
                              f"{self.level!r}")
        if self.kind in _PIV_KINDS:
            # the engine's own validation: refuse here what the daemon would refuse later
            self.config = PIVConfig.from_dict(self.config).to_dict()
        if self.kind == "stereo":
            from .stereo import check_options

            self.options = check_options(self.options)

    @property
    def kind_name(self) -> str:
        return _KIND_NAMES[self.kind]

    def read_locations(self) -> tuple[list[str], list[str]]:
        """What the process reads: (folders, files) - its input folder and a stereo
        process's camera 2 folder; a stereo process's calibration file; a calibration
        process's target images (the daemon detects them: its allowed folders)."""
        folders = [self.input.folder] if self.input.folder else []
        files = []
        if self.kind == "stereo":
            cam2 = self.options.get("input2", {}).get("folder")
            folders += [cam2] if cam2 else []
            files += [self.options["calibration"]] if self.options.get("calibration") else []
        if self.kind == "calibration":
            files += [d["path"] for d in self.options.get("images", [])
                      if isinstance(d, dict) and isinstance(d.get("path"), str)]
        return folders, files

    def piv_config(self) -> PIVConfig:
        return PIVConfig.from_dict(self.config)

    def to_dict(self, base: Path | None = None) -> dict[str, Any]:
        d = {"name": self.name, "kind": self.kind, "enabled": self.enabled,
             "input": self.input.to_dict(base), "output": _output_dict(self.output, base)}
        if self.kind in _PIV_KINDS:
            d.update(preset=self.preset, level=self.level, config=copy.deepcopy(self.config),
                     background=self.background)
        if self.options:
            d["options"] = _options_paths(self.kind, copy.deepcopy(self.options), base,
                                          relative=True)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any], base: Path | None = None) -> Process:
        if not isinstance(data, dict):
            raise ConfigError(f"a process must be a JSON object; got {type(data).__name__}")
        data = dict(data)
        known = {"name", "kind", "enabled", "input", "output", "preset", "level", "config",
                 "background", "options"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"process {data.get('name')!r} has no field(s) "
                              f"{', '.join(unknown)}; known: {', '.join(sorted(known))}")
        name = data.get("name", "")
        try:
            data["input"] = InputSpec.from_dict(data.get("input", {}), base)
            out = dict(data.get("output", {}))
            if "folder" in out and base is not None:  # empty: the project folder
                out["folder"] = loaded_path(out["folder"] or ".", base)
            data["output"] = OutputSpec.from_dict(out)
            if isinstance(data.get("options"), dict):
                data["options"] = _options_paths(str(data.get("kind")), data["options"], base,
                                                 relative=False)
            return cls(**data)
        except ConfigError as exc:
            raise ConfigError(f"process {name!r}: {exc}") from None
        except TypeError as exc:
            raise ConfigError(f"process {name!r}: {exc}") from None

    def copy(self, name: str) -> Process:
        return Process.from_dict({**self.to_dict(), "name": name})


def _options_paths(kind: str, options: dict, base: Path | None, *, relative: bool) -> dict:
    """The paths inside a calibration's or a stereo process's options, relative to the
    project folder in the file, absolute in memory."""
    if base is None:
        return options
    if kind == "calibration":
        from .calvi_session import options_paths
    elif kind == "stereo":
        from .stereo import options_paths
    else:
        return options
    return options_paths(options, base, relative=relative)


def _output_dict(out: OutputSpec, base: Path | None) -> dict[str, Any]:
    d = out.to_dict()
    d["folder"] = stored_path(out.folder, base)
    return d


class Project:
    """A named list of processes, stored as one JSON file."""

    def __init__(self, name: str, processes: list[Process] | None = None,
                 path: Path | None = None):
        self.name = name
        self.processes: list[Process] = list(processes or [])
        self.path = Path(path) if path is not None else None
        self.saved_text: str | None = None  # what the file holds (for the 'modified' mark)

    @classmethod
    def new(cls, name: str = "Project") -> Project:
        return cls(name)

    # -- processes -----------------------------------------------------------------------
    def process(self, name: str) -> Process:
        for p in self.processes:
            if p.name == name:
                return p
        raise ConfigError(f"project {self.name!r} has no process {name!r}; it has: "
                          f"{', '.join(p.name for p in self.processes) or 'none'}")

    def _unique(self, base: str) -> str:
        names = {p.name for p in self.processes}
        if base not in names:
            return base
        i = 2
        while f"{base} ({i})" in names:
            i += 1
        return f"{base} ({i})"

    def add_process(self, kind: str = "piv", name: str | None = None, **fields) -> Process:
        if kind not in PROCESS_KINDS:
            raise ConfigError(f"process kind must be one of {', '.join(PROCESS_KINDS)}; "
                              f"got {kind!r}")
        proc = Process(name=self._unique(name or _KIND_NAMES[kind]), kind=kind, **fields)
        self.processes.append(proc)
        return proc

    def copy_process(self, name: str) -> Process:
        src = self.process(name)
        proc = src.copy(self._unique(f"{src.name} copy"))
        self.processes.insert(self.processes.index(src) + 1, proc)
        return proc

    def rename_process(self, old: str, new: str) -> None:
        proc = self.process(old)
        new = new.strip()
        if not new:
            raise ConfigError("a process needs a name; got an empty one")
        if new != old and any(p.name == new for p in self.processes):
            raise ConfigError(f"project {self.name!r} already has a process {new!r}")
        proc.name = new
        for p in self.processes:
            if p.background == old:
                p.background = new

    def remove_process(self, name: str) -> None:
        self.processes.remove(self.process(name))

    def set_enabled(self, name: str, enabled: bool) -> None:
        self.process(name).enabled = bool(enabled)

    def move_process(self, name: str, offset: int) -> None:
        proc = self.process(name)
        i = self.processes.index(proc)
        j = max(0, min(len(self.processes) - 1, i + offset))
        self.processes.insert(j, self.processes.pop(i))

    # -- files --------------------------------------------------------------------------
    @property
    def folder(self) -> Path | None:
        return self.path.parent if self.path is not None else None

    def to_dict(self, base: Path | None = None) -> dict[str, Any]:
        return {"format": PROJECT_FORMAT, "version": PROJECT_VERSION, "name": self.name,
                "processes": [p.to_dict(base) for p in self.processes]}

    def to_json(self, base: Path | None = None) -> str:
        return json.dumps(self.to_dict(base), indent=2) + "\n"

    def save(self, path: str | os.PathLike | None = None) -> Path:
        """Write the project (atomically) to ``path`` (default: where it was loaded)."""
        if path is not None:
            self.path = Path(path).absolute()
        if self.path is None:
            raise ConfigError(f"project {self.name!r} has no file yet; give a path (Save as)")
        text = self.to_json(self.path.parent)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.path, text)
        self.saved_text = text
        return self.path

    @property
    def modified(self) -> bool:
        base = self.folder
        return self.saved_text is None or self.to_json(base) != self.saved_text

    @classmethod
    def from_dict(cls, data: Any, base: Path | None = None, *, where: str = "project"
                  ) -> Project:
        if not isinstance(data, dict) or data.get("format") != PROJECT_FORMAT:
            raise ConfigError(f"{where} is not a pairs-cl project (no \"format\": "
                              f"\"{PROJECT_FORMAT}\")")
        version = data.get("version")
        if not isinstance(version, int) or version > PROJECT_VERSION or version < 1:
            raise ConfigError(f"{where} has project version {version!r}; this pairs-cl reads "
                              f"versions 1 to {PROJECT_VERSION} (update pairs-cl)")
        procs = data.get("processes", [])
        if not isinstance(procs, list):
            raise ConfigError(f"{where}: 'processes' must be a list")
        processes = [Process.from_dict(p, base) for p in procs]
        names = [p.name for p in processes]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ConfigError(f"{where}: two processes named {sorted(dup)[0]!r}")
        return cls(str(data.get("name", "Project")), processes)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Project:
        """Read a project file; a ConfigError saying what is wrong and where otherwise."""
        path = Path(path).expanduser().absolute()
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ConfigError(f"no project file {str(path)!r}") from None
        except OSError as exc:
            raise ConfigError(f"cannot read project file {str(path)!r}: {exc}") from None
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise ConfigError(f"project file {str(path)!r} is not valid JSON: {exc}") from None
        try:
            proj = cls.from_dict(data, path.parent, where=f"project file {str(path)!r}")
        except ConfigError as exc:
            msg = str(exc)
            if str(path) not in msg:
                msg = f"project file {str(path)!r}: {msg}"
            raise ConfigError(msg) from None
        proj.path = path
        proj.saved_text = proj.to_json(path.parent)
        return proj


class Workspace:
    """The projects open in one window (several at a time) and the current selection."""

    def __init__(self):
        self.projects: list[Project] = []

    def add(self, project: Project) -> Project:
        if project.path is not None:
            for p in self.projects:
                if p.path == project.path:
                    raise ConfigError(f"project file {str(project.path)!r} is already open")
        self.projects.append(project)
        return project

    def open(self, path: str | os.PathLike) -> Project:
        return self.add(Project.load(path))

    def close(self, project: Project) -> None:
        self.projects.remove(project)

    def find(self, name: str) -> Project:
        for p in self.projects:
            if p.name == name:
                return p
        raise ConfigError(f"no open project {name!r}")
