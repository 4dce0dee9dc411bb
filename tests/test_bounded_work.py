"""Stoppable and bounded generates: the cancel flag, Ctrl-C, work limits, byte order, the memory estimate."""
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from _synth import grid_mesh

from skinviz.params import FurrowParams, ParameterError
from skinviz.wrinkles import _furrows
from skinviz.wrinkles.furrows import (
    CancelToken,
    GenerateCancelled,
    MemoryLimitError,
    WrinkleGenerator,
    check_memory,
    rasterize_furrows,
)

HERE = Path(__file__).parent
SLOW = FurrowParams(min_width=12.0, scale=2.0)  # legal, but wide strokes: a long generate


def _slow_mesh(side=2048):
    return grid_mesh(side, side, d1=(0.9, 0.3), d2=(-0.3, 0.9), n=8)


def test_cancel_from_another_thread_stops_within_100_ms():
    tex = _slow_mesh()
    tok = CancelToken()
    when = {}

    def later():
        time.sleep(0.15)
        when["t"] = time.perf_counter()
        tok.cancel()

    threading.Thread(target=later).start()
    with pytest.raises(GenerateCancelled, match="cancelled"):
        rasterize_furrows(tex, SLOW, cancel=tok, threads=2)
    assert time.perf_counter() - when["t"] < 0.1
    # the token is reusable once reset; an uncancelled run is unaffected by the flag's existence
    tok.reset()
    small = grid_mesh(64, 48, d1=(1.0, 0.2), n=4)
    a = rasterize_furrows(small, FurrowParams(seed=3), cancel=tok).height0
    b = rasterize_furrows(small, FurrowParams(seed=3)).height0
    assert np.array_equal(a, b)


def test_cancelled_generate_keeps_the_previous_maps():
    tex = grid_mesh(512, 512, d1=(0.9, 0.3), d2=(-0.3, 0.9), n=8)
    gen = WrinkleGenerator(tex)
    first = gen.generate(FurrowParams(seed=1))
    h = first.height.copy()
    tok = CancelToken()
    tok.cancel()
    with pytest.raises(GenerateCancelled):
        gen.generate(FurrowParams(seed=2), cancel=tok)
    assert gen.maps is first and np.array_equal(gen.maps.height, h)


def test_ctrl_c_stops_a_generate_on_the_main_thread():
    code = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(HERE)!r})
        from _synth import grid_mesh
        from skinviz.params import FurrowParams
        from skinviz.wrinkles.furrows import rasterize_furrows
        tex = grid_mesh(3072, 3072, d1=(0.9, 0.3), d2=(-0.3, 0.9), n=8)
        print("ready", flush=True)
        try:
            for _ in range(50):
                rasterize_furrows(tex, FurrowParams(min_width=12.0, scale=2.0))
        except KeyboardInterrupt:
            print("interrupted", time.perf_counter(), flush=True)
            sys.exit(7)
    """)
    with subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True) as proc:
        try:
            assert proc.stdout.readline().strip() == "ready"
            time.sleep(0.5)
            sent = time.perf_counter()
            proc.send_signal(signal.SIGINT)
            line = proc.stdout.readline().split()
            assert proc.wait(timeout=10) == 7 and line[0] == "interrupted"
            assert float(line[1]) - sent < 0.1  # perf_counter is system-wide (CLOCK_MONOTONIC)
        finally:
            proc.kill()


@pytest.mark.parametrize("changes, match", [
    (dict(length0=0.0, length1=0.0, limit0=1000.0, limit1=1000.0, min_width=16.0), "f_length"),
    (dict(width0=100.0, width1=100.0, density0=0.0, density1=0.0, scale=2.0), "f_width"),
    (dict(length0=0.1, length1=0.0), "at least 0.5"),
])
@pytest.mark.serial
def test_parameters_whose_work_would_explode_are_refused_up_front(changes, match):
    tex = grid_mesh(128, 128, d1=(1.0, 0.0), n=4)
    t0 = time.perf_counter()
    with pytest.raises(ParameterError, match=match):
        rasterize_furrows(tex, FurrowParams(**changes))
    assert time.perf_counter() - t0 < 0.5


def test_big_endian_buffers_are_refused_not_read_as_native():
    uv = np.array([[0, 0], [8, 0], [0, 8]], dtype=">f8")
    faces = np.array([[0, 1, 2]], dtype=np.int32)
    with pytest.raises(TypeError, match="kind"):
        _furrows.face_ids(uv, faces, 8, 8, False, np.empty((8, 8), np.int32))
    with pytest.raises(TypeError, match="kind"):
        _furrows.face_ids(uv.astype("<f8"), faces.astype(">i4"), 8, 8, False, np.empty((8, 8), np.int32))
    out = np.empty((8, 8), np.int32)
    _furrows.face_ids(uv.astype("<f8"), faces, 8, 8, False, out)  # native order is accepted
    assert (out >= 0).any()


def test_memory_estimate_is_within_10_percent_of_the_measured_peak():
    code = textwrap.dedent("""
        import gc, os
        from skinviz.project import load_preset
        from skinviz.pipeline import Pipeline
        from skinviz.wrinkles.furrows import WrinkleGenerator, estimate_bytes
        p = load_preset("hand")
        # the thesis's planar layout: building an atlas (not cached in a fresh test folder) would set
        # the process's peak before the generate
        p = p.replace(projection=p.projection.replace(resolution=4096, kind="planar"))
        tex = Pipeline(p).texture()
        gen = WrinkleGenerator(tex)
        gc.collect()
        # the resident size now (not the peak so far, which earlier stages may have set), and the
        # peak counted from here: Linux's ru_maxrss starts from the parent's size at fork, so the
        # peak is VmHWM, reset by clear_refs
        base = int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        for seed in (0, 1):  # two generates: the generator's two noise-free buffers
            _ = gen.generate(p.furrows.replace(seed=seed)).tangent_normal
        hwm = [ln for ln in open("/proc/self/status") if ln.startswith("VmHWM:")][0]
        peak = int(hwm.split()[1]) * 1024
        print(peak - base, estimate_bytes(tex.width, tex.height, normal_maps=2, threads=gen.threads))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    measured, estimate = map(int, out.stdout.split())
    assert abs(measured - estimate) <= 0.1 * measured, (measured, estimate)


def test_memory_check_honours_the_address_space_rlimit():
    code = textwrap.dedent("""
        import resource
        from skinviz.wrinkles.furrows import MemoryLimitError, check_memory
        resource.setrlimit(resource.RLIMIT_AS, (3 << 30, resource.RLIM_INFINITY))
        try:
            check_memory(8192, 8192)
        except MemoryLimitError as exc:
            print("refused:", exc)
        else:
            print("admitted")
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.startswith("refused:") and "MiB" in out.stdout, out.stdout + out.stderr


def test_memory_check_refuses_with_the_bytes_needed(monkeypatch):
    import skinviz.wrinkles.bounds as fw

    monkeypatch.setattr(fw, "_available_bytes", lambda: 1 << 20)
    with pytest.raises(MemoryLimitError, match="needs .* MiB"):
        check_memory(4096, 4096)
    assert os.cpu_count()
