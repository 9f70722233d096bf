# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""ament_flake8 and ament_pep257, as `colcon test` runs them in a ROS package (test/test_flake8.py style).

flake8 uses ament's own settings at 120 columns (setup.cfg [flake8]); pep257 the ament convention
with D213 ignored (summaries start on the docstring's first line, scipy style). Tests are flake8-checked
only.
"""
import pytest

from ros_utils import REPO

CODE = ["salsa_ros", "launch", "bench"]


def test_flake8():
    from ament_flake8.main import main_with_errors
    rc, errors = main_with_errors(argv=["--config", str(REPO / "setup.cfg"), *[str(REPO / p) for p in CODE],
                                        str(REPO / "tests")])
    assert rc == 0, f"{len(errors)} flake8 error(s):\n" + "\n".join(errors[:50])


def test_pep257():
    from ament_pep257.main import main
    rc = main(argv=["--add-ignore", "D213", "--", *[str(REPO / p) for p in CODE]])
    assert rc == 0, "pep257 errors (see the output above)"


@pytest.mark.parametrize("bad, tool", [('def f(x):\n    y = 1\n    return x\n', "flake8"),
                                       ('def f():\n    """returns one"""\n    return 1\n', "pep257")])
def test_the_linters_do_catch_errors(tmp_path, bad, tool):
    p = tmp_path / "bad.py"
    p.write_text(bad)
    if tool == "flake8":
        from ament_flake8.main import main_with_errors
        rc, errors = main_with_errors(argv=["--config", str(REPO / "setup.cfg"), str(p)])
        assert rc != 0 and any("F841" in e for e in errors)
    else:
        from ament_pep257.main import main
        assert main(argv=["--add-ignore", "D213", "--", str(p)]) != 0


def test_flake8_gives_the_same_answer_from_any_directory(tmp_path):
    """per-file-ignores patterns are resolved against the working directory (112 errors from elsewhere before)."""
    import subprocess
    import sys
    for cwd in (tmp_path, REPO / "salsa_ros" / "runtime"):  # the root is test_flake8's
        out = subprocess.run([sys.executable, "-m", "flake8", "--config", str(REPO / "setup.cfg"),
                              *[str(REPO / p) for p in CODE], str(REPO / "tests")],
                             cwd=cwd, capture_output=True, text=True, timeout=600)
        assert out.returncode == 0, f"from {cwd}:\n{out.stdout[-3000:]}"
