"""Over 500 lines because it is one module of NumPy reference maths, each function the reference
of a GLSL file that the render tests compare pixels with.

Skin colour models of Bando (2001) sec. 4.2 and 5.3, as a NumPy reference.

These functions are the specification of the GLSL in ``skinviz/render/*.glsl``: the renderer's
tests draw a mesh with the shaders and compare the pixels with these functions evaluated on the
same normals. Nothing here imports VTK.

Vectors
-------
Every shading function takes unit vectors ``N`` (surface normal), ``L`` (towards the light) and
``V`` (towards the viewer) as arrays of shape ``(..., 3)`` that broadcast against each other, in any
common frame (the renderer uses view space), and returns colours of shape ``(..., 3)`` (red, green,
blue), **not** clamped: the renderer clamps to [0, 1] when it writes the pixel.

Models
------
``blinn``  (eq. 4.12-4.14, sec. 5.3)
    ``c = I_ambient r_ambient + I_light r_diffuse cos(theta) + I_light r_specular cos^n(gamma)``,
    ``I_ambient = 0.3``, ``I_light = 0.7``, ``r_ambient = r_diffuse`` from the melanin/blood model
    (eq. 5.7, Table 5.1), ``r_specular`` and ``n`` from :class:`~skinviz.params.ShadingParams`.
    ``cos(theta) = max(0, L.N)``, ``cos(gamma) = max(0, H.N)`` with ``H = (L+V)/|L+V|``; there is no
    specular term where ``L.N <= 0`` (the light is behind the surface).
``brdf1``  (eq. 4.15, 4.16): the Lafortune fit of the human-skin BRDF measured by Marschner et al.
    (1999), coefficients in ``data/brdf/marschner1999-lafortune-skin.json``, or any file of that
    format (:func:`load_lafortune`). Evaluated in the coefficients' own convention (pbrt's)::

        f_r(u, v) = D / pi + sum_i max(0, Cxy_i (u.v - u_z v_z) + Cz_i u_z v_z) ^ n_i

    with ``u = L``, ``v = V`` and ``z`` the normal (the model is isotropic, so no tangent is needed).
    The colour is eq. 4.16, ``c = I_ambient D + I_light * (pi f_r) * cos(theta)``.
    Since ``u.v - u_z v_z = L.V - (N.L)(N.V)``, ``f_r`` depends on ``N`` only through
    ``p = (N.L)(N.V)`` once ``L.V`` is fixed (:func:`lafortune_brdf_products`); the renderer's
    orthographic path looks ``f_r`` up in :func:`lafortune_table` (exact up to linear
    interpolation between nodes uniform in ``p``).
``brdf2``: a second physically based skin preset, **not measured data of a second subject** (the
    thesis's BRDF2 is a second Cornell subject whose coefficients are not public). It is the
    Kelemen/Szirmay-Kalos specular model with the skin parameters that d'Eon and Luebke publish in
    GPU Gems 3 ch. 14 (Fresnel ``F0 = 0.028``, Beckmann roughness ``m = 0.3``, specular scale
    ``rho_s = 0.18``), over a Lambertian diffuse term whose albedo defaults to the measured
    Marschner diffuse albedo ``D`` of brdf1 (see :class:`KelemenSkinBRDF`)::

        pi f_r = albedo + rho_s * P_H(N.H) * F(V.H) / |L + V|^2
        P_H = exp(-tan^2(a) / m^2) / (m^2 cos^4(a))          (Beckmann NDF times pi)
        F   = (1 - V.H)^5 + F0 (1 - (1 - V.H)^5)              (Schlick)

    and the same eq. 4.16, ``c = I_ambient albedo + I_light (pi f_r) cos(theta)``.

Why ``pi f_r``
--------------
Eq. 4.16 multiplies ``f_r`` by the light intensity ``I_light``. Blinn's eq. 4.12 gives a white
Lambertian surface (``r_diffuse = 1``) the radiance ``I_light cos(theta)``; its BRDF is ``1/pi``, so
the same light has irradiance ``pi I_light``, and the physically based models get
``I_light * pi f_r cos(theta)``. This keeps one light for all three models, reproduces the
thesis's diffuse term exactly (its eq. 4.15 writes ``D`` for what pbrt's convention writes
``D / pi``), and is the convention of GPU Gems 3's skin shader, whose ``P_H`` omits the ``1/pi``.
``light_scale=1`` reads eq. 4.16 literally with pbrt's ``f_r`` instead (about pi times darker).
"""
from __future__ import annotations

