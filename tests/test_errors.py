"""One exception base and the command line's single error path."""
import errno
import subprocess
import sys

import pytest

from skinviz.cli import main
from skinviz.errors import SkinvizError, error_message


def test_every_user_facing_error_class_has_the_one_base_and_keeps_its_old_one():
    from skinviz.geometry.mesh import MeshError
    from skinviz.imageio import ImageIOError
    from skinviz.params import ParameterError
    from skinviz.project import ProjectError
    from skinviz.render.glsl import ShaderError
    from skinviz.sweep import SweepError
    from skinviz.wrinkles.furrows import MemoryLimitError

    for cls, old in [(MeshError, ValueError), (ParameterError, ValueError), (ProjectError, ValueError),
                     (SweepError, ValueError), (ShaderError, RuntimeError), (MemoryLimitError, MemoryError),
                     (ImageIOError, OSError)]:
        assert issubclass(cls, SkinvizError) and issubclass(cls, old), cls


def test_messages_are_never_empty():
    assert error_message(SkinvizError("")) == "SkinvizError"
    assert error_message(ValueError("")) == "ValueError"
    assert error_message(MemoryError()).startswith("out of memory")
    assert error_message(KeyError(0)) == "0"
    assert error_message(PermissionError(errno.EACCES, "Permission denied", "x.png")) == \
        "x.png: permission denied: check the file's permissions"
    assert error_message(IsADirectoryError(errno.EISDIR, "Is a directory", "out")).startswith("out: is a folder")


def _command(monkeypatch, exc):
    """Make ``skinviz params`` raise ``exc``."""
    import skinviz.cli

    def boom(args):
        raise exc

    monkeypatch.setattr(skinviz.cli, "cmd_params", boom)


@pytest.mark.parametrize("exc,text", [
    (SkinvizError(""), "skinviz: error: SkinvizError\n"),
    (FileNotFoundError(errno.ENOENT, "No such file or directory", "a/b.png"),
     "skinviz: error: a/b.png: no such file or folder\n"),
    (MemoryError(), "skinviz: error: out of memory: lower the resolution or close other programs\n"),
])
def test_user_errors_are_one_line_and_exit_code_2(monkeypatch, capsys, exc, text):
    _command(monkeypatch, exc)
    assert main(["params"]) == 2
    assert capsys.readouterr().err == text


def test_a_bug_keeps_its_traceback(monkeypatch):
    _command(monkeypatch, ZeroDivisionError("a bug"))
    with pytest.raises(ZeroDivisionError):  # the interpreter prints the traceback and exits with 1
        main(["params"])


def test_a_closed_pipe_exits_quietly():
    r = subprocess.run(f"{sys.executable} -m skinviz params | head -c 10", shell=True, capture_output=True,
                       text=True, timeout=60, executable="/bin/bash")
    assert r.stdout == "[mesh]\n  u" and r.stderr == ""
    r = subprocess.run([sys.executable, "-c", "import sys, subprocess; p = subprocess.Popen([sys.executable, '-m',"
                        " 'skinviz', 'params'], stdout=subprocess.PIPE, stderr=subprocess.PIPE); p.stdout.close();"
                        " print(p.wait(), repr(p.stderr.read().decode()))"], capture_output=True, text=True,
                       timeout=60)
    assert r.stdout.strip() == "141 ''"


def test_skinviz_warnings_are_one_line_on_the_command_line(tmp_path):
    p = tmp_path / "m.obj"
    p.write_text("v 0 0 0\nv 20 0 0\nv 0 20 0\nv 50 50 50\nf 1 2 3\n")  # vertex 4 unused
    r = subprocess.run([sys.executable, "-m", "skinviz", "info", str(p)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0
    assert r.stderr == "skinviz: warning: m.obj: dropped 1 unreferenced vertices\n"
