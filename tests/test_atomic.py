"""Output files are the old ones or the new, complete ones: atomic writes, sets of files replaced
together, full disks, kill -9 and Ctrl-C while the commands write, and the memory of the write."""
import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from skinviz.atomic import (
    SWITCH_SUFFIX,
    TMP_MARK,
    OutputError,
    atomic_path,
    atomic_write_bytes,
    recover_folder,
    remove_stale_temporaries,
    replace_set,
)


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "skinviz", *map(str, args)], capture_output=True, text=True,
                          timeout=300, **kw)


def popen(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "skinviz", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def leftovers(root: Path) -> list[str]:
    """Temporaries and switch records anywhere under ``root``."""
    return sorted(str(p.relative_to(root)) for p in root.rglob("*")
                  if TMP_MARK in p.name or p.name.endswith(SWITCH_SUFFIX))


def digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())
            if p.is_file() and not p.name.startswith(".")}


def image_shape(path: Path) -> tuple[int, int]:
    """(height, width) of an image read back completely with OpenImageIO (a truncated file fails)."""
    from skinviz.imageio import read_image

    a = read_image(path)
    return a.shape[:2]


def dead_pid() -> int:
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


# ------------------------------------------------------------------------------ the module itself ----

def test_a_failing_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.bin"
    path.write_bytes(b"old")
    for exc in (KeyboardInterrupt, RuntimeError, OSError):
        with pytest.raises(Exception if exc is not KeyboardInterrupt else KeyboardInterrupt):
            with atomic_path(path) as tmp:
                assert tmp.parent == tmp_path and TMP_MARK in tmp.name and tmp.suffix == ".bin"
                tmp.write_bytes(b"half a new fi")
                assert path.read_bytes() == b"old"
                raise exc("stopped")
        assert path.read_bytes() == b"old" and sorted(os.listdir(tmp_path)) == ["a.bin"]
    old = os.umask(0o027)
    try:
        atomic_write_bytes(tmp_path / "b.bin", b"new")
    finally:
        os.umask(old)
    assert (tmp_path / "b.bin").read_bytes() == b"new"
    assert os.stat(tmp_path / "b.bin").st_mode & 0o777 == 0o640  # the umask's mode, not mkstemp's 0600
    with pytest.raises(OutputError, match="is a folder"):
        atomic_write_bytes(tmp_path, b"x")


def test_temporaries_of_dead_processes_are_removed_and_those_of_running_ones_kept(tmp_path):
    dead = tmp_path / f".a.png{TMP_MARK}{dead_pid()}-00ff.png"
    alive = tmp_path / f".b.png{TMP_MARK}{os.getppid()}-00ff.png"
    dead.write_bytes(b"killed half way")
    alive.write_bytes(b"being written")
    atomic_write_bytes(tmp_path / "c.txt", b"c")
    assert not dead.exists() and alive.exists()
    os.utime(alive, (time.time() - 2 * 86400,) * 2)  # a day old: its process id may be another's now
    assert remove_stale_temporaries(tmp_path) == [alive]


