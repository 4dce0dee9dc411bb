"""The stages chained for one project: mesh -> fields -> texture space (-> furrows, later stages).

A :class:`Pipeline` keeps each stage's result and the precomputation of the field interpolation,
so that an edit re-runs only the stages after it (the desktop app and sweeps rely on this).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .fields import DirectionFields, FieldInterpolator
from .mesh import Mesh
from .project import Project
from .projection import project_mesh
from .texture import TextureMesh


@dataclass
class Pipeline:
    project: Project
    mesh: Mesh = field(init=False)
    _interp: FieldInterpolator | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.mesh = self.project.load_mesh()
        self._check_constraints()

    def _check_constraints(self) -> None:
        from .fields import check_constraints

        check_constraints(self.mesh, self.project.constraints)

    def interpolator(self) -> FieldInterpolator:
        if self._interp is None or self._interp.params != self.project.interpolation:
            self._interp = FieldInterpolator(self.mesh, self.project.interpolation)
        return self._interp

    def fields(self) -> DirectionFields:
        return self.interpolator().solve(self.project.constraints)

    def texture(self, fields: DirectionFields | None = None) -> TextureMesh:
        return project_mesh(self.mesh, fields if fields is not None else self.fields(), self.project.projection)
