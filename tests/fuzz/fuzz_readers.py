"""Fuzz the mesh readers: random mutations of small valid files of every format, each read in a
worker process under a time and memory limit.

Every input must end in a mesh or a :class:`~skinviz.errors.SkinvizError`; a finding is any other
exception (a traceback), a worker killed by a signal (a crash in a C++ reader), an input that
takes longer than ``--timeout`` seconds (a hang) or a ``MemoryError`` (a reader that allocated
what the file could not hold). Findings are copied to ``--out`` with a note.

Usage::

    python tests/fuzz/fuzz_readers.py [--seconds 60] [--seed N] [--asan] [--out DIR]

``--asan`` runs the workers with AddressSanitizer's runtime preloaded: the C and C++ code of the
readers' libraries (VTK, NumPy) then allocates from its checked heap and its ``memcpy`` & co. are
bounds-checked (the readers themselves are Python). The last line is ``no finding`` (exit 0) or
``N findings`` (exit 1).
"""
from __future__ import annotations

import argparse
import base64
import json
import os
import random
import re
import resource
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

# --- seeds ------------------------------------------------------------------------------------


def seeds() -> dict[str, list[tuple[str, bytes, bytes | None]]]:
    """``{suffix: [(name, file bytes, companion .bin bytes or None)]}``: small valid files."""
    import bad_inputs as B

    def built(builder) -> bytes:
        with tempfile.TemporaryDirectory() as d:
            p = Path(d) / "f"
            builder(p)
            return p.read_bytes()

    obj_uv = (B.OBJ.replace("f 1 2 3\nf 2 4 3\n", "vt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\nf 1/1 2/2 3/3\nf 2/2 4/4 3/3\n")
              .encode())
    vtp_binary = (b'<?xml version="1.0"?>\n<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian">\n'
                  b'<PolyData><Piece NumberOfPoints="4" NumberOfPolys="2">\n<Points><DataArray type="Float32" '
                  b'NumberOfComponents="3" format="binary">'
                  + base64.b64encode(struct.pack("<I", 48) + struct.pack("<12f", *(c for v in B.TRI_V for c in v)))
                  + b'</DataArray></Points>\n<Polys><DataArray type="Int64" Name="connectivity" format="ascii">'
                  b'0 1 2 1 3 2</DataArray>\n<DataArray type="Int64" Name="offsets" format="ascii">3 6</DataArray>'
                  b'</Polys>\n</Piece></PolyData></VTKFile>\n')
    return {
        ".obj": [("obj", B.OBJ.encode(), None), ("obj-uv", obj_uv, None)],
        ".off": [("off", B.OFF.encode(), None)],
        ".ply": [("ply-ascii", built(B.ply()), None), ("ply-le", built(B.ply(binary=True)), None),
                 ("ply-be", built(B.ply(binary=True, big_endian=True, vtype="double")), None)],
        ".stl": [("stl-ascii", B.STL.encode(), None), ("stl-binary", built(B.stl_binary()), None)],
        ".vtk": [("vtk", B.VTK.encode(), None)],
        ".vtp": [("vtp", B.VTP.encode(), None), ("vtp-binary", vtp_binary, None)],
        ".gltf": [("gltf", B.gltf().encode(), B.GLTF_BIN)],
        ".glb": [("glb", B.glb(), None)],
    }


# --- mutations --------------------------------------------------------------------------------

INTERESTING = [b"0", b"-1", b"1", b"3", b"255", b"65535", b"2147483647", b"-2147483648", b"4294967295",
               b"10000000000", b"18446744073709551615", b"1e308", b"-1e308", b"nan", b"inf", b"1e-300", b"9" * 60,
               b"9" * 5000, b"0.5", b"-0", b"", b"x"]
INTERESTING_INTS = [0, 1, -1, 2, 3, 4, 255, 256, 65535, 65536, 2**31 - 1, 2**31, 2**32 - 1, -2**31, 10**10]
JSON_VALUES = [0, -1, 1, 3, 4, 12, 16, 252, 256, 2**31, 2**32, 2**63, 10**30, -12, 1.5, 1e308, "x", "", None, [], {},
               [0], {"count": 1}, "../../m.bin", "/etc/passwd", "data:;base64,AAAA", 5126, 5123, 5125, 5121, "VEC3",
               "SCALAR", "VEC2", True]
NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
LINES = {".obj": [b"v 0 0 0\n", b"f 1 2 3\n", b"f -1 -2 -3\n", b"vt 0 0\n", b"f 1/1 2/2 3/9\n"],
         ".off": [b"3 0 1 2\n", b"0 0 0\n"], ".ply": [b"property float x\n", b"element vertex 3\n", b"3 0 1 2\n"],
         ".stl": [b"facet normal 0 0 1\n", b"vertex 0 0 0\n", b"endloop\n", b"endfacet\n", b"outer loop\n"],
         ".vtk": [b"POINTS 3 float\n", b"POLYGONS 1 4\n", b"POINT_DATA 4\n", b"SCALARS s float 1\n"],
         ".vtp": [b'<DataArray type="Float32" NumberOfComponents="3" format="ascii">0 0 0</DataArray>',
                  b' NumberOfPoints="7"', b' compressor="vtkZLibDataCompressor"', b"<Piece>", b"</Piece>"]}


def _json_paths(node, path=()):
    yield path
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _json_paths(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _json_paths(v, path + (i,))


def mutate_json(data: bytes, rng: random.Random) -> bytes | None:
    """A structural mutation of a JSON document (a value replaced or removed), ``None`` if not JSON."""
    try:
        doc = json.loads(data)
    except ValueError:
        return None
    for _ in range(rng.randint(1, 3)):
        paths = [p for p in _json_paths(doc) if p]
        if not paths:
            break
        path = rng.choice(paths)
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        if rng.random() < 0.15 and isinstance(parent, dict):
            del parent[path[-1]]
        else:
            parent[path[-1]] = rng.choice(JSON_VALUES)
    text = json.dumps(doc)
    return text.replace('"9999"', "9" * 5000).encode()


def mutate_bytes(data: bytes, suffix: str, rng: random.Random) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(9)
        n = len(b)
        if n == 0:
            b += bytes(rng.randrange(256) for _ in range(8))
            continue
        i = rng.randrange(n)
        if op == 0:
            b[i] ^= 1 << rng.randrange(8)
        elif op == 1:
            b[i] = rng.randrange(256)
        elif op == 2:
            b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
        elif op == 3:
            del b[i: i + rng.randint(1, 32)]
        elif op == 4:
            j = min(n, i + rng.randint(1, 64))
            b[j:j] = b[i:j]
        elif op == 5:  # a number of the text replaced by an interesting one
            nums = list(NUMBER.finditer(bytes(b)))
            if nums:
                m = rng.choice(nums)
                b[m.start(): m.end()] = rng.choice(INTERESTING)
        elif op == 6 and suffix in LINES:
            b[i:i] = rng.choice(LINES[suffix])
        elif op == 7:  # an int32 / float32 of a binary format replaced
            if n >= 4:
                i = rng.randrange(0, n - 3)
                v = rng.choice(INTERESTING_INTS)
                b[i: i + 4] = struct.pack("<I" if v >= 0 else "<i", v % 2**32 if v >= 0 else v) \
                    if rng.random() < 0.7 else struct.pack("<f", rng.choice([0.0, -1.0, 1e38, float("nan"), 1e-38]))
        else:
            del b[rng.randrange(n):]
    return bytes(b)


def mutate(data: bytes, suffix: str, rng: random.Random, others: list[bytes]) -> bytes:
    if suffix == ".gltf" and rng.random() < 0.6:
        out = mutate_json(data, rng)
        if out is not None:
            return out
    if suffix == ".glb" and rng.random() < 0.5 and len(data) > 20:  # its JSON chunk, structurally
        (jlen,) = struct.unpack_from("<I", data, 12)
        js = mutate_json(data[20: 20 + jlen].rstrip(b" "), rng)
        if js is not None:
            js += b" " * (-len(js) % 4)
            rest = data[20 + jlen:]
            body = struct.pack("<II", len(js), 0x4E4F534A) + js + rest
            return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body
    if rng.random() < 0.05 and others:  # a splice of two seeds
        o = rng.choice(others)
        return data[: rng.randrange(len(data) + 1)] + o[rng.randrange(len(o) + 1):]
    return mutate_bytes(data, suffix, rng)


# --- the worker -------------------------------------------------------------------------------


def worker(memory_mb: int) -> None:
    """Read mesh paths from stdin, one a line; answer one JSON line each."""
    if memory_mb > 0:
        used = 0
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    used = int(line.split()[1]) * 1024
        resource.setrlimit(resource.RLIMIT_AS, (used + memory_mb * 2**20, resource.RLIM_INFINITY))
    import warnings

    warnings.simplefilter("ignore")  # a reader's warnings about odd meshes are no findings
    import numpy as np  # noqa: F401  (imported before the first input, so that it is not timed)
    import vtkmodules.vtkIOXML  # noqa: F401

    from skinviz.errors import SkinvizError
    from skinviz.geometry.mesh import make_mesh
    from skinviz.geometry.mesh_formats import read_mesh_file

    out = sys.stdout
    out.write(json.dumps({"ready": True}) + "\n")
    out.flush()
    for line in sys.stdin:
        path = Path(line.rstrip("\n"))
        try:
            V, F, uv = read_mesh_file(path, uv=True)
            make_mesh(V, F, name=path.name, uv=uv)
            res = {"result": "mesh"}
        except SkinvizError as exc:
            res = {"result": "refused", "message": str(exc)[:300]}
        except MemoryError:
            res = {"result": "finding", "kind": "memory", "detail": traceback.format_exc()[-3000:]}
        except Exception:  # noqa: BLE001 - every other exception is what the fuzzer looks for
            res = {"result": "finding", "kind": "traceback", "detail": traceback.format_exc()[-3000:]}
        out.write(json.dumps(res) + "\n")
        out.flush()


class Worker:
    def __init__(self, args, env) -> None:
        self.args, self.env = args, env
        self.start()

    def start(self) -> None:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--memory-mb", str(self.args.memory_mb)]
        self.err = tempfile.TemporaryFile()  # a file, not a pipe: a full pipe would block the worker
        self.p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.err,
                                  env=self.env, text=True, bufsize=1, start_new_session=True)
        line = self._line(120)
        if line is None or "ready" not in line:
            raise SystemExit(f"the fuzz worker did not start: {self._stderr()}")

    def _stderr(self) -> str:
        try:
            self.err.seek(0, os.SEEK_END)
            self.err.seek(max(0, self.err.tell() - 3000))
            return self.err.read().decode("utf-8", "replace")
        except (OSError, ValueError):
            return ""

    def _line(self, timeout: float) -> str | None:
        ready, _, _ = select.select([self.p.stdout], [], [], timeout)
        if not ready:
            return None
        return self.p.stdout.readline() or None

    def stop(self) -> str:
        try:
            os.killpg(self.p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.p.wait()
        err = self._stderr()
        self.err.close()
        return err

    def run(self, path: Path, patience: float = 1.0) -> dict:
        try:
            self.p.stdin.write(f"{path}\n")
            self.p.stdin.flush()
        except BrokenPipeError:
            pass
        line = self._line(self.args.timeout * patience)
        if line is None:
            alive = self.p.poll() is None
            err = self.stop()
            code = self.p.returncode
            self.start()
            if alive and patience == 1.0:  # a busy machine, or a hang: once more, with 6 times the time
                return self.run(path, patience=6.0)
            if alive:
                return {"result": "finding", "kind": "hang",
                        "detail": f"no answer in {self.args.timeout * patience:g} s"}
            sig = f"signal {signal.Signals(-code).name}" if code is not None and code < 0 else f"exit {code}"
            return {"result": "finding", "kind": "crash", "detail": f"worker died ({sig})\n{err}"}
        return json.loads(line)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="how long to fuzz (default 60)")
    ap.add_argument("--seed", type=int, default=None, help="random seed (default: the time)")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds one input may take (default 10)")
    ap.add_argument("--memory-mb", type=int, default=1024,
                    help="address space a worker may add for one input, MiB (default 1024; 0: no limit)")
    ap.add_argument("--asan", action="store_true", help="preload AddressSanitizer's runtime into the workers")
    ap.add_argument("--out", type=Path, default=None, help="folder for findings (default: a temporary one)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker(args.memory_mb)
        return 0
    seed = int(time.time()) if args.seed is None else args.seed
    rng = random.Random(seed)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONDONTWRITEBYTECODE": "1"}
    if args.asan:
        lib = _asan_runtime()
        if lib is None:
            print("fuzz_readers: no AddressSanitizer runtime found (gcc -print-file-name=libasan.so)", file=sys.stderr)
            return 2
        env["LD_PRELOAD"] = lib
        env["ASAN_OPTIONS"] = "detect_leaks=0:halt_on_error=1:abort_on_error=0:allocator_may_return_null=1"
        args.memory_mb = 0  # ASan reserves terabytes of address space: the limit would stop it at once
    all_seeds = seeds()
    flat = [(sfx, s) for sfx, items in all_seeds.items() for s in items]
    others = [s[1] for _, s in flat]
    work = Path(tempfile.mkdtemp(prefix="skinviz-fuzz-readers-"))
    out_dir = args.out or work / "findings"
    findings: list[dict] = []
    counts: dict[str, dict[str, int]] = {}
    w = Worker(args, env)
    t_end = time.monotonic() + args.seconds
    n = 0
    try:
        while time.monotonic() < t_end:
            suffix, (name, data, companion) = flat[n % len(flat)]  # in turn: every format as often
            case_dir = work / "case"
            shutil.rmtree(case_dir, ignore_errors=True)
            case_dir.mkdir()
            if n < len(flat):  # each seed once as it is: it must read
                mutated, comp = data, companion
            elif companion is not None and rng.random() < 0.3:
                mutated, comp = data, mutate_bytes(companion, ".bin", rng)
            else:
                mutated, comp = mutate(data, suffix, rng, others), companion
            path = case_dir / f"m{suffix}"
            path.write_bytes(mutated)
            if comp is not None:
                (case_dir / "m.bin").write_bytes(comp)
            res = w.run(path)
            kind = res["result"]
            counts.setdefault(name, {}).setdefault(kind, 0)
            counts[name][kind] += 1
            if n < len(flat) and kind != "mesh":
                res = {"result": "finding", "kind": "seed refused", "detail": res.get("message", "")}
                kind = "finding"
            if kind == "finding":
                k = len(findings)
                dest = out_dir / f"{k:03d}-{res['kind'].replace(' ', '-')}-{name}"
                dest.mkdir(parents=True, exist_ok=True)
                shutil.copytree(case_dir, dest, dirs_exist_ok=True)
                (dest / "finding.txt").write_text(f"seed {seed}, input {n}, {res['kind']}\n{res.get('detail', '')}\n")
                findings.append(res)
                print(f"finding {k}: {res['kind']} in {name} -> {dest}\n{res.get('detail', '')[-1500:]}", flush=True)
            n += 1
    finally:
        w.stop()
        shutil.rmtree(work / "case", ignore_errors=True)
        if not findings and args.out is None:
            shutil.rmtree(work, ignore_errors=True)
    print(f"fuzz_readers: seed {seed}, {n} inputs in {args.seconds:g} s"
          f"{' under AddressSanitizer' if args.asan else ''}")
    for name, c in counts.items():
        print(f"  {name:12s} " + ", ".join(f"{k} {v}" for k, v in sorted(c.items())))
    print("no finding" if not findings else f"{len(findings)} findings (in {out_dir})")
    return 0 if not findings else 1


def _asan_runtime() -> str | None:
    for cc in (os.environ.get("CC"), "gcc", "clang"):
        if not cc or not shutil.which(cc):
            continue
        r = subprocess.run([cc, "-print-file-name=libasan.so"], capture_output=True, text=True)
        lib = r.stdout.strip()
        if r.returncode == 0 and os.path.isabs(lib) and os.path.exists(lib):
            return lib
    return None


if __name__ == "__main__":
    sys.exit(main())