import importlib.resources
import json
import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from skinviz.params import ParameterError, ShadingParams

__all__ = [
    "I_AMBIENT",
    "I_LIGHT",
    "SKIN_BASE",
    "MELANIN_ABSORPTION",
    "BLOOD_ABSORPTION",
    "LIGHT_SCALE",
    "MAX_LOBES",
    "LafortuneBRDF",
    "KelemenSkinBRDF",
    "skin_diffuse_color",
    "toksvig_variance",
    "shade_blinn",
    "lafortune_brdf",
    "lafortune_brdf_products",
    "LAFORTUNE_TABLE_SIZE",
    "LafortuneTable",
    "lafortune_table",
    "shade_lafortune",
    "load_lafortune",
    "default_lafortune",
    "beckmann_ph",
    "schlick_fresnel",
    "kelemen_specular",
    "shade_kelemen",
    "shade",
]

#: Intensity of the ambient light and of the parallel light source (sec. 5.3).
I_AMBIENT = 0.3
I_LIGHT = 0.7

#: Table 5.1: skin colour without melanin and blood, and what each absorbs (red, green, blue).
SKIN_BASE = (0.97, 0.87, 0.67)
MELANIN_ABSORPTION = (0.69, 0.71, 0.90)
BLOOD_ABSORPTION = (0.00, 0.24, 0.24)

#: Irradiance of the light in units of ``I_light`` for the physically based models (module docs).
LIGHT_SCALE = math.pi

#: Most lobes a Lafortune file may have (the GLSL's uniform arrays are this long).
MAX_LOBES = 8

_BRDF_FILE = "marschner1999-lafortune-skin.json"


#: The Height field mode's colours: skin (depth 0) and the deepest furrow (height.glsl).
HEIGHT_SKIN = (0.96, 0.93, 0.86)
HEIGHT_DEEP = (0.08, 0.12, 0.36)


def height_low(height: np.ndarray | None) -> float:
    """The height that the Height field mode draws in its deepest colour: the 5th percentile of the
    furrow texels (``h < 1``), so that a few deepest texels do not wash out the typical furrow;
    0 for a flat or absent field."""
    if height is None or height.size == 0:
        return 0.0
    h = np.asarray(height)
    low = h[h < 1.0 - 1e-6]
    return float(np.percentile(low, 5)) if low.size else 0.0


def height_colors(height: Any, low: float) -> np.ndarray:
    """(..., 3) colours of the Height field mode: depth ``1 - h`` over ``1 - low``, from
    :data:`HEIGHT_SKIN` to :data:`HEIGHT_DEEP` (the reference of height.glsl)."""
    h = np.clip(np.asarray(height, dtype=np.float64), 0.0, 1.0)
    t = np.clip((1.0 - h) / max(1.0 - low, 1e-6), 0.0, 1.0)[..., None]
    return (1.0 - t) * np.asarray(HEIGHT_SKIN) + t * np.asarray(HEIGHT_DEEP)


def _vec(a: Any) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape[-1:] != (3,):
        raise ValueError(f"expected an array of 3-vectors (shape (..., 3)), got shape {a.shape}")
    return a


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-1)


# --- Melanin / blood colour model (eq. 5.7, Table 5.1) ------------------------------------------


def skin_diffuse_color(melanin: float | np.ndarray, blood: float | np.ndarray) -> np.ndarray:
    """Diffuse reflectance ``r_diffuse`` of skin with the given melanin and blood (eq. 5.7).

    ``r_diffuse,j = r_base,j - k_melanin a_melanin,j - k_blood a_blood,j`` with Table 5.1, clipped to
    [0, 1] (the plane of eq. 5.7 leaves the colour cube near ``melanin = blood = 1``: green would be
    -0.08).

    Parameters
    ----------
    melanin, blood : float or array (...)
        ``k_melanin`` and ``k_blood``, 0 to 1.

    Returns
    -------
    (..., 3) float64
        Red, green, blue. Also ``r_ambient`` (sec. 5.3).
    """
    m = np.asarray(melanin, dtype=np.float64)[..., None]
    b = np.asarray(blood, dtype=np.float64)[..., None]
    r = np.asarray(SKIN_BASE) - m * np.asarray(MELANIN_ABSORPTION) - b * np.asarray(BLOOD_ABSORPTION)
    return np.clip(r, 0.0, 1.0)


