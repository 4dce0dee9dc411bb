"""The texture-space mesh: what the projection stage hands to the furrow rasterizer.

Conventions (one place, used by every stage):

* Texel coordinates ``(s, t)`` are in texel units, ``s`` to the right and ``t`` **up**, with the
  origin at the bottom-left corner of the image. The frame ``(e_s, e_t, e_n)`` is right-handed,
  ``e_n`` pointing out of the surface towards the viewer of the texture.
* Image arrays are indexed ``[row, col]`` with row 0 at the **top** (largest ``t``), as images are
  stored and displayed. Texel ``(row i, col j)`` covers ``s in [j, j+1]``, ``t in [H-1-i, H-i]``;
  its centre is ``(j + 0.5, H - i - 0.5)``.
* ``periodic`` (cylindrical mappings): ``s`` wraps with period ``width`` texels. Triangles that
  straddle the seam have their seam-side vertices duplicated with ``s + width`` (so ``s`` can
  exceed ``width``), never smeared across the image; consumers wrap ``s`` modulo ``width``.
* Faces are in painter's order: where projected triangles overlap (palm and back of a hand under a
  planar projection), the one with the **highest index** that contains a point wins. Projections
  sort faces so that the most viewer-facing triangles come last.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class TextureMesh:
    """A mesh and its two direction fields mapped to a texel grid.

    Attributes
    ----------
    uv : (Vt, 2) float64
        Texel coordinates ``(s, t)`` of the texture-space vertices.
    faces : (Ft, 3) int32
        Triangles indexing ``uv``; counter-clockwise in ``(s, t)`` is not guaranteed.
    vertex_map : (Vt,) int64
        Index of the source-mesh vertex of each texture vertex (seam duplicates share one).
    face_map : (Ft,) int64
        Index of the source-mesh face of each texture face.
    d1, d2 : (Vt, 2) float64
        The two direction fields mapped to texture space exactly as the thesis maps them (sec. 3.2:
        planar ``(d . e_s, d . e_t)``; cylindrical ``(d_z sin(-s) + d_x cos(-s), d_y)``; for the
        distortion-aware mapping the face Jacobians applied to ``d``), in the isotropic texel scale
        (the length of ``d`` is unchanged by the fit into texels). Their norm is the thesis's
        ``|d|`` (shrinks where the surface is seen at a grazing angle).
    m1, m2 : (Vt,) float64
        The fields' magnitudes on the surface (0 to 2), before the mapping. ``|d1| / m1`` is the
        mapping's length factor along the field's direction (1 where lengths are preserved), which is
        what a distortion-compensated rasterizer needs; ``m1 = 0`` means no furrow from there.
    normals : (Vt, 3) float64
        Unit vertex normals in the texture frame ``(e_s, e_t, e_n)`` (for the normal map, sec. 4.1).
    frames : (Vt, 3, 3) float64
        Per texture vertex, the rows ``e_s, e_t, e_n``: the unit object-space directions of
        increasing ``s``, increasing ``t`` and the texture frame's normal, so that a vector
        ``(a, b, c)`` in the texture frame is ``a e_s + b e_t + c e_n`` in object space (how the
        normal map is turned into object space for rendering). Constant for planar mappings.
    width, height : int
        Size of the texel grid (the image is ``height`` rows by ``width`` columns).
    texel_size : float
        Surface length (model units, millimetres for the bundled parts) of one texel where the
        mapping is length-preserving.
    periodic : bool
        Whether ``s`` wraps with period ``width`` (cylindrical mappings).
    face_scale : (Ft,) float64
        Per-face mean length scale of the mapping, ``sqrt(area_distortion)``: texture length /
        surface length relative to the nominal ``1 / texel_size`` (1 where lengths are preserved).
    area_distortion, angle_distortion : (Ft,) float64
        Per-face distortion of the mapping: ``sigma1 * sigma2`` (1 = area-preserving) and
        ``sigma1 / sigma2`` (1 = conformal), from the singular values of the face's Jacobian
        (3D surface to texels, scaled by ``texel_size``). Faces seen edge-on get ``inf``.
    gutter : int
        Texels round every chart that the maps fill from the nearest texel of a chart (layouts of
        several charts: ``atlas``, ``mesh_uv``), so that filtered sampling at a chart's border reads
        no background: bilinear sampling and mip levels up to ``floor(log2(gutter + 1)) - 1`` (each level a
        2 x 2 box average) show no seam line. 0 for the projections, which leave the background.
    charts : (Ft,) int32 or None
        Chart of each texture face (layouts of several charts), else ``None``.
    vector_map : (Vt, 2, 3) float64 or None
        Per texture vertex, the linear map from an object-space vector at its mesh vertex to its
        texture-space ``d``: the rows ``e_s, e_t`` (planar, cylindrical) or the averaged face Jacobians
        (chart layouts). :func:`~skinviz.geometry.projection.with_fields` maps new fields with it
        without recomputing the layout. ``None`` for meshes not made by ``project_mesh``.
    """

    uv: np.ndarray
    faces: np.ndarray
    vertex_map: np.ndarray
    face_map: np.ndarray
    d1: np.ndarray
    d2: np.ndarray
    m1: np.ndarray
    m2: np.ndarray
    normals: np.ndarray
    frames: np.ndarray
    width: int
    height: int
    texel_size: float
    periodic: bool
    face_scale: np.ndarray
    area_distortion: np.ndarray
    angle_distortion: np.ndarray
    gutter: int = 0
    charts: np.ndarray | None = None
    vector_map: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` of the images drawn over this grid."""
        return (self.height, self.width)
