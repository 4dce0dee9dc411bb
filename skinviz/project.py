"""Project files: the mesh reference, the projection, the edited vectors and every parameter.

A project is a JSON document (human-readable, diff-friendly), for example::

    {
      "format": "skinviz-project",
      "version": 1,
      "mesh": {"part": "hand"},                 # or {"path": "meshes/my_arm.ply"}
      "projection": {"kind": "planar", "axis": [0, 0, 1], ...},
      "interpolation": {"method": "inverse_distance", ...},
      "furrows": {"scale": 1.1, ...},
      "shading": {"lighting": "blinn", ...},
      "constraints": [{"vertex": 812, "d1": [..], "d2": [..], "weight": 1.0}, ...]
    }

A relative mesh path is relative to the project file's folder. Missing parameter sections or
fields take their defaults; unknown fields are an error (a typo would otherwise be silently
ignored). Floats are written with Python's shortest round-tripping repr, so save then load gives
back exactly the same project.

Saving is atomic: the document is written to a temporary file in the same folder, flushed and
fsync'ed, then renamed over the target (and the folder fsync'ed), so a crash at any moment leaves
either the previous file or the new one, never a torn mix.
"""
from __future__ import annotations

import dataclasses
import json
import os
import re
import stat
import tempfile
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from skinviz.geometry.fields import Constraint
from skinviz.geometry.mesh import PARTS, Mesh, load_mesh, load_part
from skinviz.params import FurrowParams, InterpolationParams, ParameterError, ProjectionParams, ShadingParams
from skinviz.errors import SkinvizError

FORMAT = "skinviz-project"
VERSION = 1
PRESETS = ("hand", "foot", "arm")


class ProjectError(SkinvizError, ValueError):
    """A project file that cannot be read, with what was wrong and what to do."""


@dataclass(frozen=True, kw_only=True)
class Project:
    """Everything needed to regenerate a result."""

    part: str | None = "hand"
    mesh_path: str | None = None
    projection: ProjectionParams = field(default_factory=ProjectionParams)
    interpolation: InterpolationParams = field(default_factory=InterpolationParams)
    furrows: FurrowParams = field(default_factory=FurrowParams)
    shading: ShadingParams = field(default_factory=ShadingParams)
    constraints: tuple[Constraint, ...] = ()
    base_dir: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if (self.part is None) == (self.mesh_path is None):
            raise ProjectError("a project names exactly one of a bundled part or a mesh path")
        if self.part is not None and self.part not in PARTS:
            raise ProjectError(f"unknown body part {self.part!r}; bundled parts are: {', '.join(PARTS)}")
        object.__setattr__(self, "constraints", tuple(self.constraints))

    @property
    def mesh_label(self) -> str:
        return self.part if self.part is not None else str(self.mesh_path)

    def resolved_mesh_path(self) -> Path:
        p = Path(self.mesh_path)  # type: ignore[arg-type]
        return p if p.is_absolute() or self.base_dir is None else Path(self.base_dir) / p

    def load_mesh(self) -> Mesh:
        return load_part(self.part) if self.part is not None else load_mesh(self.resolved_mesh_path())

    def replace(self, **changes: Any) -> "Project":
        return dataclasses.replace(self, **changes)

    # -- (de)serialisation ------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "mesh": {"part": self.part} if self.part is not None else {"path": self.mesh_path},
            "projection": _params_dict(self.projection),
            "interpolation": _params_dict(self.interpolation),
            "furrows": _params_dict(self.furrows),
            "shading": _params_dict(self.shading),
            "constraints": [
                {"vertex": c.vertex, "d1": list(c.d1), "d2": list(c.d2), "weight": c.weight} for c in self.constraints
            ],
        }

    @classmethod
    def from_dict(cls, doc: Any, *, source: str = "project", base_dir: str | None = None) -> "Project":
        if not isinstance(doc, dict):
            raise ProjectError(f"{source}: not a skinviz project (the document is not a JSON object)")
        if doc.get("format") != FORMAT:
            raise ProjectError(f"{source}: not a skinviz project (format is {doc.get('format')!r}, expected {FORMAT!r})")
        version = doc.get("version")
        if not isinstance(version, int) or isinstance(version, bool):
            raise ProjectError(f"{source}: the project has no valid version number ({version!r})")
        if version > VERSION:
            raise ProjectError(
                f"{source}: written by a newer skinviz (project version {version}; this skinviz reads up to"
                f" {VERSION}). Upgrade skinviz to open it"
            )
        if version < 1:
            raise ProjectError(f"{source}: unknown project version {version}")
        known = {"format", "version", "mesh", "projection", "interpolation", "furrows", "shading", "constraints"}
        extra = sorted(set(doc) - known)
        if extra:
            raise ProjectError(f"{source}: unknown sections {', '.join(extra)}")
        try:
            mesh = doc.get("mesh", {})
            if not isinstance(mesh, dict) or set(mesh) not in ({"part"}, {"path"}):
                raise ProjectError(f"{source}: 'mesh' must be {{\"part\": NAME}} or {{\"path\": FILE}}, got {mesh!r}")
            cons = doc.get("constraints", [])
            if not isinstance(cons, list):
                raise ProjectError(f"{source}: 'constraints' must be a list")
            constraints = []
            for k, c in enumerate(cons):
                if not isinstance(c, dict) or not {"vertex", "d1", "d2"} <= set(c) <= {"vertex", "d1", "d2", "weight"}:
                    raise ProjectError(f"{source}: constraint {k} must have vertex, d1, d2 and optionally weight: {c!r}")
                constraints.append(Constraint(vertex=c["vertex"], d1=tuple(c["d1"]), d2=tuple(c["d2"]),
                                              weight=c.get("weight", 1.0)))
            return cls(
                part=mesh.get("part"), mesh_path=mesh.get("path"),
                projection=_params_from(ProjectionParams, doc.get("projection", {}), source, "projection"),
                interpolation=_params_from(InterpolationParams, doc.get("interpolation", {}), source, "interpolation"),
                furrows=_params_from(FurrowParams, doc.get("furrows", {}), source, "furrows"),
                shading=_params_from(ShadingParams, doc.get("shading", {}), source, "shading"),
                constraints=tuple(constraints), base_dir=base_dir,
            )
        except ParameterError as exc:
            raise ProjectError(f"{source}: {exc}") from exc
        except TypeError as exc:
            raise ProjectError(f"{source}: malformed value ({exc})") from exc