def test_a_switch_killed_half_way_is_completed_by_the_next_run(tmp_path):
    """A real process is killed (SIGKILL) between two renames of a set's switch; the folder mixes the
    runs until the next write into it completes the switch from the switch record."""
    script = textwrap.dedent(f"""
        import os, signal
        from pathlib import Path
        from skinviz.atomic import replace_set
        folder = Path({str(tmp_path)!r})
        def write(files, remove=()):
            with replace_set(folder, index="index.json", remove=remove) as s:
                for name, text in files.items():
                    s.temp(name).write_text(text)
        write({{"a": "old a", "b": "old b", "c": "old c", "index.json": "old"}})
        real = os.replace
        def replace(src, dst):
            if Path(dst).name == "b":
                os.kill(os.getpid(), signal.SIGKILL)
            return real(src, dst)
        os.replace = replace
        write({{"a": "new a", "b": "new b", "index.json": "new"}}, remove=["a", "b", "c"])
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert r.returncode == -signal.SIGKILL, r.stderr
    read = lambda: {p.name: p.read_text() for p in tmp_path.iterdir() if not p.name.startswith(".")}  # noqa: E731
    assert read() == {"a": "new a", "b": "old b", "c": "old c", "index.json": "old"}  # killed in the switch
    assert (tmp_path / f".index.json{SWITCH_SUFFIX}").exists()
    assert recover_folder(tmp_path)
    assert read() == {"a": "new a", "b": "new b", "index.json": "new"} and leftovers(tmp_path) == []
    with pytest.raises(KeyboardInterrupt):  # an interrupted set leaves the folder as it was
        with replace_set(tmp_path, index="index.json") as s:
            s.temp("a").write_text("third a")
            raise KeyboardInterrupt
    assert read() == {"a": "new a", "b": "new b", "index.json": "new"} and leftovers(tmp_path) == []


# ------------------------------------------------------------------------------------ full disks ----

@pytest.fixture
def small_disk(tmp_path):
    """A 6 MiB tmpfs mounted for the test (skipped where mounting is not allowed)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=6m", "tmpfs", str(disk)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs for a full-disk test: {r.stderr.strip() or r.returncode}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def fill(disk: Path, leave: int = 8192) -> None:
    """Fill the file system of ``disk`` but ``leave`` bytes."""
    filler = disk / ".filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT, 0o644)
    try:
        while os.write(fd, b"\0" * 4096):
            pass
    except OSError:
        pass
    finally:
        os.close(fd)
    os.truncate(filler, max(0, filler.stat().st_size - leave))


FULL_DISK_COMMANDS = {
    "render": ("shot.png", ["render", "arm", "--size", "512x512", "-o"]),
    "fields": ("fields.png", ["fields", "arm", "--resolution", "256", "-o"]),
    "export": ("arm.glb", ["export", "arm", "--resolution", "256", "-o"]),
    "generate": ("maps", ["generate", "arm", "--resolution", "256", "-o"]),
}


@pytest.mark.parametrize("command", list(FULL_DISK_COMMANDS))
def test_a_full_disk_keeps_the_old_files_and_says_so(small_disk, command):
    name, args = FULL_DISK_COMMANDS[command]
    target = small_disk / name
    if command == "generate":
        r = cli("generate", "arm", "--resolution", "64", "--formats", "png", "-o", target)
        assert r.returncode == 0, r.stderr
        before = digests(target)
    else:
        target.write_bytes(b"the previous, good file")
        before = digests(small_disk)
    fill(small_disk)
    r = cli(*args, target)
    assert r.returncode == 2, r.stderr
    assert "no space left on the device" in r.stderr and "unchanged" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and "[Errno" not in r.stderr
    assert (digests(target) if command == "generate" else digests(small_disk)) == before
    assert leftovers(small_disk) == []


def test_a_sweep_on_a_full_disk_fails_its_points_cleanly(small_disk, tmp_path):
    sweep = tmp_path / "tiny.toml"
    sweep.write_text('base = "hand"\nset = ["resolution=128"]\noutputs = ["height", "metrics"]\n'
                     'sampling = "grid"\n[axes]\nscale = [0.8, 1.1]\n')
    fill(small_disk, leave=32768)
    r = cli("sweep", sweep, "-o", small_disk / "sw", "--workers", "1")
    assert r.returncode == 3, r.stderr  # the points failed; the folder stays a sweep that resumes
    assert "no space left on the device" in r.stderr and "Traceback" not in r.stderr, r.stderr
    from skinviz.sweep.store import _is_done

    for point in (small_disk / "sw" / "points").iterdir():  # no half-written point folder
        assert _is_done(point, ("height", "metrics")), point
    assert leftovers(small_disk) == [] and not [p for p in small_disk.rglob(".tmp-*")]
    json.loads((small_disk / "sw" / "sweep.json").read_text())


# ---------------------------------------------------------------------------- kill -9 and Ctrl-C ----

def wait_for_temporary(proc: subprocess.Popen, folder: Path, timeout: float = 240.0) -> bool:
    """Whether a temporary appeared in ``folder`` before ``proc`` ended."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and proc.poll() is None:
        try:
            if any(TMP_MARK in n for n in os.listdir(folder)):
                return True
        except FileNotFoundError:
            pass
        time.sleep(0.005)
    return False


def check_generate_folder(folder: Path, old: dict[str, str], sizes: set[int]) -> set[int]:
    """Every map is the old file or a complete new one; returns the sides seen."""
    seen = set()
    for name, digest in digests(folder).items():
        if name == "report.json":
            json.loads((folder / name).read_text())
            continue
        if old.get(name) == digest:
            seen.add(min(sizes))
            continue
        h, w = image_shape(folder / name)  # complete: OpenImageIO reads every row
        assert max(h, w) in sizes, (name, h, w)
        seen.add(max(h, w))
    return seen


def check_consistent(folder: Path) -> None:
    """report.json names exactly the maps in the folder, all of its grid."""
    report = json.loads((folder / "report.json").read_text())
    side = max(report["grid"]["width"], report["grid"]["height"])
    present = set(digests(folder)) - {"report.json"}
    assert present == set(report["files"].values()), (present, report["files"])
    for name in present:
        assert max(image_shape(folder / name)) == side, name
    assert leftovers(folder) == []


def test_generate_killed_while_writing_4096_maps_leaves_the_old_or_the_new_files(tmp_path):
    """kill -9 at a random moment of a 4096 generate's write over a folder from an earlier run."""
    out = tmp_path / "maps"
    r = cli("generate", "arm", "--resolution", "256", "--tiff", "-o", out)  # the earlier run: + TIFFs
    assert r.returncode == 0, r.stderr
    old = digests(out)
    seed = random.randrange(1 << 30)
    proc = popen("generate", "arm", "--resolution", "4096", "-o", out)
    try:
        assert wait_for_temporary(proc, out), proc.communicate()
        time.sleep(random.Random(seed).uniform(0.0, 6.0))
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.communicate()
    seen = check_generate_folder(out, old, {256, 4096})
    assert seen, f"seed {seed}"
    recover_folder(out)  # what the next write into the folder does first
    check_consistent(out)
    if json.loads((out / "report.json").read_text())["grid"]["width"] == 256:
        assert digests(out) == old, f"seed {seed}"


@pytest.mark.parametrize("delay", [0.0, 0.5])
def test_ctrl_c_while_generate_writes_leaves_one_run_and_no_temporaries(tmp_path, delay):
    out = tmp_path / "maps"
    r = cli("generate", "arm", "--resolution", "128", "--tiff", "-o", out)
    assert r.returncode == 0, r.stderr
    old = digests(out)
    proc = popen("generate", "arm", "--resolution", "1024", "-o", out)
    try:
        assert wait_for_temporary(proc, out), proc.communicate()
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
    finally:
        _, err = proc.communicate(timeout=120)
    assert proc.returncode in (0, 130), err
    check_consistent(out)  # without any recovery: an interrupted write cleans up after itself
    if proc.returncode == 130:
        assert "interrupted" in err and digests(out) == old


@pytest.mark.parametrize("command", ["render", "fields", "export"])
def test_render_fields_and_export_killed_at_any_moment_leave_the_old_or_the_new_file(tmp_path, command):
    name, args = FULL_DISK_COMMANDS[command]
    target = tmp_path / name
    assert cli(*args, target).returncode == 0
    new = target.read_bytes()
    target.write_bytes(b"the previous, good file")
    rng = random.Random(command)
    proc = popen(*args, target)
    try:
        assert wait_for_temporary(proc, tmp_path) or proc.returncode == 0
        time.sleep(rng.uniform(0.0, 0.02))
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.communicate()
    assert target.read_bytes() in (b"the previous, good file", new)
    cli(*args, target)  # the next run removes the killed one's temporaries
    assert leftovers(tmp_path) == [] and target.read_bytes() == new


# -------------------------------------------------------------------------------- memory ----

def test_generate_that_cannot_write_its_maps_is_refused_before_anything_is_made(tmp_path):
    """Under an address-space limit between the estimate without the writing and the estimate with
    it, a generate stops up front (exit 2, nothing written) instead of failing while writing."""
    out = tmp_path / "maps"
    script = textwrap.dedent(f"""
        import resource, os, sys
        from skinviz.cli import main, _load
        from skinviz.pipeline import Pipeline
        from skinviz.wrinkles.bounds import estimate_bytes
        import argparse
        args = argparse.Namespace(target="arm", resolution=2048, set=[], units=None, seed=None)
        tex = Pipeline(_load(args)).texture()  # what the command does before its check
        old = estimate_bytes(tex.width, tex.height, normal_maps=2)
        new = estimate_bytes(tex.width, tex.height, normal_maps=2, write_formats=("png", "exr"))
        assert new - old > 200 << 20, (old, new)
        with open("/proc/self/statm") as fh:
            vm = int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        limit = vm + (old + new) // 2
        resource.setrlimit(resource.RLIMIT_AS, (limit, resource.getrlimit(resource.RLIMIT_AS)[1]))
        sys.exit(main(["generate", "arm", "--resolution", "2048", "-o", {str(out)!r}]))
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "needs" in r.stderr and "MiB" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not out.exists()


def test_the_write_estimate_covers_what_writing_the_maps_takes(tmp_path):
    """The address space that writing 1024 x 1024 maps adds, sampled while they are written, is
    within :func:`write_bytes`."""
    script = textwrap.dedent(f"""
        import os, threading, time, dataclasses
        from skinviz.project import open_target
        from skinviz.pipeline import Pipeline
        from skinviz.imageio import write_maps
        from skinviz.wrinkles.bounds import write_bytes
        p = open_target("arm")
        pipe = Pipeline(dataclasses.replace(p, projection=p.projection.replace(resolution=1024)))
        def vm():
            with open("/proc/self/statm") as fh:
                return int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        maps = pipe.maps()
        peak, done = 0, False
        def watch():
            global peak
            while not done:
                peak = max(peak, vm())
                time.sleep(0.001)
        t = threading.Thread(target=watch)  # started first: its own stack is not the write's
        t.start()
        time.sleep(0.05)
        base = vm()
        write_maps(maps, pipe.grid(), {str(tmp_path)!r}, formats=("png", "exr"))
        done = True
        t.join()
        H, W = maps.height.shape
        print(peak - base, write_bytes(W, H, ("png", "exr")))
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    used, estimate = map(int, r.stdout.split())
    assert 0 < used <= estimate, (used >> 20, estimate >> 20)
