"""``skinviz bench --markdown``: the performance page's sections are regenerated, its prose kept."""
import subprocess
import sys
import time

import pytest

from skinviz.bench import Row, format_table
from skinviz.bench.page import BenchPageError, write_page


def _table(title, ms):
    return format_table(title, [Row("hand 512: generate", ms, 10.0, "VTK streamlines", 4 * ms)])


def test_a_run_replaces_its_groups_sections_and_keeps_the_rest(tmp_path):
    page = tmp_path / "performance.md"
    write_page(page, {"furrows": _table("Furrows", 12.5), "geometry": _table("Geometry", 1.25)})
    text = page.read_text()
    assert text.startswith("# Performance") and "skinviz bench --markdown" in text
    assert "| hand 512: generate | 12.50 | 10 | NO | VTK streamlines 50.00 ms (4.0x) |" in text
    assert "Measured on:" in text and "logical cores" in text

    # prose a person wrote between the sections stays, the furrows figures change, geometry is kept
    prose = "How to read this table: lower is better.\n\n"
    text = text.replace("<!-- bench:geometry -->", prose + "<!-- bench:geometry -->")
    page.write_text(text)
    write_page(page, {"furrows": _table("Furrows", 7.5)})
    new = page.read_text()
    assert "How to read this table: lower is better." in new
    assert "| hand 512: generate | 7.50 | 10 | yes |" in new and "12.50" not in new
    assert "| hand 512: generate | 1.25 | 10 | yes |" in new  # the geometry group was not run: kept
    assert new.count("<!-- bench:furrows -->") == 1 and new.count("<!-- /bench:furrows -->") == 1
    assert new.count("<!-- bench:machine -->") == 1


def test_a_group_new_to_the_page_is_appended(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("# Our figures\n\nSome text.\n")
    write_page(page, {"render": _table("Rendering", 3.0)}, quick=True)
    text = page.read_text()
    assert text.startswith("# Our figures\n\nSome text.\n")
    assert text.index("<!-- bench:render -->") < text.index("| hand 512: generate | 3.00 |")
    assert "quick run" in text


@pytest.mark.parametrize("name", ["page.txt", "missing/page.md"])
def test_bad_page_paths_are_refused(tmp_path, name):
    with pytest.raises(BenchPageError):
        write_page(tmp_path / name, {"render": _table("Rendering", 3.0)})


def test_the_command_refuses_a_bad_page_before_any_benchmark(tmp_path):
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "skinviz", "bench", "--markdown", str(tmp_path / "no" / "p.md")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "does not exist" in r.stderr and "Traceback" not in r.stderr
    assert time.perf_counter() - t0 < 60  # refused up front, not after minutes of timing
    assert not (tmp_path / "no").exists()