# --- Blinn (eq. 4.12-4.14) --------------------------------------------------------------------


def _half_vector(L: np.ndarray, V: np.ndarray) -> np.ndarray:
    h = L + V
    n = np.linalg.norm(h, axis=-1, keepdims=True)
    return np.divide(h, n, out=np.zeros_like(h), where=n > 0)


def toksvig_variance(mean_normal: Any) -> np.ndarray:
    """Toksvig's spread of the normals under a filtered sample: ``sigma^2 = (1 - |n|) / |n|`` for
    the mean ``n`` of unit normals (``|n| <= 1``; 0 where ``|n|`` is 1 or below 1e-3).
    ``(..., 3)`` to ``(...)`` float64. The renderer's prefiltered maps feed it to the models'
    ``slope_var`` (wrinkles.glsl)."""
    m = np.minimum(np.linalg.norm(_vec(mean_normal), axis=-1), 1.0)
    return np.where(m > 1e-3, (1.0 - m) / np.maximum(m, 1e-3), 0.0)


def shade_blinn(
    N: Any, L: Any, V: Any, params: ShadingParams = ShadingParams(), *, slope_var: Any = 0.0
) -> np.ndarray:
    """Blinn's lighting with the skin material (eq. 4.12-4.14, sec. 5.3).

    Parameters
    ----------
    N, L, V : (..., 3) array_like
        Unit normal, unit vector towards the light, unit vector towards the viewer.
    params : ShadingParams
        ``melanin`` and ``blood`` give ``r_diffuse = r_ambient`` (eq. 5.7); ``specular`` is
        ``r_specular`` and ``shininess`` is ``n``. ``params.lighting`` is ignored.

    slope_var : array_like (...)
        Toksvig's ``sigma^2`` (:func:`toksvig_variance`): the exponent becomes
        ``n' = n / (1 + n sigma^2)`` and the specular term is scaled by ``(n' + 1) / (n + 1)``
        (the lobe keeps its energy); the diffuse term is that of the mean normal, whose length is
        ``1 / (1 + sigma^2)`` (Lambert is linear in ``N``). 0: the thesis's formula.

    Returns
    -------
    (..., 3) float64
        ``c = 0.3 r + 0.7 r cos(theta) + 0.7 r_specular cos^n(gamma)``, not clamped.
    """
    N, L, V = _vec(N), _vec(L), _vec(V)
    r = skin_diffuse_color(params.melanin, params.blood)
    cos_theta = _dot(L, N)
    cos_gamma = np.maximum(_dot(_half_vector(L, V), N), 0.0)
    lit = (cos_theta > 0.0) & (cos_gamma > 0.0)
    n = params.shininess / (1.0 + params.shininess * np.asarray(slope_var, dtype=np.float64))
    spec = np.where(lit, np.power(np.where(lit, cos_gamma, 1.0), n), 0.0) * (n + 1.0) / (params.shininess + 1.0)
    cos_theta = np.maximum(cos_theta, 0.0) / (1.0 + np.asarray(slope_var, dtype=np.float64))
    return I_AMBIENT * r + I_LIGHT * (r * cos_theta[..., None] + params.specular * spec[..., None])


