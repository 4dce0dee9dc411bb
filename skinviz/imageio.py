"""Export and import of the generated maps through OpenImageIO.

Images are written as they are indexed, row 0 at the top (largest ``t``). Formats:

* height: 16-bit grey PNG (``round(clip(h, 0, 1) * 65535)``), 32-bit float EXR (exact), optionally
  32-bit float TIFF (exact);
* normal maps: 16-bit RGB PNG of ``(n + 1) / 2`` (see :mod:`skinviz.wrinkles.normalmap` for the tangent-space
  convention), optionally 16-bit RGB TIFF; the float values themselves go to EXR on request.

Heights and normal maps are data, not colour: they are written with ``data=True``, which leaves out
the colour-space tags (PNG's ``sRGB``, ``gAMA`` and ``cHRM`` chunks) so that other programs do not
decode them as sRGB colour. Rendered images keep the sRGB tags.

Every file is written atomically (:mod:`skinviz.atomic`): an image under a temporary name renamed
into place when complete, a generate's maps and ``report.json`` replaced together (the previous
run's files that the new one does not write are removed), so that a folder never mixes two runs.
"""
from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from skinviz.errors import SkinvizError
from skinviz.params import ParameterError

HEIGHT_FORMATS = ("png", "exr", "tif")


class ImageIOError(SkinvizError, OSError):
    """OpenImageIO could not write or read a file (its own message is included)."""


def _oiio():
    import OpenImageIO as oiio  # imported lazily: importing skinviz stays light

    return oiio


_BLOCK_ROWS = 64  # rows converted at a time: the conversion's temporaries stay small


def _pixels(pixels: np.ndarray, dtype: str, encode=None):
    """``(data, OpenImageIO format)`` of an (H, W) or (H, W, C) array for ``dtype``: ``uint16`` /
    ``uint8`` scale values in [0, 1] to the integer range and round (an array already of that
    integer type is kept as it is), ``float`` (32-bit) and ``half`` convert. ``encode``, if given,
    maps a block of rows (float64) to the values to store; integer conversions go a block of rows
    at a time, so that their float temporaries stay small."""
    oiio = _oiio()
    a = np.asarray(pixels)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or a.shape[2] not in (1, 2, 3, 4) or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"image array has shape {np.shape(pixels)}; expected (H, W) or (H, W, 1..4)")
    if dtype in ("uint16", "uint8"):
        int_type, top = (np.uint16, 65535.0) if dtype == "uint16" else (np.uint8, 255.0)
        if a.dtype == int_type and encode is None:
            data = a
        else:
            data = np.empty(a.shape, dtype=int_type)
            for r in range(0, a.shape[0], _BLOCK_ROWS):
                b = a[r:r + _BLOCK_ROWS].astype(np.float64)
                if encode is not None:
                    b = encode(b)
                np.nan_to_num(b, copy=False, nan=0.0)
                np.clip(b, 0.0, 1.0, out=b)
                b *= top
                np.round(b, out=b)
                data[r:r + _BLOCK_ROWS] = b
        fmt = oiio.UINT16 if dtype == "uint16" else oiio.UINT8
    elif dtype == "float":
        data = np.ascontiguousarray(a, dtype=np.float32)
        fmt = oiio.FLOAT
    elif dtype == "half":
        data = np.ascontiguousarray(a, dtype=np.float16)
        fmt = oiio.HALF
    else:
        raise ValueError(f"dtype = {dtype!r}; expected uint16, uint8, float or half")
    return np.ascontiguousarray(data), fmt


def write_image(path: str | os.PathLike, pixels: np.ndarray, dtype: str = "uint16", *, data: bool = False,
                direct: bool = False, encode=None) -> Path:
    """Write an (H, W) or (H, W, C) array (format from the extension). ``dtype``: ``uint16``
    (values in [0, 1] are scaled to 0..65535 and rounded), ``uint8``, ``float`` (32-bit) or
    ``half``; an array already of the integer ``dtype`` is written as it is. ``data``: the pixels
    are data (heights, normals), written without colour-space tags (no sRGB / gAMA / cHRM chunks
    in a PNG). This and :func:`encode_image` are skinviz's only image writers.

    The file is written atomically (:func:`skinviz.atomic.atomic_path`: a temporary in the same
    folder renamed into place when complete; on any failure the previous file is unchanged and a
    full disk raises :class:`~skinviz.atomic.OutputError`). ``direct``: write ``path`` itself (a
    temporary the caller renames). ``encode``: see :func:`_pixels`."""
    path = Path(path)
    buf, fmt = _pixels(pixels, dtype, encode)
    if direct:
        _write_oiio(path, buf, fmt, data)
        return path
    from skinviz.atomic import atomic_path

    with atomic_path(path) as tmp:
        _write_oiio(tmp, buf, fmt, data)
    return path


