"""Point the ROS 2 wheels' exported CMake files at this venv's Python.

The Jazzy wheels on PyPI were built in a manylinux container and their
`share/**/*.cmake` files name that container's interpreter
(`/opt/python/cp311-cp311/include/python3.11`, `.../numpy/_core/include`).
CMake refuses to configure a package that links against them. This rewrites
those paths, in the venv only, to the running interpreter's include folder
and `numpy.get_include()`. Idempotent; prints how many files changed.
"""

from __future__ import annotations

import re
import sys
import sysconfig
from pathlib import Path

import numpy

_BUILD_PREFIX = r"/opt/python/cp3\d+-cp3\d+"
_NUMPY_INCLUDE = re.compile(_BUILD_PREFIX + r"/lib/python3\.\d+/site-packages/numpy/_core/include")
_PYTHON_INCLUDE = re.compile(_BUILD_PREFIX + r"/include/python3\.\d+")


def fix_tree(venv: Path) -> int:
    """Rewrite every affected `*.cmake` file below `venv/share`; return the count."""
    python_include = sysconfig.get_paths()["include"]
    numpy_include = numpy.get_include()
    changed = 0
    for path in (venv / "share").rglob("*.cmake"):
        text = path.read_text(encoding="utf-8")
        if "/opt/python/" not in text:
            continue
        fixed = _NUMPY_INCLUDE.sub(numpy_include, text)
        fixed = _PYTHON_INCLUDE.sub(python_include, fixed)
        if fixed != text:
            path.write_text(fixed, encoding="utf-8")
            changed += 1
    return changed


def main() -> int:
    """Fix the venv given as the only argument."""
    venv = Path(sys.argv[1])
    changed = fix_tree(venv)
    if changed:
        print(f"[setup] rewrote the Python paths of {changed} CMake files in {venv}/share")
    return 0


if __name__ == "__main__":
    sys.exit(main())
