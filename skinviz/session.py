"""The editing model of the desktop application (thesis sec. 5.1), with no Qt and no VTK.

Over 500 lines because it is one class, :class:`Session`, with its undo history and autosave.

A :class:`Session` holds the current :class:`~skinviz.project.Project` (immutable: every edit makes
a new one), the :class:`~skinviz.pipeline.Pipeline` of its mesh, the selected vertex, the undo and
redo stacks (of project snapshots), the dirty flag, the view state of the panel (display mode,
*Only edited*, light direction) and the autosave / recovery file.

Observers are plain callables ``callback(event: SessionEvent)``; :meth:`Session.subscribe` adds
one. Every public mutator emits exactly one event (none when nothing changed), whose ``sections``
name what changed, so that the Qt layer updates only what it must:

======================  ====================================================================
section                 changed
======================  ====================================================================
``mesh``                a new mesh (Read, Open, Recover): rebuild everything
``constraints``         edited vectors or weights (re-interpolate, regenerate)
``interpolation``       the interpolation method (re-interpolate, regenerate)
``projection``          the texture mapping or resolution (new texture space, regenerate)
``furrows``             wrinkle parameters (generate; ``noise``/``bump`` only: remake)
``shading``             the skin material (uniforms only)
``selection``           the selected vertex
``view``                display mode, *Only edited* or light (not saved, not undoable)
``file``                the project path or the dirty flag (Save, Save as)
======================  ====================================================================

Undo groups: consecutive edits with the same ``group`` key (a drag of one vector, the moves of one
slider) make one undo step; :meth:`Session.seal` ends the group (the Qt layer calls it on mouse or
slider release).

Threads: the session lives on the GUI thread. :meth:`Session.solve_fields` is the one method
meant for a worker thread too: it serialises the interpolator (whose distance cache is not
thread-safe) with a lock.

Autosave: :meth:`Session.autosave` writes the project (with the path it belongs to) atomically to
``<autosave_dir>/autosave-<hash>.json``, ``hash`` from the project's path (or ``untitled``);
a clean save, open or close removes it. :func:`find_recovery` / :meth:`Session.recover` bring a
crashed session back. The folder is ``$SKINVIZ_AUTOSAVE_DIR`` or ``~/.cache/skinviz``.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Hashable, Iterable, Sequence

import numpy as np

from skinviz.geometry.fields import Constraint, DirectionFields, constraint_from_tangent
from skinviz.geometry.mesh import MeshError
from skinviz.params import DISPLAY_MODES, MAGNITUDE_RANGE, PROJECT_SECTIONS, WEIGHT_RANGE, ParameterError
from skinviz.pipeline import Pipeline
from skinviz.project import Project, ProjectError, atomic_write_bytes, open_target, save_project

__all__ = [
    "SECTIONS",
    "MODES",
    "SessionEvent",
    "Session",
    "RecoveryInfo",
    "default_autosave_dir",
    "find_recovery",
    "list_recoveries",
]

#: Sections of a :class:`SessionEvent` (see the module docs).
SECTIONS = ("mesh", "constraints", "interpolation", "projection", "furrows", "shading", "selection", "view",
            "file")
#: Display modes of sec. 5.1 (3) (the same names as :data:`skinviz.render.actors.MODES`).
MODES = DISPLAY_MODES
_PROJECT_SECTIONS = ("constraints", *PROJECT_SECTIONS)
AUTOSAVE_FORMAT = "skinviz-autosave"
#: Errors of reading a mesh or a project; the session is unchanged when one is raised.
LOAD_ERRORS = (ProjectError, MeshError, ParameterError, OSError)


@dataclass(frozen=True)
class SessionEvent:
    """What changed: ``sections`` (a subset of :data:`SECTIONS`) and the ``action`` that did it."""

    sections: frozenset[str]
    action: str = ""

    def __contains__(self, section: object) -> bool:
        return section in self.sections


@dataclass(frozen=True)
class RecoveryInfo:
    """An autosave file found on disk: where, for which project path, and when it was written."""

    file: Path
    project_path: Path | None
    saved_at: float


def default_autosave_dir() -> Path:
    """``$SKINVIZ_AUTOSAVE_DIR``, else ``$XDG_CACHE_HOME/skinviz``, else ``~/.cache/skinviz``."""
    env = os.environ.get("SKINVIZ_AUTOSAVE_DIR")
    if env:
        return Path(env)
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "skinviz"


def autosave_file(autosave_dir: str | os.PathLike[str], project_path: str | os.PathLike[str] | None) -> Path:
    """The autosave file of a project path (``None``: an untitled project)."""
    key = str(Path(project_path).resolve()) if project_path is not None else "untitled"
    digest = hashlib.sha1(key.encode("utf-8")).hexdigest()[:16]
    return Path(autosave_dir) / f"autosave-{digest}.json"


def _read_autosave(file: Path) -> tuple[Project, Path | None, float]:
    try:
        doc = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProjectError(f"{file}: unreadable autosave file ({exc})") from exc
    if not isinstance(doc, dict) or doc.get("format") != AUTOSAVE_FORMAT or "project" not in doc:
        raise ProjectError(f"{file}: not a skinviz autosave file")
    base = doc.get("base_dir")
    project = Project.from_dict(doc["project"], source=str(file), base_dir=base)
    path = doc.get("project_path")
    return project, (Path(path) if path else None), float(doc.get("saved_at", 0.0))


def list_recoveries(autosave_dir: str | os.PathLike[str] | None = None) -> list[RecoveryInfo]:
    """Every readable autosave file in ``autosave_dir``, newest first."""
    folder = Path(autosave_dir) if autosave_dir is not None else default_autosave_dir()
    out = []
    for f in sorted(folder.glob("autosave-*.json")):
        try:
            _, path, t = _read_autosave(f)
        except ProjectError:
            continue
        out.append(RecoveryInfo(f, path, t))
    return sorted(out, key=lambda r: -r.saved_at)


def find_recovery(project_path: str | os.PathLike[str] | None,
                  autosave_dir: str | os.PathLike[str] | None = None) -> RecoveryInfo | None:
    """The autosave of ``project_path`` (``None``: untitled) if there is one newer than the file."""
    folder = Path(autosave_dir) if autosave_dir is not None else default_autosave_dir()
    f = autosave_file(folder, project_path)
    if not f.exists():
        return None
    try:
        _, path, t = _read_autosave(f)
    except ProjectError:
        return None
    if project_path is not None:
        try:
            if os.stat(project_path).st_mtime > t:
                return None  # saved since: the autosave is stale
        except OSError:
            pass
    return RecoveryInfo(f, path, t)


def _unit_or_none(v: Sequence[float]) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    n = float(np.linalg.norm(a)) if a.shape == (3,) else 0.0
    if a.shape != (3,) or not math.isfinite(n) or n < 1e-12:
        raise ParameterError(f"light = {v!r} must be a non-zero 3-vector")
    return tuple(float(x) for x in a / n)  # type: ignore[return-value]


def changed_sections(a: Project, b: Project) -> set[str]:
    """The :data:`SECTIONS` in which two projects differ."""
    out = {s for s in _PROJECT_SECTIONS if getattr(a, s) != getattr(b, s)}
    if (a.part, a.mesh_path, a.base_dir) != (b.part, b.mesh_path, b.base_dir):
        out.add("mesh")
    return out


class Session:
    """One editing session of a project (see the module docs).

    Parameters
    ----------
    project : Project
        The project to edit (default: the ``hand`` preset).
    path : path, optional
        The project's file (``None``: untitled until :meth:`save_as`).
    autosave_dir : path, optional
        Folder of the autosave file (default :func:`default_autosave_dir`).
    max_undo : int
        Undo steps kept.
    """

    def __init__(self, project: Project | None = None, *, path: str | os.PathLike[str] | None = None,
                 autosave_dir: str | os.PathLike[str] | None = None, max_undo: int = 500) -> None:
        if project is None:
            project = open_target("hand")
        self.autosave_dir = Path(autosave_dir) if autosave_dir is not None else default_autosave_dir()
        self.max_undo = int(max_undo)
        self._observers: list[Callable[[SessionEvent], None]] = []
        self._lock = threading.RLock()
        self._solve_lock = threading.Lock()
        #: An executor for the exact geodesic distances (see ``FieldInterpolator.executor``): the
        #: desktop app sets a process pool, so that the solve does not hold the GUI's GIL.
        self.solve_executor: Any = None
        self._set_state(project, Pipeline(project), Path(path) if path is not None else None)
        # view state: not saved in the project, not undoable
        self.mode: str = "wrinkles"
        self.only_edited: bool = False
        self.light: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def _set_state(self, project: Project, pipeline: Pipeline, path: Path | None) -> None:
        self.project = project
        self.pipeline = pipeline
        self.path = path
        self.selected: int | None = None
        self.dirty = False
        # (project before, selection before, name of the edit): the name says what undo undoes
        self._undo: list[tuple[Project, int | None, str]] = []
        self._redo: list[tuple[Project, int | None, str]] = []
        self._group: Hashable | None = None
        self._fields_cache: tuple[Any, DirectionFields] | None = None
        self._autosaved_project: Project | None = project

    # -- observers ------------------------------------------------------------------------------
    def subscribe(self, callback: Callable[[SessionEvent], None]) -> Callable[[], None]:
        """Call ``callback(event)`` after every change; returns a function that unsubscribes."""
        self._observers.append(callback)

        def unsubscribe() -> None:
            if callback in self._observers:
                self._observers.remove(callback)

        return unsubscribe

    def _emit(self, sections: Iterable[str], action: str) -> None:
        ev = SessionEvent(frozenset(sections), action)
        for cb in list(self._observers):
            cb(ev)

    # -- queries --------------------------------------------------------------------------------
    @property
    def mesh(self):
        return self.pipeline.mesh

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    @property
    def undo_name(self) -> str | None:
        """What :meth:`undo` would undo, in words ("move vector at vertex 1546"); ``None``: nothing."""
        return self._undo[-1][2] if self._undo else None

    @property
    def redo_name(self) -> str | None:
        """What :meth:`redo` would redo, in words; ``None``: nothing."""
        return self._redo[-1][2] if self._redo else None

    @property
    def title(self) -> str:
        """``name.json*`` (a star when dirty) or ``untitled (hand)``."""
        name = self.path.name if self.path is not None else f"untitled ({self.project.mesh_label})"
        return name + ("*" if self.dirty else "")

    def constraint(self, vertex: int | None = None) -> Constraint | None:
        """The constraint at ``vertex`` (default: the selected one), or ``None`` if not edited."""
        v = self.selected if vertex is None else vertex
        for c in self.project.constraints:
            if c.vertex == v:
                return c
        return None

    def vectors(self, vertex: int | None = None, *,
                fields: DirectionFields | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The two vectors ``(d1, d2)`` at ``vertex`` (default: the selected one): its edit or the
        interpolated field (``fields`` when given: a GUI passes the fields on screen, so that it
        never waits for a slow interpolation)."""
        v = self.selected if vertex is None else vertex
        if v is None:
            raise ParameterError("no vertex is selected")
        c = self.constraint(v)
        if c is not None:
            return np.array(c.d1), np.array(c.d2)
        f = fields if fields is not None else self.fields()
        return f.d1[v].copy(), f.d2[v].copy()

    def solve_fields(self, project: Project) -> DirectionFields:
        """The interpolated fields of ``project`` (this session's mesh); thread-safe, cached."""
        key = (project.interpolation, project.constraints)
        # one solve at a time (_solve_lock); the state lock is not held during the solve, so
        # that the GUI thread (scene(), cached_fields()) never waits for a slow one
        with self._solve_lock:
            with self._lock:
                cache = self._fields_cache
                if cache is not None and cache[0] == key:
                    return cache[1]
                pipe = self.pipeline
                if pipe.project.interpolation != project.interpolation:
                    pipe.project = pipe.project.replace(interpolation=project.interpolation)
                interpolator = pipe.interpolator()
                if self.solve_executor is not None and project.interpolation.method == "geodesic_exact":
                    interpolator.executor = self.solve_executor
            f = interpolator.solve(project.constraints)
            with self._lock:
                if self.pipeline is pipe:
                    self._fields_cache = (key, f)
            return f

    def cached_fields(self, project: Project | None = None) -> DirectionFields | None:
        """The fields of ``project`` (default: the current one) if already solved, else ``None``;
        never waits for a solve in progress."""
        project = self.project if project is None else project
        if not self._lock.acquire(blocking=False):
            return None
        try:
            cache = self._fields_cache
            return cache[1] if cache is not None and cache[0] == (project.interpolation, project.constraints) else None
        finally:
            self._lock.release()

    def fields(self) -> DirectionFields:
        """The interpolated fields of the current project."""
        return self.solve_fields(self.project)

    def scene(self, fields: DirectionFields | None = None):
        """The renderer's arrays of the current project without wrinkle maps (what the 3D view
        builds its actors from; the maps arrive from the background worker). ``fields``: show
        these glyphs instead of solving the current fields here."""
        fields = self.fields() if fields is None else fields
        with self._lock:
            pipe = self.pipeline
            pipe.update(self.project, fields=fields)
            return pipe.scene(wrinkles=False)

    def release_caches(self) -> None:
        """Drop the interpolator and the cached fields (rebuilt on the next use): a closed window
        calls this so that native solver state does not outlive it."""
        with self._solve_lock, self._lock:
            self._fields_cache = None
            self.pipeline.release()

    # -- edits ----------------------------------------------------------------------------------
    def _commit(self, new: Project, action: str, group: Hashable | None = None,
                selected: int | None | str = "keep", name: str | None = None) -> bool:
        old = self.project
        sections = changed_sections(old, new)
        sel = self.selected if selected == "keep" else selected
        if sel != self.selected:
            sections.add("selection")
        if not sections:
            return False
        if sections - {"selection"}:
            if group is None or group != self._group:
                self._undo.append((old, self.selected, name or action.replace("_", " ")))
                del self._undo[: max(0, len(self._undo) - self.max_undo)]
            self._group = group
            self._redo.clear()
            if not self.dirty:
                sections.add("file")
            self.dirty = True
        self.project = new
        self.selected = sel  # type: ignore[assignment]
        self._emit(sections, action)
        return True

    def seal(self) -> None:
        """End the current undo group (a drag or slider move is finished)."""
        self._group = None

    def select(self, vertex: int | None) -> None:
        """Select ``vertex`` (``None``: none)."""
        if vertex is not None:
            vertex = int(vertex)
            if not 0 <= vertex < self.mesh.n_vertices:
                raise ParameterError(f"vertex {vertex} is past the mesh's {self.mesh.n_vertices} vertices")
        if vertex == self.selected:
            return
        self.selected = vertex
        self._group = None
        self._emit({"selection"}, "select")

    def _with_constraint(self, c: Constraint | None, vertex: int) -> tuple[Constraint, ...]:
        cons = [k for k in self.project.constraints if k.vertex != vertex]
        if c is not None:
            cons.append(c)
        return tuple(cons)

    def set_vectors(self, vertex: int, d1: Sequence[float], d2: Sequence[float], *,
                    group: Hashable | None = None, name: str | None = None) -> Constraint:
        """Edit both vectors at ``vertex``: projected onto its tangent plane, magnitudes clamped to
        0..2, the weight kept (1 for a new edit). The vertex becomes the selected one."""
        vertex = int(vertex)
        old = self.constraint(vertex)
        weight = old.weight if old is not None else 1.0
        d1, d2 = (_clamp(d) for d in (d1, d2))
        c = constraint_from_tangent(self.mesh, vertex, d1, d2, weight)
        c = Constraint(vertex, tuple(_clamp(c.d1)), tuple(_clamp(c.d2)), weight)
        self._commit(self.project.replace(constraints=self._with_constraint(c, vertex)), "set_vectors",
                     group=group, selected=vertex, name=name or f"edit vectors at vertex {vertex}")
        return c

    def set_vector(self, vertex: int, which: int, d: Sequence[float], *, group: Hashable | None = None,
                   fields: DirectionFields | None = None, name: str | None = None) -> Constraint:
        """Edit one vector (``which`` 1 or 2) at ``vertex``, keeping the other (``fields``: see
        :meth:`vectors`)."""
        if which not in (1, 2):
            raise ParameterError(f"which = {which!r} must be 1 or 2")
        d1, d2 = self.vectors(vertex, fields=fields)
        return self.set_vectors(vertex, d if which == 1 else d1, d if which == 2 else d2, group=group,
                                name=name or f"move vector at vertex {int(vertex)}")

    def set_weight(self, weight: float, vertex: int | None = None, *, group: Hashable | None = None,
                   fields: DirectionFields | None = None) -> None:
        """Weight lambda (0 to 10) of ``vertex`` (default: the selected one); an unedited vertex
        becomes edited with its current interpolated vectors."""
        v = self.selected if vertex is None else int(vertex)
        if v is None:
            raise ParameterError("no vertex is selected")
        lo, hi = WEIGHT_RANGE
        if not (isinstance(weight, (int, float)) and math.isfinite(weight) and lo <= weight <= hi):
            raise ParameterError(f"weight = {weight!r} is out of range [{lo}, {hi}]")
        old = self.constraint(v)
        if old is not None:
            c = Constraint(v, old.d1, old.d2, float(weight))
        else:
            d1, d2 = self.vectors(v, fields=fields)
            c = constraint_from_tangent(self.mesh, v, _clamp(d1), _clamp(d2), float(weight))
        self._commit(self.project.replace(constraints=self._with_constraint(c, v)), "set_weight",
                     group=group if group is not None else ("weight", v), selected=v,
                     name=f"weight at vertex {v}")

    def remove_constraint(self, vertex: int | None = None) -> None:
        """Forget the edit at ``vertex`` (default: the selected one)."""
        v = self.selected if vertex is None else int(vertex)
        if v is None or self.constraint(v) is None:
            return
        self._commit(self.project.replace(constraints=self._with_constraint(None, v)), "remove_constraint",
                     name=f"remove the edit at vertex {v}")

    def initialize(self) -> None:
        """INITIALIZE (sec. 5.1 (4)): drop every edit, back to the initial fields."""
        n = len(self.project.constraints)
        self._commit(self.project.replace(constraints=()), "initialize",
                     name=f"initialize (removes {n} edit{'s' if n != 1 else ''})")

    def interpolate(self) -> DirectionFields:
        """INTERPOLATE (sec. 5.1 (4)): the fields of the current edits (no change to the project).

        The fields are always the interpolation of the current edits (cached); the Qt layer shows
        them after this call, or on every edit when live preview is on."""
        return self.fields()

    def set_params(self, section: str, *, group: Hashable | None = None, **changes: Any) -> None:
        """Change parameters of one section: ``set_params('furrows', scale=1.2)``."""
        if section not in ("projection", "interpolation", "furrows", "shading"):
            raise ParameterError(f"section {section!r} is not one of projection, interpolation, furrows, shading")
        params = getattr(self.project, section).replace(**changes)
        what = ", ".join(sorted(changes))
        self._commit(self.project.replace(**{section: params}), f"set_{section}", group=group,
                     name=f"{section} {what}".strip())

    def set_furrows(self, *, group: Hashable | None = None, **changes: Any) -> None:
        self.set_params("furrows", group=group, **changes)

    def set_shading(self, *, group: Hashable | None = None, **changes: Any) -> None:
        self.set_params("shading", group=group, **changes)

    def set_interpolation(self, *, group: Hashable | None = None, **changes: Any) -> None:
        self.set_params("interpolation", group=group, **changes)

    def set_projection(self, *, group: Hashable | None = None, **changes: Any) -> None:
        self.set_params("projection", group=group, **changes)

    # -- view state -----------------------------------------------------------------------------
    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise ParameterError(f"mode = {mode!r} is not one of {', '.join(MODES)}")
        if mode != self.mode:
            self.mode = mode
            self._emit({"view"}, "set_mode")

    def set_only_edited(self, only_edited: bool) -> None:
        if bool(only_edited) != self.only_edited:
            self.only_edited = bool(only_edited)
            self._emit({"view"}, "set_only_edited")

    def set_light(self, light: Sequence[float]) -> None:
        """Direction towards the parallel light in view space ((0, 0, 1): from the viewer)."""
        u = _unit_or_none(light)
        if u != self.light:
            self.light = u
            self._emit({"view"}, "set_light")

    # -- undo -----------------------------------------------------------------------------------
    def undo(self) -> bool:
        """Undo one edit; ``False`` if there is none."""
        return self._step(self._undo, self._redo, "undo")

    def redo(self) -> bool:
        """Redo one undone edit; ``False`` if there is none."""
        return self._step(self._redo, self._undo, "redo")

    def _step(self, src: list, dst: list, action: str) -> bool:
        if not src:
            return False
        project, sel, name = src.pop()
        dst.append((self.project, self.selected, name))
        sections = changed_sections(self.project, project)
        if sel != self.selected:
            sections.add("selection")
        self.project = project
        self.selected = sel
        self._group = None
        if not self.dirty:
            sections.add("file")
        self.dirty = True
        self._emit(sections, action)
        return True

    # -- files ----------------------------------------------------------------------------------
    def _replace_all(self, project: Project, path: Path | None, action: str, *, dirty: bool = False) -> None:
        pipe = Pipeline(project)  # raises (MeshError, ParameterError ...) before anything changes
        old_file = autosave_file(self.autosave_dir, self.path)
        with self._lock:
            self._set_state(project, pipe, path)
        self.dirty = dirty
        if not dirty:
            _unlink(old_file)
        self._emit({"mesh", *_PROJECT_SECTIONS, "selection", "file"}, action)

    def open(self, target: str | os.PathLike[str]) -> None:
        """Open a project file, a bundled part or preset, or a mesh file (a new untitled project).

        Raises :class:`ProjectError` / :class:`MeshError` / :class:`ParameterError` and changes
        nothing on a bad file."""
        project = open_target(target)
        t = Path(target)
        is_file = t.suffix.lower() == ".json" and t.exists()
        self._replace_all(project, t.resolve() if is_file else None, "open")

    def read_part(self, part: str) -> None:
        """READ (sec. 5.1 (1)): the selected body part (its preset when there is one)."""
        self.open(part)

    def save(self) -> Path:
        """Save to the project's file (:class:`ProjectError` if untitled: use :meth:`save_as`)."""
        if self.path is None:
            raise ProjectError("the project has no file yet; use Save as")
        return self.save_as(self.path)

    def save_as(self, path: str | os.PathLike[str]) -> Path:
        """Save atomically to ``path``; it becomes the project's file."""
        path = Path(path).resolve()
        project = self.project
        if project.mesh_path is not None and not Path(project.mesh_path).is_absolute():
            project = project.replace(mesh_path=str(project.resolved_mesh_path().resolve()))
        if project.mesh_path is not None:  # keep the reference relative to the new file when it can be
            try:
                rel = os.path.relpath(project.mesh_path, path.parent)
                project = project.replace(mesh_path=rel)
            except ValueError:
                pass
        project = project.replace(base_dir=str(path.parent))  # mesh_path is relative to the new file now
        save_project(project, path)
        old_file = autosave_file(self.autosave_dir, self.path)
        changed = {"file"}
        self.project = project.replace(base_dir=str(path.parent))
        self.path = path
        self.dirty = False
        self._autosaved_project = self.project
        _unlink(old_file)
        _unlink(autosave_file(self.autosave_dir, path))
        self._emit(changed, "save")
        return path

    # -- autosave and recovery ------------------------------------------------------------------
    @property
    def autosave_path(self) -> Path:
        return autosave_file(self.autosave_dir, self.path)

    def autosave(self, *, force: bool = False) -> Path | None:
        """Write the recovery file if the project changed since the last autosave (or ``force``)."""
        if not force and (not self.dirty or self._autosaved_project is self.project):
            return None
        doc = {
            "format": AUTOSAVE_FORMAT,
            "project_path": str(self.path) if self.path is not None else None,
            "base_dir": self.project.base_dir,
            "saved_at": time.time(),
            "project": self.project.to_dict(),
        }
        f = self.autosave_path
        atomic_write_bytes(f, (json.dumps(doc, indent=1) + "\n").encode("utf-8"))
        self._autosaved_project = self.project
        return f

    def discard_autosave(self) -> None:
        """Remove this session's recovery file (on a clean quit)."""
        _unlink(self.autosave_path)

    def recover(self, info: RecoveryInfo | str | os.PathLike[str]) -> None:
        """Replace the session by an autosaved one (dirty, with its original path); the autosave
        file stays until the project is saved."""
        file = info.file if isinstance(info, RecoveryInfo) else Path(info)
        project, path, _ = _read_autosave(file)
        pipe = Pipeline(project)
        with self._lock:
            self._set_state(project, pipe, path)
        self.dirty = True
        self._autosaved_project = project
        self._emit({"mesh", *_PROJECT_SECTIONS, "selection", "file"}, "recover")


def _clamp(d: Sequence[float]) -> np.ndarray:
    """``d`` with its magnitude clamped to the thesis's 0..2."""
    a = np.asarray(d, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"vector {tuple(d)!r} must be three finite numbers")
    hi = MAGNITUDE_RANGE[1]
    while math.hypot(*a) > hi:  # the scaled vector may still exceed 2 by an ulp
        a = a * (hi / math.hypot(*a) * (1.0 - 1e-15))
    return a


def _unlink(path: Path) -> None:
    try:
        path.unlink()
    except FileNotFoundError:
        pass
