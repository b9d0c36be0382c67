"""The distribution installs under one import name, ``stewart``, and beside python-control.

The wheel is built from the checkout (``pip wheel``); its top level must hold the package
``stewart`` and its metadata only (not ``control``, ``validation`` or ``hil``, which other
packages own), every package folder of the checkout must be in it, and it must install and
import next to python-control, whose import name is ``control``.
"""

from __future__ import annotations

import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FOLDERS = {"stewart_model": "stewart", "control": "stewart/control",
           "validation": "stewart/validation", "hil": "stewart/hil"}

pytestmark = pytest.mark.slow  # a wheel build (the C extensions) and a fresh environment: ~1.5 min


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                    "-q", "-w", str(out), str(REPO)], check=True, capture_output=True)
    (found,) = out.glob("stewart_platform-*.whl")
    return found


def test_the_wheel_has_one_top_level_package(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert top == {"stewart"}
    meta = next(n for n in names if n.endswith(".dist-info/top_level.txt"))
    assert zipfile.ZipFile(wheel).read(meta).decode().split() == ["stewart"]


def test_every_package_folder_is_in_the_wheel(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for folder, package in FOLDERS.items():
        for init in (REPO / folder).rglob("__init__.py"):
            rel = init.relative_to(REPO / folder).as_posix()
            assert f"{package}/{rel}" in names, f"{folder}/{rel} is not packaged"
    for data in ("stewart/platforms/default.toml", "stewart/hil/PROTOCOL.md",
                 "stewart/hil/firmware_default.toml"):
        assert data in names


def test_installs_and_imports_next_to_python_control(wheel, tmp_path):
    """A fresh environment with the wheel and python-control: ``import control`` is
    python-control, ``import stewart.control`` is ours, and neither shadows the other.

    The dependencies come from this environment's site-packages through a path file (lines
    of a ``.pth`` file are added to the path, not processed as site directories, so this
    checkout's editable install does not leak in); the two packages under test are installed
    into the new environment, which comes first on its path.
    """
    env = tmp_path / "env"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env)], check=True)
    python = env / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()"
                           "['purelib'])"], check=True, capture_output=True, text=True
                          ).stdout.strip()
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", site,
                    str(wheel), "control"], check=True, capture_output=True)
    Path(site, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    code = ("import control, stewart.control, stewart.control.loop, stewart.hil.protocol, "
            "stewart.validation; "
            "assert hasattr(control, 'tf') and hasattr(control, 'lqr'), control.__file__; "
            "assert stewart.control.__file__.startswith(" + repr(site) + "); "
            "assert control.__file__.startswith(" + repr(site) + "); "
            "print(control.__name__, stewart.control.__name__)")
    run = subprocess.run([str(python), "-c", code], cwd=tmp_path, capture_output=True,
                         text=True)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["control", "stewart.control"]