# --- Lafortune (eq. 4.15, 4.16) ------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class LafortuneBRDF:
    """An isotropic Lafortune BRDF, per colour channel (the JSON format of ``data/brdf``).

    Attributes
    ----------
    diffuse_albedo : (3,) float64
        ``D`` (an albedo: the BRDF's diffuse part is ``D / pi``); also ``r_ambient`` (sec. 5.3).
    cxy, cz, n : (K, 3) float64
        Lobe coefficients ``Cxy_i = Cx_i = Cy_i``, ``Cz_i`` and exponents ``n_i`` (``n > 0``), one row
        per lobe, red/green/blue in the columns. ``K`` is 0 to :data:`MAX_LOBES`.
    name, source : str
        Free text from the file.

    File format (JSON)
    ------------------
    ::

        {"name": "...", "source": "...",                  (optional, free text)
         "convention": "...",                             (optional, informational)
         "channels": ["R", "G", "B"],                     (optional; must be R, G, B if present)
         "diffuse_albedo": [Dr, Dg, Db],                  (or one number for grey)
         "lobes": [{"Cxy": [r, g, b], "Cz": [r, g, b], "n": [r, g, b]}, ...]}

    Each lobe value may be one number (the same for the three channels). An anisotropic lobe may give
    ``"Cx"`` and ``"Cy"`` instead of ``"Cxy"`` only if they are equal (the renderer is isotropic).
    The evaluation convention is always ``f = D/pi + sum_i max(0, Cxy_i (u.v - u_z v_z) + Cz_i u_z
    v_z)^n_i``, with ``u`` and ``v`` pointing away from the surface.
    """

    diffuse_albedo: np.ndarray
    cxy: np.ndarray
    cz: np.ndarray
    n: np.ndarray
    name: str = ""
    source: str = ""

    def __post_init__(self) -> None:
        d = np.asarray(self.diffuse_albedo, dtype=np.float64)
        d = np.broadcast_to(d, (3,)).copy()
        arrs = {}
        for key in ("cxy", "cz", "n"):
            a = np.asarray(getattr(self, key), dtype=np.float64)
            if a.ndim == 1:
                a = a[:, None]
            a = np.broadcast_to(a, (a.shape[0], 3)).copy() if a.ndim == 2 else a
            if a.ndim != 2 or a.shape[1] != 3:
                raise ParameterError(f"LafortuneBRDF.{key} must have shape (K, 3), got {a.shape}")
            arrs[key] = a
        k = {a.shape[0] for a in arrs.values()}
        if len(k) != 1:
            raise ParameterError(
                "LafortuneBRDF lobes disagree in number: "
                + ", ".join(f"{key} has {a.shape[0]}" for key, a in arrs.items())
            )
        (k,) = k
        if k > MAX_LOBES:
            raise ParameterError(f"LafortuneBRDF has {k} lobes; at most {MAX_LOBES} are supported")
        if not (np.all(np.isfinite(d)) and np.all(d >= 0)):
            raise ParameterError(f"LafortuneBRDF.diffuse_albedo = {d.tolist()} must be finite and >= 0")
        for key, a in arrs.items():
            if not np.all(np.isfinite(a)):
                raise ParameterError(f"LafortuneBRDF.{key} = {a.tolist()} must be finite")
        if np.any(arrs["n"] <= 0):
            raise ParameterError(f"LafortuneBRDF.n = {arrs['n'].tolist()} must be > 0")
        object.__setattr__(self, "diffuse_albedo", d)
        for key, a in arrs.items():
            a.setflags(write=False)
            object.__setattr__(self, key, a)
        d.setflags(write=False)

    @property
    def lobe_count(self) -> int:
        return int(self.cxy.shape[0])

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready dict of the file format."""
        return {
            "name": self.name,
            "source": self.source,
            "convention": "f = D/pi + sum_i max(0, Cxy_i*(ux*vx+uy*vy) + Cz_i*uz*vz)^n_i, local frame z = normal",
            "channels": ["R", "G", "B"],
            "diffuse_albedo": self.diffuse_albedo.tolist(),
            "lobes": [
                {"Cxy": self.cxy[i].tolist(), "Cz": self.cz[i].tolist(), "n": self.n[i].tolist()}
                for i in range(self.lobe_count)
            ],
        }


def _rgb(value: Any, what: str) -> list[float]:
    if isinstance(value, bool):
        raise ParameterError(f"{what} = {value!r} is not a number")
    if isinstance(value, (int, float)):
        return [float(value)] * 3
    if isinstance(value, list) and len(value) == 3 and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) for x in value
    ):
        return [float(x) for x in value]
    raise ParameterError(f"{what} = {value!r} must be a number or a list of 3 numbers (R, G, B)")


def load_lafortune(path: str | os.PathLike[str]) -> LafortuneBRDF:
    """Read a Lafortune coefficient file (the JSON format of ``data/brdf``, see :class:`LafortuneBRDF`).

    Raises
    ------
    ParameterError
        The file is not that format; the message names the bad entry.
    """
    with open(path, encoding="utf-8") as fh:
        try:
            doc = json.load(fh)
        except json.JSONDecodeError as exc:
            raise ParameterError(f"{os.fspath(path)}: not valid JSON ({exc})") from None
    where = os.path.basename(os.fspath(path))
    if not isinstance(doc, dict):
        raise ParameterError(f"{where}: expected a JSON object with 'diffuse_albedo' and 'lobes'")
    channels = doc.get("channels", ["R", "G", "B"])
    if [str(c).upper() for c in channels] != ["R", "G", "B"]:
        raise ParameterError(f"{where}: channels = {channels!r}; only ['R', 'G', 'B'] is supported")
    if "diffuse_albedo" not in doc or "lobes" not in doc:
        raise ParameterError(f"{where}: missing 'diffuse_albedo' or 'lobes'")
    d = _rgb(doc["diffuse_albedo"], f"{where}: diffuse_albedo")
    lobes = doc["lobes"]
    if not isinstance(lobes, list):
        raise ParameterError(f"{where}: 'lobes' must be a list of objects with Cxy, Cz, n")
    cxy, cz, n = [], [], []
    for i, lobe in enumerate(lobes):
        if not isinstance(lobe, dict):
            raise ParameterError(f"{where}: lobes[{i}] must be an object with Cxy, Cz, n")
        if "Cxy" in lobe:
            c = _rgb(lobe["Cxy"], f"{where}: lobes[{i}].Cxy")
        elif "Cx" in lobe and "Cy" in lobe:
            cx = _rgb(lobe["Cx"], f"{where}: lobes[{i}].Cx")
            cy = _rgb(lobe["Cy"], f"{where}: lobes[{i}].Cy")
            if cx != cy:
                raise ParameterError(f"{where}: lobes[{i}] is anisotropic (Cx != Cy); only Cx = Cy is supported")
            c = cx
        else:
            raise ParameterError(f"{where}: lobes[{i}] has no 'Cxy'")
        for key in ("Cz", "n"):
            if key not in lobe:
                raise ParameterError(f"{where}: lobes[{i}] has no '{key}'")
        cxy.append(c)
        cz.append(_rgb(lobe["Cz"], f"{where}: lobes[{i}].Cz"))
        n.append(_rgb(lobe["n"], f"{where}: lobes[{i}].n"))
    shape = (len(lobes), 3)
    return LafortuneBRDF(
        diffuse_albedo=np.array(d),
        cxy=np.array(cxy, dtype=np.float64).reshape(shape),
        cz=np.array(cz, dtype=np.float64).reshape(shape),
        n=np.array(n, dtype=np.float64).reshape(shape),
        name=str(doc.get("name", where)),
        source=str(doc.get("source", "")),
    )


_default_lafortune: LafortuneBRDF | None = None


def default_lafortune() -> LafortuneBRDF:
    """The bundled Marschner et al. (1999) skin fit (``data/brdf``), the thesis's BRDF1."""
    global _default_lafortune
    if _default_lafortune is None:
        res = importlib.resources.files("skinviz.data") / "brdf" / _BRDF_FILE
        with importlib.resources.as_file(res) as p:
            _default_lafortune = load_lafortune(p)
    return _default_lafortune