def _params_dict(p) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(p).items()}


def _params_from(cls, d: Any, source: str, section: str):
    if not isinstance(d, dict):
        raise ProjectError(f"{source}: section {section!r} must be an object, got {type(d).__name__}")
    names = {f.name: f for f in dataclasses.fields(cls)}
    extra = sorted(set(d) - set(names))
    if extra:
        raise ProjectError(f"{source}: unknown {section} parameters {', '.join(extra)}; known: {', '.join(sorted(names))}")
    vals = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    return cls(**vals)


def load_project(path: str | Path) -> Project:
    """Read a project file; :class:`ProjectError` says what is wrong with a bad one."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProjectError(f"{path}: no such project file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProjectError(f"{path}: cannot read the project file ({exc})") from exc
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ProjectError(f"{path}: corrupt project file, not valid JSON (line {exc.lineno}, column {exc.colno}:"
                           f" {exc.msg})") from exc
    return Project.from_dict(doc, source=str(path), base_dir=str(path.resolve().parent))


def dumps_project(project: Project) -> str:
    """The project as JSON text, with short lists of numbers kept on one line."""
    text = json.dumps(project.to_dict(), indent=2)
    return re.sub(r"\[\s+([^\[\]{}]*?)\s+\]", lambda m: "[" + re.sub(r"\s*\n\s*", " ", m.group(1)) + "]", text) + "\n"


def save_project(project: Project, path: str | Path) -> Path:
    """Write ``project`` to ``path`` atomically (temporary file, fsync, rename, fsync folder)."""
    path = Path(path)
    data = dumps_project(project).encode("utf-8")
    atomic_write_bytes(path, data)
    return path


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Replace ``path`` with ``data`` so that readers see the old or the new content, never a mix."""
    path = Path(path)
    folder = path.resolve().parent
    folder.mkdir(parents=True, exist_ok=True)
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    dfd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)
    _remove_stale_temporaries(folder, path.name)


def _remove_stale_temporaries(folder: Path, name: str, age_s: float = 600.0) -> None:
    """Remove temporaries of ``name`` left by saves that were killed mid-write (older than
    ``age_s``, so that a save running in another process at this moment is never touched)."""
    import time

    now = time.time()
    for tmp in folder.glob(f".{name}.*.tmp"):
        try:
            if now - tmp.stat().st_mtime > age_s:
                tmp.unlink()
        except OSError:
            pass


def preset_path(name: str) -> Path:
    return Path(str(resources.files("skinviz.data") / "presets" / f"{name}.json"))


def load_preset(name: str) -> Project:
    """The bundled preset project of a part (hand, foot, arm)."""
    if name not in PRESETS:
        raise ProjectError(f"no preset project for {name!r}; presets: {', '.join(PRESETS)}")
    return load_project(preset_path(name))


def open_target(target: str | Path) -> Project:
    """A project from a command-line target: a preset or part name, a project file, or a mesh file.

    A part with a preset gives the preset; another bundled part gives a project with default
    parameters and no edits; a mesh file gives the same for that mesh.
    """
    from skinviz.geometry.mesh import MESH_SUFFIXES

    t = str(target)
    if t in PRESETS:
        return load_preset(t)
    if t in PARTS:
        return Project(part=t)
    p = Path(t)
    if p.suffix.lower() in MESH_SUFFIXES:
        return Project(part=None, mesh_path=str(p.resolve()))
    if p.suffix.lower() == ".json" or p.exists():
        return load_project(p)
    raise ProjectError(
        f"{t!r} is neither a bundled part ({', '.join(PARTS)}), a project file (.json) nor a mesh file"
        f" ({', '.join(MESH_SUFFIXES)})"
    )