def _write_oiio(path: Path, buf: np.ndarray, fmt, data: bool) -> None:
    oiio = _oiio()
    h, w, c = buf.shape
    out = oiio.ImageOutput.create(str(path))
    if out is None:
        raise ImageIOError(f"OpenImageIO cannot write {path}: {oiio.geterror()}")
    spec = oiio.ImageSpec(w, h, c, fmt)
    if data:
        spec.attribute("oiio:ColorSpace", "raw")  # OpenImageIO's name for untagged data
    if not out.open(str(path), spec):
        raise ImageIOError(f"OpenImageIO cannot open {path} for writing: {out.geterror()}")
    ok = out.write_image(buf)
    ok = out.close() and ok
    # a short write (full disk, file-size limit) shows only in the error text, as "Write error at
    # position ..."; other text can be benign (TIFF's Exif directory), so only that one counts
    err = out.geterror()
    if not ok or "write error" in err.lower():
        raise ImageIOError(f"OpenImageIO failed writing {path}: {err.strip().splitlines()[0] if err else '?'}")


def encode_image(pixels: np.ndarray, ext: str = "png", dtype: str = "uint16", *, data: bool = False) -> bytes:
    """The bytes of the file :func:`write_image` would write with extension ``ext`` (``png``,
    ``exr``, ``tif``, ...), for sending over the wire (sweep workers) instead of writing here."""
    from skinviz.atomic import TMP_MARK, remove_stale_temporaries

    ext = ext.lstrip(".")
    fd, tmp = tempfile.mkstemp(prefix=f".encode{TMP_MARK}{os.getpid()}-", suffix=f".{ext}")
    os.close(fd)
    try:
        write_image(tmp, pixels, dtype, data=data, direct=True)
        return Path(tmp).read_bytes()
    finally:
        os.unlink(tmp)
        remove_stale_temporaries(Path(tmp).parent, min_age_s=3600.0)  # those of killed processes


def read_image(path: str | os.PathLike, dtype: str | None = None) -> np.ndarray:
    """Read an image as (H, W) (one channel) or (H, W, C). ``dtype=None`` keeps the file's own
    type (uint16 PNG/TIFF -> uint16, EXR -> float32 / float16); ``"float"`` converts to float32
    (integers scaled to [0, 1])."""
    oiio = _oiio()
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise ImageIOError(f"OpenImageIO cannot read {path}: {oiio.geterror()}")
    try:
        spec = inp.spec()
        if dtype == "float":
            fmt = oiio.FLOAT
        elif dtype is None:
            fmt = spec.format
        else:
            fmt = {"uint16": oiio.UINT16, "uint8": oiio.UINT8, "half": oiio.HALF}[dtype]
        a = inp.read_image(fmt)
    finally:
        inp.close()
    if a is None:
        raise ImageIOError(f"OpenImageIO failed reading {path}: {oiio.geterror()}")
    a = np.asarray(a)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    return a


def write_height(path: str | os.PathLike, h: np.ndarray, *, direct: bool = False) -> Path:
    """Height field: 16-bit PNG for ``.png``, float EXR / TIFF for ``.exr`` / ``.tif`` (atomically,
    or straight to ``path`` with ``direct``)."""
    suffix = Path(path).suffix.lower()
    h = np.asarray(h)
    if h.ndim != 2:
        raise ValueError(f"height field has shape {h.shape}; expected (H, W)")
    if suffix == ".png":
        return write_image(path, h, "uint16", data=True, direct=direct)
    if suffix in (".exr", ".tif", ".tiff"):
        return write_image(path, h, "float", data=True, direct=direct)
    raise ValueError(f"height format {suffix!r} not supported; use .png, .exr or .tif")


def _encode_normals(block: np.ndarray) -> np.ndarray:
    block += 1.0
    block *= 0.5
    return block


def write_normals(path: str | os.PathLike, n: np.ndarray, *, direct: bool = False) -> Path:
    """Normal map (H, W, 3) unit vectors: 16-bit PNG / TIFF of ``(n + 1) / 2``; EXR keeps floats
    (atomically, or straight to ``path`` with ``direct``)."""
    n = np.asarray(n)
    if n.ndim != 3 or n.shape[2] != 3:
        raise ValueError(f"normal map has shape {n.shape}; expected (H, W, 3)")
    suffix = Path(path).suffix.lower()
    if suffix in (".png", ".tif", ".tiff"):
        return write_image(path, n, "uint16", data=True, direct=direct, encode=_encode_normals)
    if suffix == ".exr":
        return write_image(path, n, "float", data=True, direct=direct)
    raise ValueError(f"normal map format {suffix!r} not supported; use .png, .tif or .exr")


def quantize16(a: np.ndarray) -> np.ndarray:
    """What a 16-bit PNG stores for values in [0, 1]."""
    return np.round(np.clip(np.asarray(a, dtype=np.float64), 0.0, 1.0) * 65535.0).astype(np.uint16)


def _json_default(o: Any):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def check_formats(formats: Iterable[str], tiff: bool = False) -> list[str]:
    """The height-field formats asked for, normalised (``".EXR"`` -> ``"exr"``); refuses unknown ones."""
    fmts = [f.lower().lstrip(".") for f in formats]
    if tiff and "tif" not in fmts:
        fmts.append("tif")
    bad = [f for f in fmts if f not in HEIGHT_FORMATS]
    if bad:
        raise ParameterError(f"formats {bad!r} not supported; choose from {', '.join(HEIGHT_FORMATS)}")
    return fmts