def lafortune_brdf_products(l_dot_v: Any, uz_vz: Any, brdf: LafortuneBRDF | None = None) -> np.ndarray:
    """``f_r`` of an isotropic Lafortune BRDF as a function of the two products it depends on.

    With ``u = L``, ``v = V`` and ``z = N`` (all unit), ``u.v - u_z v_z = L.V - (N.L)(N.V)``, so::

        f_r = D/pi + sum_i max(0, Cxy_i (l_dot_v - uz_vz) + Cz_i uz_vz) ^ n_i

    depends on the normal only through ``uz_vz = (N.L)(N.V)``, and every lobe's argument is an
    affine function of it. :func:`lafortune_brdf` is this function of ``L.V`` and ``(N.L)(N.V)``;
    :func:`lafortune_table` tabulates it for a fixed ``L.V``.

    Parameters
    ----------
    l_dot_v, uz_vz : array_like (...)
        ``L.V`` and ``(N.L)(N.V)``; they broadcast against each other.

    Returns
    -------
    (..., 3) float64
    """
    brdf = default_lafortune() if brdf is None else brdf
    uz_vz = np.asarray(uz_vz, dtype=np.float64)[..., None]
    uxy_vxy = np.asarray(l_dot_v, dtype=np.float64)[..., None] - uz_vz
    shape = np.broadcast_shapes(uz_vz.shape, uxy_vxy.shape)[:-1] + (3,)
    f = np.broadcast_to(brdf.diffuse_albedo / math.pi, shape).copy()
    for i in range(brdf.lobe_count):
        base = np.maximum(brdf.cxy[i] * uxy_vxy + brdf.cz[i] * uz_vz, 0.0)
        f += np.where(base > 0.0, np.power(base, brdf.n[i]), 0.0)
    return f


