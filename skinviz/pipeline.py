"""The one chain of stages for a project, each cached under a key of its inputs.

::

    mesh -> interpolator (precompute) -> fields -> texture (layout) -> prepared mesh
         -> wrinkle maps (generator: generate or remake) -> object-space normal map -> scene arrays

A :class:`Pipeline` owns every stage. Each stage's result is kept with the key it was computed
from (the project's sections that feed it and the upstream results), so after an edit
(:meth:`Pipeline.update`, or assigning :attr:`Pipeline.project`) only the stages after the edit
run again: moving a vector re-solves the fields and the wrinkles but keeps the mesh, the
interpolation precompute and the rasterizer's mesh precompute; changing only ``noise`` or ``bump``
remakes the maps from the cached noise-free height field.

Every front end goes through it: the command line (``info``, ``fields``, ``generate``, ``render``,
``metrics``), the desktop app's background worker, sweeps and the benchmarks. The pipeline
imports neither VTK nor Qt (the scene is plain arrays, :mod:`skinviz.render.arrays`).

Thread safety: one pipeline is used by one thread at a time (the app's worker owns its own).
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from skinviz.blas import single_blas
from skinviz.geometry.fields import DirectionFields, FieldInterpolator, check_constraints
from skinviz.geometry.mesh import Mesh
from skinviz.geometry.projection import project_mesh, with_fields
from skinviz.geometry.texture import TextureMesh
from skinviz.project import Project
from skinviz.render.arrays import SkinScene, make_scene, object_space_normals
from skinviz.wrinkles.furrows import CancelToken, PreparedMesh, WrinkleGenerator, WrinkleMaps
from skinviz.wrinkles.surface import SurfaceMesh, prepare_surface
from skinviz.wrinkles.surface_maps import SurfaceGenerator

__all__ = ["Pipeline", "STAGES"]

#: The stages in data-flow order (what :meth:`Pipeline.update` reports as invalidated).
STAGES = ("mesh", "interpolator", "fields", "texture", "prepared", "maps", "object_normals", "scene")


def _mesh_key(p: Project) -> tuple:
    return (p.part, None if p.mesh_path is None else str(p.resolved_mesh_path()), p.mesh)


class Pipeline:
    """Every stage of one project, computed on demand and cached.

    Parameters
    ----------
    project : Project
    mesh : Mesh, optional
        The project's mesh when the caller already has it (else loaded from the project).
    reuse_buffers : bool
        Let the wrinkle generator overwrite its output arrays on the next generate (an interactive
        session wants that; copy what you keep). See :class:`~skinviz.wrinkles.furrows.WrinkleGenerator`.
    threads : int, optional
        Threads of the C core (1 or 2; default by grid size).
    trace_cache : dict, optional
        The surface method's per-field traces, shared with other pipelines of the same mesh (the
        app's preview and full-resolution pipelines trace the same furrows once).

    Raises
    ------
    MeshError, ParameterError
        When the mesh cannot be loaded or an edited vertex is out of range (before anything runs).
    """

    def __init__(self, project: Project, *, mesh: Mesh | None = None, reuse_buffers: bool = True,
                 threads: int | None = None, trace_cache: dict | None = None) -> None:
        self._project = project
        self.trace_cache = trace_cache
        self.reuse_buffers = reuse_buffers
        self.threads = threads
        self._cache: dict[str, tuple[Any, Any]] = {}
        self._given_fields: DirectionFields | None = None
        self._generator: WrinkleGenerator | None = None
        self._layout_of: tuple[Mesh, Any, TextureMesh] | None = None  # the last projection's (mesh, params, layout)
        if mesh is not None:
            self._cache["mesh"] = (_mesh_key(project), mesh)
        check_constraints(self.mesh, project.constraints)

    # -- inputs ---------------------------------------------------------------------------------
    @property
    def project(self) -> Project:
        return self._project

    @project.setter
    def project(self, project: Project) -> None:
        self.update(project)

    def update(self, project: Project, *, fields: DirectionFields | None = None) -> tuple[str, ...]:
        """Switch to ``project`` (an edit of the current one); returns the stages it invalidates.

        ``fields``: use these fields instead of interpolating them (the app's worker gets them from
        the session, which solves them once for the view and the wrinkles). Nothing is computed
        here; the stages run when next asked for.
        """
        old = self._project
        if _mesh_key(project) != _mesh_key(old):
            self._generator = None
        self._project = project
        self._given_fields = fields
        if project.constraints != old.constraints or "mesh" not in self._cache or \
                self._cache["mesh"][0] != _mesh_key(project):
            check_constraints(self.mesh, project.constraints)
        return tuple(s for s in STAGES if s in self._cache and self._cache[s][0] != self._key(s))

    def release(self) -> None:
        """Drop the interpolation precompute (libigl's factorisation); rebuilt when next needed."""
        self._cache.pop("interpolator", None)

    # -- stage keys ------------------------------------------------------------------------------
    def _key(self, stage: str) -> Any:
        p = self._project
        if stage == "mesh":
            return _mesh_key(p)
        if stage == "interpolator":
            return (_mesh_key(p), p.interpolation)
        if stage == "fields":
            if self._given_fields is not None:
                return ("given", id(self._given_fields))
            return (_mesh_key(p), p.interpolation, p.constraints)
        if stage == "texture":
            return (self._key("fields"), p.projection)
        if stage in ("prepared", "object_normals", "scene"):
            return (self._key("texture"), p.furrows) if stage != "prepared" else self._key("texture")
        if stage == "maps":
            return (self._key("texture"), p.furrows)
        raise KeyError(stage)

    def _stage(self, stage: str, make: Callable[[], Any], key: Any = None) -> Any:
        key = self._key(stage) if key is None else key
        hit = self._cache.get(stage)
        if hit is not None and hit[0] == key:
            return hit[1]
        with single_blas():
            value = make()
        self._cache[stage] = (key, value)
        return value

    # -- stages ---------------------------------------------------------------------------------
    @property
    def mesh(self) -> Mesh:
        """The validated triangle mesh (libigl normals)."""
        return self._stage("mesh", self._project.load_mesh)

    def interpolator(self) -> FieldInterpolator:
        """The field interpolation's precompute for the project's method."""
        return self._stage("interpolator", lambda: FieldInterpolator(self.mesh, self._project.interpolation))

    def fields(self) -> DirectionFields:
        """Both direction fields at every vertex (eq. 3.1 or the chosen method)."""
        if self._given_fields is not None:
            given = self._given_fields
            return self._stage("fields", lambda: given)
        return self._stage("fields", lambda: self.interpolator().solve(self._project.constraints))

    def texture(self, fields: DirectionFields | None = None) -> TextureMesh:
        """The texture layout with the fields mapped into it (sec. 3.2).

        ``fields``: project these instead of the pipeline's own (not cached).
        """
        if fields is not None and fields is not self.fields():
            return project_mesh(self.mesh, fields, self._project.projection)
        return self._stage("texture", self._make_texture)

    def _make_texture(self) -> TextureMesh:
        """The layout of the mesh under the projection, with the fields mapped in: when only the
        fields changed since the last layout, that layout with the new fields (no new projection)."""
        mesh, proj, fields = self.mesh, self._project.projection, self.fields()
        last = self._layout_of
        if last is not None and last[0] is mesh and last[1] == proj:
            return with_fields(last[2], mesh, fields)
        tex = project_mesh(mesh, fields, proj)
        self._layout_of = (mesh, proj, tex)
        return tex

    def prepared(self) -> PreparedMesh:
        """The texture mesh converted once for the C core (its point-location precompute cached)."""
        return self._stage("prepared", lambda: self.generator().prepared)

    def surface(self) -> SurfaceMesh:
        """The surface method's mesh precompute (adjacency, face frames), kept while the mesh is."""
        return self._stage("surface", lambda: prepare_surface(self.mesh), key=_mesh_key(self._project))

    def generator(self) -> WrinkleGenerator | SurfaceGenerator:
        """The wrinkle generator of the current texture and furrow method (kept across edits: the
        thesis method's mesh precompute survives when only the fields changed; the surface method's
        trace when only the layout or resolution did)."""
        tex = self.texture()
        gen = self._generator
        if self._project.furrows.method == "surface":
            fields = self.fields()
            if not isinstance(gen, SurfaceGenerator):
                gen = self._generator = SurfaceGenerator(self.surface(), tex, fields,
                                                         reuse_buffers=self.reuse_buffers, threads=self.threads,
                                                         trace_cache=self.trace_cache)
                self._cache.pop("maps", None)
            elif gen.tex is not tex or gen.fields is not fields:
                gen.retarget(tex, fields)
                self._cache.pop("maps", None)
            return gen
        if isinstance(gen, SurfaceGenerator):  # (a subclass: its remake and normal maps are shared)
            gen = None
        if gen is None:
            gen = self._generator = WrinkleGenerator(tex, reuse_buffers=self.reuse_buffers, threads=self.threads)
        elif gen.tex is not tex:
            if gen.tex.width == tex.width and gen.tex.height == tex.height:
                gen.retarget(tex)
            else:
                gen = self._generator = WrinkleGenerator(tex, reuse_buffers=self.reuse_buffers, threads=self.threads)
            self._cache.pop("maps", None)
        return gen

    def maps(self, *, keep_fields: bool = False, record_segments: int = 0,
             cancel: CancelToken | None = None) -> WrinkleMaps:
        """Height field, noise and normal maps (sec. 3.3 and 4.1): generated, or remade when only
        ``noise`` or ``bump`` changed since the last generate of this texture.

        ``keep_fields`` / ``record_segments`` also keep the rasterizer's per-field data
        (:attr:`WrinkleMaps.furrows`, what the pattern metrics read); the maps are the same.
        ``cancel`` stops a generate from another thread (:class:`~skinviz.wrinkles.furrows.GenerateCancelled`;
        the stage then keeps its previous result).
        """
        gen = self.generator()
        params = self._project.furrows
        key = self._key("maps")
        hit = self._cache.get("maps")
        if hit is not None and hit[0] == key and _has(hit[1], keep_fields, record_segments):
            return hit[1]
        with single_blas():
            if keep_fields or record_segments or gen.maps is None or not _has(gen.maps, keep_fields, record_segments):
                maps = gen.generate(params, keep_fields=keep_fields, record_segments=record_segments, cancel=cancel)
            else:
                maps = gen.update(params, cancel=cancel)
        self._cache["maps"] = (key, maps)
        return maps

    def object_normals(self, *, cancel: CancelToken | None = None) -> np.ndarray:
        """(H, W, 3) float32 perturbed normal map in object space (what the renderer samples).
        ``cancel`` stops it (and the generate before it, if one is due), as :meth:`maps`'s."""
        maps = self.maps(cancel=cancel)
        return self._stage("object_normals", lambda: object_space_normals(self.texture(), maps.normal,
                                                                          self.prepared(), cancel=cancel),
                           key=(self._key("maps"), id(maps), id(maps.normal)))

    def grid(self) -> dict[str, Any]:
        """The texture grid in a report's words: width, height, periodic, texel size, threads."""
        tex = self.texture()
        return {"width": int(tex.width), "height": int(tex.height), "periodic": bool(tex.periodic),
                "texel_size": float(tex.texel_size), "threads": self.generator().threads}

    def scene(self, *, wrinkles: bool = True) -> SkinScene:
        """The renderer's arrays; ``wrinkles=False``: without maps (Overview and Edit vectors modes)."""
        p = self._project
        if not wrinkles:
            return make_scene(self.mesh, p.constraints, self.fields(), self.texture())
        maps = self.maps()
        return make_scene(self.mesh, p.constraints, self.fields(), self.texture(), height=maps.height,
                          object_normal=self.object_normals())


def _has(maps: WrinkleMaps, keep_fields: bool, record_segments: int) -> bool:
    """Whether ``maps`` carries the per-field data asked for."""
    if not (keep_fields or record_segments):
        return True
    res = maps.furrows
    if res is None:
        return False
    if keep_fields and res.fields[0] is None and res.fields[1] is None:
        return False
    if record_segments and all(s is None for s in res.segments):
        return False
    return True