def write_maps(
    maps,
    grid: dict[str, Any],
    outdir: str | os.PathLike,
    *,
    formats: Iterable[str] = ("png", "exr"),
    tiff: bool = False,
    extra: dict[str, Any] | None = None,
    prefix: str = "",
    files_extra: dict[str, bytes] | None = None,
) -> dict[str, Any]:
    """Write a generate's maps and ``report.json`` to ``outdir`` (nothing is computed here but the
    lazily made tangent-space normal map).

    Parameters
    ----------
    maps : WrinkleMaps
        What :meth:`skinviz.pipeline.Pipeline.maps` (or a WrinkleGenerator) returned.
    grid : dict
        The texture grid, for the report: ``width``, ``height``, ``periodic``, ``texel_size``, and
        ``threads``.
    outdir : path
        Created if missing.
    formats : iterable of {"png", "exr", "tif"}
        Height-field formats; normal maps are always 16-bit PNG (plus TIFF with ``"tif"`` or
        ``tiff=True``, plus float EXR with ``"exr"``).
    tiff : bool
        Also write TIFFs (same as adding ``"tif"`` to ``formats``).
    extra : dict, optional
        Merged into the report (e.g. the project path, the CLI's arguments).
    prefix : str
        Prefix of the file names.
    files_extra : dict of str to bytes, optional
        More files (name: content) written with the maps and listed in the report
        (``project.json``).

    Returns
    -------
    dict
        The report written to ``report.json``: parameters, grid, timings, furrow count, coverage,
        memory estimate and the files written.
    """
    from skinviz.atomic import replace_set
    from skinviz.wrinkles.bounds import check_memory

    fmts = check_formats(formats, tiff)
    params = maps.params
    out = Path(outdir)
    check_memory(maps.height.shape[1], maps.height.shape[0], only_write=True, write_formats=fmts)
    tw = time.perf_counter()
    files: dict[str, str] = {}
    index = f"{prefix}report.json"
    with replace_set(out, index=index, remove=_previous_files(out / index)) as fileset:

        def put(key: str, writer, value) -> None:
            name = f"{prefix}{key}"
            writer(fileset.temp(name), value, direct=True)
            files[key] = name

        for f in fmts:
            put(f"height.{f}", write_height, maps.height)
        if "exr" in fmts:
            put("height_noise_free.exr", write_height, maps.height0)
        put("normal.png", write_normals, maps.normal)
        put("normal_tangent.png", write_normals, maps.tangent_normal)
        if "tif" in fmts:
            put("normal.tif", write_normals, maps.normal)
            put("normal_tangent.tif", write_normals, maps.tangent_normal)
        if "exr" in fmts:
            put("normal.exr", write_normals, maps.normal)
            put("normal_tangent.exr", write_normals, maps.tangent_normal)
        for name, data in (files_extra or {}).items():
            with open(fileset.temp(f"{prefix}{name}"), "wb") as fh:
                fh.write(data)
            files[name] = f"{prefix}{name}"
        report = _report(maps, grid, params, files, time.perf_counter() - tw, extra)
        with open(fileset.temp(index), "w", encoding="utf-8") as fh:
            fh.write(json.dumps(report, indent=2, default=_json_default) + "\n")
    return report


def _previous_files(report_path: Path) -> list[str]:
    """The files a previous run's report names (removed when the new set is in place)."""
    try:
        doc = json.loads(report_path.read_bytes())
        names = list(doc.get("files", {}).values()) if doc.get("format") == "skinviz-generate-report" else []
    except (OSError, ValueError, AttributeError):
        return []
    return [n for n in names if isinstance(n, str) and n and "/" not in n and not n.startswith(".")]


def _report(maps, grid, params, files: dict[str, str], write_s: float, extra) -> dict[str, Any]:
    from skinviz.wrinkles.bounds import estimate_bytes

    H, W = maps.height.shape
    report: dict[str, Any] = {
        "format": "skinviz-generate-report",
        "version": 1,
        "grid": {"width": W, "height": H, "periodic": bool(grid["periodic"]), "texel_size": float(grid["texel_size"])},
        "parameters": params.to_dict(),
        "furrows": maps.stats["furrows"],
        "segments": maps.stats["segments"],
        "coverage": maps.stats["coverage"],
        "mesh_texels": maps.stats["mesh_texels"],
        "fields": maps.stats["fields"],
        "timings_s": {**maps.timings, "write": write_s},
        "memory_estimate_bytes": estimate_bytes(W, H, normal_maps=2,
                                                write_formats=[k.rsplit(".", 1)[-1] for k in files
                                                               if k.startswith(("height.", "normal"))]),
        "threads": grid["threads"],
        "normal_map_convention": "texture frame (e_s, e_t, e_n) and tangent space T=dP/ds, B=N x T (OpenGL/Blender Y+),"
                                 " encoded (n+1)/2, row 0 = top",
        "files": files,
    }
    if extra:
        report.update(extra)
    return report
