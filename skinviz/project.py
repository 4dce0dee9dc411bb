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
fields take their defaults (except ``interpolation.method``: a file that names none is read as
``inverse_distance``, what it meant when it was written); unknown fields are an error (a typo would otherwise be silently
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
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from skinviz.errors import SkinvizError
from skinviz.files import kind_of_file, read_input_file
from skinviz.geometry.fields import Constraint
from skinviz.geometry.mesh import PARTS, Mesh, load_mesh, load_part
from skinviz.numbers import is_number, loads_json
from skinviz.params import (
    FurrowParams,
    InterpolationParams,
    MeshParams,
    ParameterError,
    ProjectionParams,
    ShadingParams,
)

FORMAT = "skinviz-project"
VERSION = 1
#: Bundled preset projects: one per part with a layout (named as the part), and the skin
#: calibrations of the forearm (:mod:`skinviz.presets`).
PRESETS = ("hand", "foot", "arm", "forearm-adult", "forearm-child")


class ProjectError(SkinvizError, ValueError):
    """A project file that cannot be read, with what was wrong and what to do."""


@dataclass(frozen=True, kw_only=True)
class Project:
    """Everything needed to regenerate a result."""

    part: str | None = "hand"
    mesh_path: str | None = None
    mesh: MeshParams = field(default_factory=MeshParams)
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
        if self.part is not None and self.mesh != MeshParams():
            raise ProjectError(f"the bundled part {self.part!r} is in millimetres; mesh units apply to mesh files only"
                               f" (got mesh.units = {self.mesh.units!r})")

    @property
    def mesh_label(self) -> str:
        return self.part if self.part is not None else str(self.mesh_path)

    def resolved_mesh_path(self) -> Path:
        p = Path(self.mesh_path)  # type: ignore[arg-type]
        return p if p.is_absolute() or self.base_dir is None else Path(self.base_dir) / p

    def load_mesh(self) -> Mesh:
        if self.part is not None:
            return load_part(self.part)
        return load_mesh(self.resolved_mesh_path(), self.mesh.mm_per_unit)

    def replace(self, **changes: Any) -> "Project":
        return dataclasses.replace(self, **changes)

    # -- (de)serialisation ------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "mesh": {"part": self.part} if self.part is not None else
                    {"path": self.mesh_path, **{k: v for k, v in _params_dict(self.mesh).items()
                                                if v != getattr(MeshParams(), k)}},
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
            mesh = _mesh_section(doc.get("mesh", {}), source)
            cons = doc.get("constraints", [])
            if not isinstance(cons, list):
                raise ProjectError(f"{source}: 'constraints' must be a list")
            constraints = []
            for k, c in enumerate(cons):
                if not isinstance(c, dict) or not {"vertex", "d1", "d2"} <= set(c) <= {"vertex", "d1", "d2", "weight"}:
                    raise ProjectError(f"{source}: constraint {k} must have vertex, d1, d2 and optionally weight: {c!r}")
                for name in ("d1", "d2"):
                    if not isinstance(c[name], list):
                        raise ProjectError(f"{source}: constraint {k}: {name!r} must be a list of three numbers,"
                                           f" got {_short(c[name])}")
                constraints.append(Constraint(vertex=c["vertex"], d1=tuple(c["d1"]), d2=tuple(c["d2"]),
                                              weight=c.get("weight", 1.0)))
            return cls(
                part=mesh.get("part"), mesh_path=mesh.get("path"),
                mesh=_params_from(MeshParams, {k: v for k, v in mesh.items() if k not in ("part", "path")}, source,
                                  "mesh"),
                projection=_params_from(ProjectionParams, doc.get("projection", {}), source, "projection"),
                interpolation=_params_from(InterpolationParams, _interpolation_section(doc.get("interpolation", {})),
                                           source, "interpolation"),
                furrows=_params_from(FurrowParams, doc.get("furrows", {}), source, "furrows"),
                shading=_params_from(ShadingParams, doc.get("shading", {}), source, "shading"),
                constraints=tuple(constraints), base_dir=base_dir,
            )
        except ParameterError as exc:
            raise ProjectError(f"{source}: {exc}") from exc
        except TypeError as exc:
            raise ProjectError(f"{source}: malformed value ({exc})") from exc


def _interpolation_section(d: Any) -> Any:
    """A file that names no interpolation method was written when inverse distance was the
    default, so it keeps that meaning (new projects default to ``transport``)."""
    if isinstance(d, dict) and "method" not in d:
        return {**d, "method": "inverse_distance"}
    return d


def _short(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters, for messages about huge or deep values."""
    try:
        text = repr(value)
    except RecursionError:
        text = f"a deeply nested {type(value).__name__}"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _mesh_section(mesh: Any, source: str) -> dict[str, Any]:
    """The ``mesh`` section checked: ``{"part": NAME}`` or ``{"path": FILE}`` with a non-empty string
    (a path may add ``units`` and ``unit_mm``, :class:`~skinviz.params.MeshParams`)."""
    units = {"units", "unit_mm"}
    if not isinstance(mesh, dict) or (set(mesh) != {"part"} and not ({"path"} <= set(mesh) <= {"path"} | units)):
        raise ProjectError(f"{source}: 'mesh' must be {{\"part\": NAME}} or {{\"path\": FILE}} (with optional"
                           f" \"units\" and \"unit_mm\"), got {_short(mesh)}")
    key = "part" if "part" in mesh else "path"
    value = mesh[key]
    if not isinstance(value, str) or not value.strip():
        raise ProjectError(f"{source}: mesh.{key} must be a non-empty string (a {'part name' if key == 'part' else 'file name'}),"
                           f" got {_short(value)}")
    return mesh


def _check_field_type(cls, name: str, value: Any, source: str, section: str) -> None:
    """Refuse a value whose JSON type cannot be the field's (the classes check ranges and choices)."""
    default = next(f.default for f in dataclasses.fields(cls) if f.name == name)
    if isinstance(default, tuple):
        ok = isinstance(value, list)
        want = f"a list of {len(default)} numbers"
    elif isinstance(default, bool):
        ok = isinstance(value, bool) or isinstance(value, str)  # the classes read "true"/"false" too
        want = "true or false"
    elif isinstance(default, str):
        ok, want = isinstance(value, str), "a string"
    elif isinstance(default, (int, float)):
        ok, want = is_number(value), "a number"
    else:
        return
    if not ok:
        raise ProjectError(f"{source}: {section}.{name} must be {want}, got {_short(value)}")


def _params_dict(p) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(p).items()}


def _params_from(cls, d: Any, source: str, section: str):
    if not isinstance(d, dict):
        raise ProjectError(f"{source}: section {section!r} must be an object, got {type(d).__name__}")
    names = {f.name: f for f in dataclasses.fields(cls)}
    extra = sorted(set(d) - set(names))
    if extra:
        raise ProjectError(f"{source}: unknown {section} parameters {', '.join(extra)}; known: {', '.join(sorted(names))}")
    for k, v in d.items():
        _check_field_type(cls, k, v, source, section)
    vals = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    return cls(**vals)


#: Largest project file read (a project with 100,000 edited vertices is about 15 MB).
MAX_PROJECT_BYTES = 64 * 2**20


def load_project(path: str | Path) -> Project:
    """Read a project file; :class:`ProjectError` says what is wrong with a bad one.

    At most :data:`MAX_PROJECT_BYTES` are read (a link to ``/dev/zero`` or a pipe is refused at
    that size, not read until memory runs out); FIFOs and devices are read, folders refused.
    """
    path = Path(path)
    data = read_input_file(path, what="project file", error=ProjectError, limit=MAX_PROJECT_BYTES,
                           regular_only=False)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProjectError(f"{path}: not a project file: byte {exc.start} is not UTF-8 text") from None
    try:
        doc = loads_json(text)
    except json.JSONDecodeError as exc:
        hint = "" if path.suffix.lower() == ".json" else "; a mesh file must be named with its format's suffix"
        raise ProjectError(f"{path}: corrupt project file, not valid JSON (line {exc.lineno}, column {exc.colno}:"
                           f" {exc.msg}){hint}") from exc
    except RecursionError:
        raise ProjectError(f"{path}: corrupt project file: its JSON is nested too deeply to be a project") from None
    return Project.from_dict(doc, source=str(path), base_dir=str(path.resolve().parent))


def dumps_project(project: Project) -> str:
    """The project as JSON text, with short lists of numbers kept on one line."""
    text = json.dumps(project.to_dict(), indent=2)
    return re.sub(r"\[\s+([^\[\]{}]*?)\s+\]", lambda m: "[" + re.sub(r"\s*\n\s*", " ", m.group(1)) + "]", text) + "\n"


def save_project(project: Project, path: str | Path, *, check: bool = True) -> Path:
    """Write ``project`` to ``path`` atomically (temporary file, fsync, rename, fsync folder).

    A relative mesh path is rewritten relative to the new file's folder when the project came from
    another folder (``base_dir``), so that the file opens where it is written. With ``check`` (the
    default), :func:`check_project` first verifies that the mesh loads and that every edited
    vertex exists: a project that would not open is refused and nothing is written. A symbolic
    link at ``path`` is kept and its target written; a folder is refused.
    """
    path = Path(path)
    atomic_write_bytes(path, project_bytes(project, path, check=check))
    return path


def project_bytes(project: Project, path: str | Path, *, check: bool = True) -> bytes:
    """What :func:`save_project` writes to ``path`` (checked the same way), for writing it with
    other files (a generate's folder)."""
    target = _write_target(Path(path))
    project = _rebase_mesh_path(project, target.parent)
    if check:  # the mesh as the written file will find it (its folder may not exist yet: no "x/..")
        seen = project if project.mesh_path is None else project.replace(
            mesh_path=os.path.abspath(os.path.join(target.parent, project.mesh_path)))
        check_project(seen)
    return dumps_project(project).encode("utf-8")


def _write_target(path: Path) -> Path:
    """The file that saving to ``path`` replaces (a symbolic link's target), or :class:`ProjectError`
    when ``path`` is a folder or another kind of file that cannot be replaced."""
    real = Path(os.path.realpath(path))
    try:
        mode = os.stat(real).st_mode
    except OSError:
        return real
    if not stat.S_ISREG(mode):
        hint = f"; give a file name, e.g. {path / 'project.json'}" if stat.S_ISDIR(mode) else ""
        raise ProjectError(f"{path}: cannot save a project onto {kind_of_file(mode)}{hint}")
    return real


def _rebase_mesh_path(project: Project, folder: Path) -> Project:
    """``project`` with a relative ``mesh_path`` made relative to ``folder`` (from ``base_dir``)."""
    if project.mesh_path is None or Path(project.mesh_path).is_absolute() or project.base_dir is None:
        return project
    if Path(project.base_dir).resolve() == folder.resolve():
        return project
    mesh = Path(project.base_dir) / project.mesh_path
    try:
        rel = os.path.relpath(os.path.abspath(mesh), folder)
    except ValueError:  # another drive (Windows): keep it absolute
        rel = os.path.abspath(mesh)
    return project.replace(mesh_path=rel)


def check_project(project: Project) -> Mesh:
    """The project's mesh, after checking that it loads and that every edited vertex is in it.

    Raises
    ------
    ProjectError
        The mesh file is missing or bad, an edited vertex is past the mesh's vertex count or
        edited twice.
    """
    from skinviz.geometry.mesh import MeshError

    try:
        mesh = _cached_mesh(project)
    except MeshError as exc:
        raise ProjectError(f"the project's mesh cannot be loaded: {exc}") from None
    from skinviz.geometry.fields import check_constraints

    try:
        check_constraints(mesh, project.constraints)
    except ParameterError as exc:
        raise ProjectError(f"an edited vector does not fit the mesh {project.mesh_label}: {exc}") from None
    return mesh


_MESH_CACHE: dict[tuple, Mesh] = {}


def _cached_mesh(project: Project) -> Mesh:
    """``project.load_mesh()``, kept for the last few (file, size, mtime): saving in a loop (the app,
    presets) checks the mesh once."""
    if project.part is not None:
        key: tuple = ("part", project.part)
    else:
        p = project.resolved_mesh_path()
        try:
            st = os.stat(p)
            key = ("path", os.path.realpath(p), st.st_size, st.st_mtime_ns)
        except OSError:
            return project.load_mesh()  # raises the reader's message
    mesh = _MESH_CACHE.get(key)
    if mesh is None:
        import warnings

        with warnings.catch_warnings():  # a repaired mesh warns when it is opened, not when it is saved
            warnings.simplefilter("ignore")
            mesh = project.load_mesh()
        if len(_MESH_CACHE) >= 4:
            _MESH_CACHE.pop(next(iter(_MESH_CACHE)))
        _MESH_CACHE[key] = mesh
    return mesh


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Replace ``path`` with ``data`` so that readers see the old or the new content, never a mix
    (:func:`skinviz.atomic.atomic_write_bytes`; an existing file keeps its permission bits).

    A symbolic link at ``path`` stays a link: its target is replaced, with the temporary file made
    next to the target (a rename cannot cross file systems).
    """
    from skinviz.atomic import atomic_write_bytes as write

    path = Path(os.path.realpath(path))
    write(path, data, keep_mode=True)
    _remove_stale_temporaries(path.parent, path.name)


def _remove_stale_temporaries(folder: Path, name: str, age_s: float = 600.0) -> None:
    """Remove temporaries of ``name`` in the older ``.<name>.*.tmp`` pattern left by saves that
    were killed mid-write (older than ``age_s``, so that a save running in another process at this
    moment is never touched)."""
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
    """A bundled preset project (:data:`PRESETS`)."""
    if name not in PRESETS:
        raise ProjectError(f"no preset project for {name!r}; presets: {', '.join(PRESETS)}")
    return load_project(preset_path(name))


def open_target(target: str | Path) -> Project:
    """A project from a command-line target: a preset or part name, a project file, or a mesh file.

    A part with a preset gives the preset; another bundled part gives a project with default
    parameters on the chart atlas (as the presets) and no edits; a mesh file (by its suffix, or for a symbolic link its target's) gives
    the same for that mesh, whose path is kept as given, made absolute but not resolved. A file
    with no suffix (``/dev/fd/63`` of a shell's ``<(...)``) is read as a project; a file with
    another suffix only when its text starts with ``{``, else the error lists the suffixes.
    """
    from skinviz.geometry.mesh import MESH_SUFFIXES

    t = str(target)
    if "\0" in t or not t.strip():
        raise ProjectError(f"{t!r}: not a part, preset or file name (empty, or with a NUL byte)")
    if t in PRESETS:
        return load_preset(t)
    if t in PARTS:
        return Project(part=t, projection=ProjectionParams(kind="atlas"))
    p = Path(t)
    suffix = p.suffix.lower()
    if suffix in MESH_SUFFIXES or (suffix != ".json" and p.is_symlink()
                                   and Path(os.path.realpath(p)).suffix.lower() in MESH_SUFFIXES):
        return Project(part=None, mesh_path=os.path.abspath(p))
    if suffix == ".json" or (p.exists() and (not suffix or _looks_like_json(p))):
        return load_project(p)
    if p.exists() or p.is_symlink():
        raise ProjectError(f"{t}: unsupported file type {suffix!r}: give a project file (.json) or a mesh file"
                           f" ({', '.join(MESH_SUFFIXES)})")
    raise ProjectError(
        f"{t!r} is neither a bundled part ({', '.join(PARTS)}), a project file (.json) nor a mesh file"
        f" ({', '.join(MESH_SUFFIXES)})"
    )


def _looks_like_json(path: Path) -> bool:
    """Whether a regular file's first non-blank byte is ``{`` (a project saved under another name)."""
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return False
        with open(path, "rb") as fh:
            return fh.read(4096).lstrip()[:1] == b"{"
    except OSError:
        return False