def lafortune_brdf(N: Any, L: Any, V: Any, brdf: LafortuneBRDF | None = None) -> np.ndarray:
    """The BRDF value ``f_r(u = L, v = V)`` in the local frame of ``N`` (pbrt's convention).

    Returns
    -------
    (..., 3) float64
        ``D/pi + sum_i max(0, Cxy_i (L.V - (N.L)(N.V)) + Cz_i (N.L)(N.V))^n_i`` per channel.
    """
    N, L, V = _vec(N), _vec(L), _vec(V)
    return lafortune_brdf_products(_dot(L, V), _dot(N, L) * _dot(N, V), brdf)


#: Entries of :func:`lafortune_table` (the renderer's lookup texture is this wide).
LAFORTUNE_TABLE_SIZE = 2048


@dataclass(frozen=True, eq=False)
class LafortuneTable:
    """``f_r`` of a Lafortune BRDF for one fixed ``L.V``, sampled in ``p = (N.L)(N.V)``.

    ``values[k] = lafortune_brdf_products(l_dot_v, p0 + k / (size - 1), brdf)`` for
    ``k = 0 .. size - 1``: the nodes are uniform in ``p`` over ``[p0, p0 + 1]``, which is the whole
    range of ``p`` for unit vectors (see :func:`lafortune_table`). Uniform in ``p`` means uniform in
    every lobe's argument (an affine function of ``p``), so a sharp lobe (``n = 64``) is sampled
    as finely as a broad one: ``size - 1`` steps over a lobe-argument interval of length
    ``|Cz_i - Cxy_i|`` (at most about 2 for the skin fit).

    Attributes
    ----------
    l_dot_v : float
    p0 : float
        ``(l_dot_v - 1) / 2``.
    values : (size, 3) float64
    """

    l_dot_v: float
    p0: float
    values: np.ndarray

    @property
    def size(self) -> int:
        return int(self.values.shape[0])

    def lookup(self, uz_vz: Any) -> np.ndarray:
        """Linear interpolation between the nodes (clamped to the table's range), the lookup of
        ``lafortune.glsl``: ``x = clamp(p - p0, 0, 1) (size - 1)``, ``k = min(floor(x), size - 2)``,
        ``mix(values[k], values[k + 1], x - k)``. (The shader gets the same from the GPU's linear
        filter, node ``k`` being the centre of texel ``k``.) Returns ``(..., 3)``."""
        last = self.size - 1
        x = np.clip(np.asarray(uz_vz, dtype=np.float64) - self.p0, 0.0, 1.0) * last
        k = np.minimum(np.floor(x), last - 1).astype(np.int64)
        w = (x - k)[..., None]
        return self.values[k] * (1.0 - w) + self.values[k + 1] * w


