"""The stages chained for one project: mesh -> fields -> texture space (-> furrows, later stages).

A :class:`Pipeline` keeps each stage's result and the precomputation of the field interpolation,
so that an edit re-runs only the stages after it (the desktop app and sweeps rely on this).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from skinviz.geometry.fields import DirectionFields, FieldInterpolator
from skinviz.geometry.mesh import Mesh
from skinviz.project import Project
from skinviz.geometry.projection import project_mesh
from skinviz.geometry.texture import TextureMesh


@dataclass
class Pipeline:
    project: Project
    mesh: Mesh = field(init=False)
    _interp: FieldInterpolator | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.mesh = self.project.load_mesh()
        self._check_constraints()

    def _check_constraints(self) -> None:
        from skinviz.geometry.fields import check_constraints

        check_constraints(self.mesh, self.project.constraints)

    def interpolator(self) -> FieldInterpolator:
        if self._interp is None or self._interp.params != self.project.interpolation:
            self._interp = FieldInterpolator(self.mesh, self.project.interpolation)
        return self._interp

    def fields(self) -> DirectionFields:
        return self.interpolator().solve(self.project.constraints)

    def release(self) -> None:
        """Drop the interpolation precompute (libigl's factorisation); rebuilt when next needed."""
        self._interp = None

    def texture(self, fields: DirectionFields | None = None) -> TextureMesh:
        return project_mesh(self.mesh, fields if fields is not None else self.fields(), self.project.projection)


# --- wrinkles and rendering -------------------------------------------------------------------


def object_space_normals(tex: TextureMesh, normal_tex, prepared=None):
    """(H, W, 3) float32 normal map in object space from one in the texture frame.

    Each texel's vector ``(a, b, c)`` in ``(e_s, e_t, e_n)`` becomes ``a e_s + b e_t + c e_n``, with
    the texture frames of ``tex.frames`` interpolated over the projected triangles (exact for
    planar mappings, whose frame is constant). Texels outside the mesh get the zero vector, which
    the renderer reads as "use the vertex normal".
    """
    import numpy as np

    from skinviz.wrinkles import _furrows
    from skinviz.wrinkles.furrows import prepare_mesh

    prep = prepared if prepared is not None else prepare_mesh(tex)
    n = np.asarray(normal_tex, dtype=np.float32)
    fid = prep.faceid()
    fr = tex.frames
    if np.all(fr == fr[:1]):  # one frame everywhere
        out = n @ fr[0].astype(np.float32)
    else:
        out = np.zeros_like(n)
        tmp = np.empty_like(n)
        for k in range(3):
            rows = np.ascontiguousarray(fr[:, k, :], dtype=prep.normals.dtype)
            _furrows.base_normals(*prep.mesh_args(), fid, rows, tmp)
            out += n[..., k : k + 1] * tmp
        out /= np.maximum(np.linalg.norm(out, axis=2, keepdims=True), 1e-12)
    out[fid < 0] = 0.0
    return np.ascontiguousarray(out, dtype=np.float32)


def build_scene(pipe: "Pipeline", fields: DirectionFields, tex: TextureMesh, maps=None, *, prepared=None):
    """The renderer's :class:`~skinviz.render.scene.SkinScene` for a pipeline's current state."""
    return make_scene(pipe.mesh, pipe.project.constraints, fields, tex,
                      normal=None if maps is None else maps.normal, height=None if maps is None else maps.height,
                      prepared=prepared)


def make_scene(mesh, constraints, fields: DirectionFields, tex: TextureMesh, *, normal=None, height=None,
               prepared=None):
    """A :class:`~skinviz.render.scene.SkinScene` from the stages' arrays.

    ``normal`` is the (H, W, 3) normal map in the texture frame (as the rasterizer writes it); it is
    turned into object space here. The scene's vertices are the texture-space vertices (seam
    duplicates included), its glyphs the mesh's vertices with both fields.
    """
    import numpy as np

    from skinviz.render.scene import SkinScene

    vm = tex.vertex_map
    edited = np.zeros(mesh.n_vertices, dtype=bool)
    edited[[c.vertex for c in constraints]] = True
    return SkinScene(
        points=mesh.V[vm], faces=tex.faces.astype(np.int64), normals=mesh.N[vm],
        tcoords=tex.uv / np.array([tex.width, tex.height], dtype=np.float64),
        normal_map=None if normal is None else object_space_normals(tex, normal, prepared), height=height,
        glyph_points=mesh.V, glyph_d1=fields.d1, glyph_d2=fields.d2, edited=edited,
        glyph_scale=1.5 * mesh.mean_edge_length(),
    )


def render_state(project: Project, *, need_wrinkles: bool = True) -> dict:
    """Fields, texture, wrinkle maps and the renderer's scene for a project."""
    from skinviz.wrinkles.furrows import WrinkleGenerator

    pipe = Pipeline(project)
    f = pipe.fields()
    tex = pipe.texture(f)
    maps = gen = None
    if need_wrinkles:
        gen = WrinkleGenerator(tex)
        maps = gen.generate(project.furrows)
    scene = build_scene(pipe, f, tex, maps, prepared=gen.prepared if gen else None)
    return {"pipeline": pipe, "fields": f, "texture": tex, "maps": maps, "scene": scene}
