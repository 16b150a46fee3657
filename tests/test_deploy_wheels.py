"""The BeagleBone install, checked against PyPI: which of the airborne requirements have armv7 wheels.

``pip download --platform linux_armv7l --only-binary=:all: --python-version 3.11`` for every package that
deploy/requirements-air.txt pulls in (its dependencies followed through the downloaded wheels' metadata, markers
evaluated for Linux armv7l, CPython 3.11). The set that has no wheel must be exactly what deploy/install-beaglebone.sh
takes from Debian or builds on the board: a new dependency without an armv7 wheel, or a package that gained one, fails
here. Needs PyPI (CI has it, as the development machines do): this test does not skip without it, it fails.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

pytestmark = [pytest.mark.process]

ROOT = Path(__file__).resolve().parent.parent
REQS = ROOT / "deploy" / "requirements-air.txt"
SCRIPT = ROOT / "deploy" / "install-beaglebone.sh"
#: Debian bookworm's glibc is 2.36: manylinux_2_17 .. 2_36 wheels run there, and plain linux_armv7l ones
PLATFORMS = ["linux_armv7l", "manylinux2014_armv7l", *[f"manylinux_2_{v}_armv7l" for v in range(17, 37)]]
#: Debian package -> the PyPI project it stands in for
DEBIAN_FOR = {"python3-numpy": "numpy", "python3-lz4": "lz4", "python3-zstandard": "zstandard"}
ARMV7_ENV = {**default_environment(), "platform_machine": "armv7l", "sys_platform": "linux", "os_name": "posix",
             "platform_system": "Linux", "python_version": "3.11", "python_full_version": "3.11.2",
             "implementation_name": "cpython", "platform_python_implementation": "CPython", "extra": ""}


def _requirements() -> list[Requirement]:
    lines = [ln.split("#", 1)[0].strip() for ln in REQS.read_text().splitlines()]
    return [Requirement(ln) for ln in lines if ln]


def _script_list(name: str) -> set[str]:
    m = re.search(rf'^{name}="([^"]*)"', SCRIPT.read_text(), re.M)
    assert m, f"{name}= not found in {SCRIPT.name}"
    return set(m[1].split())


def _download(req: Requirement, dest: Path) -> tuple[Requirement, Path | None, str]:
    """One requirement, no dependencies: the wheel's path, or None and pip's reason."""
    d = dest / canonicalize_name(req.name)
    d.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "pip", "download", "--disable-pip-version-check", "--no-deps", "--only-binary=:all:",
           "--python-version", "3.11", "--implementation", "cp", "-d", str(d),
           *[a for p in PLATFORMS for a in ("--platform", p)], str(req)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    wheels = sorted(d.glob("*.whl"))
    if r.returncode == 0 and wheels:
        return req, wheels[0], ""
    return req, None, (r.stderr.strip().splitlines() or ["?"])[-1]


def _requires(wheel: Path) -> list[Requirement]:
    with zipfile.ZipFile(wheel) as z:
        meta = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        text = z.read(meta).decode()
    out = []
    for line in text.splitlines():
        if line.startswith("Requires-Dist:"):
            r = Requirement(line.split(":", 1)[1].strip())
            if r.marker is None or r.marker.evaluate(ARMV7_ENV):
                out.append(r)
    return out


def resolve(reqs: list[Requirement], dest: Path) -> tuple[dict[str, Path], dict[str, str]]:
    """Every package the requirements pull in: name -> armv7 wheel, and name -> pip's reason for those without."""
    found: dict[str, Path] = {}
    missing: dict[str, str] = {}
    todo = list(reqs)
    with ThreadPoolExecutor(4) as pool:
        while todo:
            batch, todo = todo, []
            fresh = {canonicalize_name(r.name): r for r in batch
                     if canonicalize_name(r.name) not in found and canonicalize_name(r.name) not in missing}
            for req, wheel, why in pool.map(lambda r: _download(r, dest), fresh.values()):
                name = canonicalize_name(req.name)
                if wheel is None:
                    missing[name] = why
                else:
                    found[name] = wheel
                    todo += _requires(wheel)
    return found, missing


def test_requirements_air_are_deckland_dependencies():
    """requirements-air.txt = pyproject's run-time dependencies + mcap (the airborne recorder)."""
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    ours = {canonicalize_name(Requirement(d).name) for d in deps}
    air = {canonicalize_name(r.name) for r in _requirements()}
    assert air == ours | {"mcap"}, (air ^ (ours | {"mcap"}))


def test_install_script_dry_run(tmp_path):
    r = subprocess.run(["sh", str(SCRIPT), "--dry-run", "deckland-0.1.0-py3-none-any.whl"], capture_output=True,
                       text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "--system-site-packages /opt/deckland" in out
    assert "--only-binary=:all: --no-binary=msgspec -r" in out and "requirements-air.txt" in out
    for pkg in _script_list("DEBIAN_PYTHON"):
        assert pkg in out
    assert out.count("/etc/systemd/system/") == len(list((ROOT / "deploy" / "systemd" / "air").glob("*.service")))


def test_armv7_wheels_on_pypi(tmp_path):
    """Exactly the packages the install script takes from Debian or builds have no armv7 wheel; all others do."""
    found, missing = resolve(_requirements(), tmp_path)
    expected = {DEBIAN_FOR[p] for p in _script_list("DEBIAN_PYTHON")} | _script_list("BUILD_FROM_SOURCE")
    assert set(DEBIAN_FOR) >= _script_list("DEBIAN_PYTHON")
    unreachable = {n: why for n, why in missing.items() if "No matching distribution" not in why}
    assert not unreachable, f"pip could not ask PyPI (network?): {unreachable}"
    assert set(missing) == expected, (f"no armv7 wheel: {sorted(missing)}; the install script expects "
                                      f"{sorted(expected)}; wheels: {sorted(p.name for p in found.values())}")
    assert {"eclipse-zenoh", "pymavlink", "pyserial", "mcap", "lxml"} <= set(found), sorted(found)