def lafortune_table(
    l_dot_v: float, brdf: LafortuneBRDF | None = None, size: int = LAFORTUNE_TABLE_SIZE
) -> LafortuneTable:
    """Tabulate ``f_r`` of ``brdf`` for a fixed ``L.V`` as a function of ``p = (N.L)(N.V)``.

    This is what the renderer's BRDF1 shader looks up instead of evaluating the lobes' ``pow``
    whenever ``L`` and ``V`` are the same for every fragment: a parallel light (its direction is a
    uniform) and an orthographic camera (``V = (0, 0, 1)`` in view space), so ``L.V = L_z`` is
    constant over the frame. Then, by :func:`lafortune_brdf_products`, ``f_r`` is a function of
    the one scalar ``p`` that the shader computes per fragment, and the lookup is exact up to the
    linear interpolation between nodes (no approximation of the model itself).

    The range of ``p`` is ``[(L.V - 1) / 2, (L.V + 1) / 2]`` for unit ``N``, ``L``, ``V``:
    ``(N.L)(N.V) = N^T S N`` with ``S = (L V^T + V L^T) / 2``, whose eigenvalues are
    ``(L.V +- 1) / 2`` and 0. Its width is always 1, so node spacing is ``1 / (size - 1)``.

    Interpolation error: at most ``max|f_r''| / (8 (size - 1)^2)``; for the bundled skin fit at
    2048 entries that is below 0.05/255 in the final colour for every ``L.V`` (tests/test_shading.py
    measures it), far inside the renderer's pixel tolerance.
    """
    size = int(size)
    if size < 2:
        raise ValueError(f"size = {size} must be at least 2")
    c = float(np.clip(l_dot_v, -1.0, 1.0))
    p0 = 0.5 * (c - 1.0)
    p = p0 + np.arange(size, dtype=np.float64) / (size - 1)
    values = lafortune_brdf_products(c, p, brdf)
    values.setflags(write=False)
    return LafortuneTable(l_dot_v=c, p0=p0, values=values)


def shade_lafortune(
    N: Any, L: Any, V: Any, brdf: LafortuneBRDF | None = None, *, light_scale: float = LIGHT_SCALE,
    slope_var: Any = 0.0,
) -> np.ndarray:
    """Eq. 4.16 with a Lafortune BRDF: ``c = 0.3 D + 0.7 light_scale f_r(L, V) max(0, N.L)``.

    ``brdf`` defaults to :func:`default_lafortune`; ``r_ambient = D`` (sec. 5.3). See the module
    docs for ``light_scale`` (pi by default). ``slope_var`` (Toksvig's ``sigma^2``, ``(...)``)
    scales the diffuse part ``D / pi`` by ``1 / (1 + sigma^2)`` (the mean normal's length); the
    lobes are not widened.
    """
    brdf = default_lafortune() if brdf is None else brdf
    N, L = _vec(N), _vec(L)
    cos_theta = np.maximum(_dot(N, L), 0.0)[..., None]
    var = np.asarray(slope_var, dtype=np.float64)[..., None]
    f = lafortune_brdf(N, L, V, brdf) - brdf.diffuse_albedo / math.pi * (var / (1.0 + var))
    return I_AMBIENT * brdf.diffuse_albedo + I_LIGHT * light_scale * f * cos_theta


# --- BRDF2: Kelemen / Szirmay-Kalos specular with d'Eon & Luebke's skin parameters ----------------


@dataclass(frozen=True, kw_only=True)
class KelemenSkinBRDF:
    """BRDF2: Lambert diffuse plus Kelemen/Szirmay-Kalos specular (GPU Gems 3 ch. 14 skin values).

    This is a published *model with published parameters*, not a second measurement: the thesis's
    BRDF2 is the second Cornell subject's Lafortune fit, which is not publicly available.

    Attributes
    ----------
    albedo : (3,) float
        Lambertian diffuse albedo, also ``r_ambient``. Default: the measured diffuse albedo ``D`` of
        the Marschner et al. fit (brdf1), so the two presets differ in their specular reflection.
    f0 : float
        Fresnel reflectance at normal incidence (0.028, skin's refractive index about 1.4).
    roughness : float
        Beckmann roughness ``m`` (0.3).
    rho_s : float
        Specular scale (0.18).
    """

    albedo: tuple[float, float, float] = (0.428425, 0.301341, 0.331054)
    f0: float = 0.028
    roughness: float = 0.3
    rho_s: float = 0.18

    def __post_init__(self) -> None:
        a = tuple(float(x) for x in self.albedo)
        if len(a) != 3 or not all(math.isfinite(x) and 0.0 <= x <= 1.0 for x in a):
            raise ParameterError(f"KelemenSkinBRDF.albedo = {self.albedo!r} must be 3 numbers in [0, 1]")
        object.__setattr__(self, "albedo", a)
        for name, lo, hi in (("f0", 0.0, 1.0), ("roughness", 1e-3, 1.0), ("rho_s", 0.0, 10.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ParameterError(f"KelemenSkinBRDF.{name} = {v!r} is out of range [{lo}, {hi}]")


def beckmann_ph(cos_alpha: Any, m: float) -> np.ndarray:
    """GPU Gems 3's ``P_H``: the Beckmann distribution times pi, ``exp(-tan^2 a / m^2) / (m^2 cos^4 a)``.

    Zero where ``cos_alpha <= 0``.
    """
    c = np.asarray(cos_alpha, dtype=np.float64)
    ok = c > 0.0
    c2 = np.where(ok, c * c, 1.0)
    tan2 = (1.0 - c2) / c2
    return np.where(ok, np.exp(-tan2 / (m * m)) / (m * m * c2 * c2), 0.0)


def schlick_fresnel(v_dot_h: Any, f0: float) -> np.ndarray:
    """Schlick's Fresnel approximation ``(1 - V.H)^5 + F0 (1 - (1 - V.H)^5)``."""
    e = np.power(np.clip(1.0 - np.asarray(v_dot_h, dtype=np.float64), 0.0, 1.0), 5)
    return e + f0 * (1.0 - e)


def kelemen_specular(
    N: Any, L: Any, V: Any, brdf: KelemenSkinBRDF = KelemenSkinBRDF(), *, slope_var: Any = 0.0
) -> np.ndarray:
    """``rho_s P_H(N.H) F(V.H) / |L+V|^2``: pi times the specular BRDF (GPU Gems 3, ``KS_Skin_Specular``
    without its ``N.L`` factor). Zero where ``N.L <= 0`` or ``N.H <= 0``. ``slope_var``
    (Toksvig's ``sigma^2``, ``(...)``) widens the roughness to ``sqrt(m^2 + sigma^2)``.

    Returns
    -------
    (...) float64
    """
    N, L, V = _vec(N), _vec(L), _vec(V)
    h = L + V
    hh = _dot(h, h)
    H = _half_vector(L, V)
    ph = beckmann_ph(_dot(N, H), np.sqrt(brdf.roughness ** 2 + np.asarray(slope_var, dtype=np.float64)))
    F = schlick_fresnel(_dot(V, H), brdf.f0)
    spec = np.where(hh > 0, ph * F / np.where(hh > 0, hh, 1.0), 0.0)
    return np.where(_dot(N, L) > 0.0, brdf.rho_s * np.maximum(spec, 0.0), 0.0)


def shade_kelemen(
    N: Any, L: Any, V: Any, brdf: KelemenSkinBRDF = KelemenSkinBRDF(), *, slope_var: Any = 0.0
) -> np.ndarray:
    """BRDF2 colour: ``c = 0.3 albedo + 0.7 (albedo + kelemen_specular) max(0, N.L)`` (eq. 4.16)."""
    N, L = _vec(N), _vec(L)
    a = np.asarray(brdf.albedo)
    cos_theta = np.maximum(_dot(N, L), 0.0)[..., None]
    spec = kelemen_specular(N, L, V, brdf, slope_var=slope_var)[..., None]
    diffuse = a / (1.0 + np.asarray(slope_var, dtype=np.float64))[..., None]  # the mean normal's
    return I_AMBIENT * a + I_LIGHT * (diffuse + spec) * cos_theta


def shade(
    N: Any,
    L: Any,
    V: Any,
    params: ShadingParams = ShadingParams(),
    *,
    brdf1: LafortuneBRDF | None = None,
    brdf2: KelemenSkinBRDF | None = None,
    slope_var: Any = 0.0,
) -> np.ndarray:
    """The colour of the lighting model ``params.lighting`` ('blinn', 'brdf1' or 'brdf2');
    ``slope_var`` (Toksvig's ``sigma^2``) widens the specular lobe of blinn and brdf2 and dims the
    diffuse term of all three as the mean normal does."""
    if params.lighting == "blinn":
        return shade_blinn(N, L, V, params, slope_var=slope_var)
    if params.lighting == "brdf1":
        return shade_lafortune(N, L, V, brdf1, slope_var=slope_var)
    return shade_kelemen(N, L, V, KelemenSkinBRDF() if brdf2 is None else brdf2, slope_var=slope_var)
