"""Compiled cores for the lockstep sweep (`deckland envelope`): optional, built with mypyc, the pure Python the truth.

``make speedups`` (run by ``make setup`` when a C compiler is present) compiles :data:`MODULES` (the simulator, the
relay's parser, the estimator, fsm, controller and gateway cores, the bus, the lockstep's run loop) from their
unchanged Python source into ``deckland/_compiled/`` (gitignored) with a manifest of each source file's SHA-256. Nothing imports them by itself:
:func:`enable`, called by ``deckland envelope`` (and its workers) and ``bench/bench_envelope.py`` before the cores are
imported, puts a finder in front of the import system that serves the compiled modules, and only if every one of
them was built from the source that is there now (a module edited since the build: all pure Python, and a warning
saying to run ``make speedups``). The services, the tests and everything else import the pure modules;
``tests/test_speedups.py`` flies the golden landings with the compiled cores and requires the same results.

    python -m deckland.speedups build    # needs mypy (dev extra) and a C compiler
    python -m deckland.speedups status
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import logging
import sys
from collections.abc import Sequence
from importlib.machinery import ModuleSpec
from pathlib import Path
from types import ModuleType

log = logging.getLogger(__name__)

#: the modules compiled (installed names). Not compiled: classes deriving from msgspec.Struct (messages, params, deck,
#: lockstep's LockstepParams), which mypyc cannot compile
MODULES: tuple[str, ...] = (
    "deckland.shared.angles",
    "deckland.shared.geodesy",
    "deckland.shared.timebase",
    "deckland.shared.flare",
    "deckland.shared.rtk",
    "deckland.shared.bus",
    "deckland.services.sim.ardupilot_params",
    "deckland.services.sim.autopilot",
    "deckland.services.sim.contact",
    "deckland.services.sim.gnss",
    "deckland.services.sim.rtklib_format",
    "deckland.services.sim.scripting",
    "deckland.services.sim.ship",
    "deckland.services.sim.vehicle",
    "deckland.services.sim.waves",
    "deckland.services.sim.wind",
    "deckland.services.sim.world",
    "deckland.services.rtk_relay.parsers",
    "deckland.services.rtk_relay.convert",
    "deckland.services.rtk_relay.core",
    "deckland.services.estimator.forecast",
    "deckland.services.estimator.core",
    "deckland.services.controller.core",
    "deckland.services.fsm.policies",
    "deckland.services.fsm.core",
    "deckland.services.gateway.ardupilot",
    "deckland.services.gateway.ap_params",
    "deckland.services.gateway.core",
    "deckland.services.gateway.lockstep",
    "deckland.lockstep_core",
)
#: mypyc's group: the compiled code of all modules lives in one shared library, ``<GROUP>__mypyc``
GROUP = "deckland_cores"
BUILD_DIR = Path(__file__).resolve().parent / "_compiled"
MANIFEST = BUILD_DIR / "manifest.json"


def source_file(module: str) -> Path:
    """The pure module's source file, as the import system finds it without the compiled finder."""
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None or not spec.origin.endswith(".py"):
        raise ModuleNotFoundError(f"no Python source for {module}")
    return Path(spec.origin)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class _Finder(importlib.abc.MetaPathFinder):
    def __init__(self, files: dict[str, Path]) -> None:
        self.files = files

    def find_spec(self, fullname: str, path: Sequence[str] | None = None,
                  target: ModuleType | None = None) -> ModuleSpec | None:
        f = self.files.get(fullname)
        if f is None:
            return None
        return importlib.util.spec_from_file_location(fullname, f)


_finder: _Finder | None = None
_decided: bool | None = None  # what the first enable() found (later calls return it)


def check() -> tuple[dict[str, Path] | None, str]:
    """(module -> compiled file, "") when the build is complete and current, else (None, why not)."""
    if not MANIFEST.is_file():
        return None, "not built (make speedups)"
    try:
        man = json.loads(MANIFEST.read_text())
    except (OSError, ValueError) as exc:
        return None, f"unreadable manifest ({exc})"
    if man.get("python") != sys.implementation.cache_tag or man.get("modules", {}).keys() != set(MODULES):
        return None, "built for another Python or module list (make speedups)"
    files: dict[str, Path] = {}
    stale = []
    for mod, entry in man["modules"].items():
        try:
            if _sha256(source_file(mod)) != entry["sha256"]:
                stale.append(mod)
        except (OSError, ModuleNotFoundError):
            stale.append(mod)
        files[mod] = BUILD_DIR / entry["file"]
    if stale:
        return None, f"out of date ({', '.join(stale)} changed since the build; make speedups)"
    files[f"{GROUP}__mypyc"] = BUILD_DIR / man["library"]
    missing = [str(f) for f in files.values() if not f.is_file()]
    if missing:
        return None, f"incomplete build ({len(missing)} files missing; make speedups)"
    return files, ""


def enable() -> bool:
    """Serve the compiled cores to the imports that follow, if they are built from the current source; True when
    they are (or already were) in use. Call it before anything imports a core (a module imported pure stays
    pure: then this returns False)."""
    global _finder, _decided
    if _decided is not None:
        return _decided
    _decided = False
    if any(m in sys.modules for m in MODULES):
        log.info("compiled cores not used: the pure modules are already imported")
        return False
    files, why = check()
    if files is None:
        if MANIFEST.is_file():
            log.warning("compiled cores not used, pure Python: %s", why)
        return False
    _finder = _Finder(files)
    sys.meta_path.insert(0, _finder)
    _decided = True
    return True


def pure() -> None:
    """Decide for the pure Python: :func:`enable` returns False from now on (unless it has already enabled)."""
    global _decided
    if _decided is None:
        _decided = False


def active() -> bool:
    """True when the cores imported so far are the compiled ones."""
    mod = sys.modules.get("deckland.services.sim.world")
    return mod is not None and not str(getattr(mod, "__file__", "")).endswith(".py")


def build(*, jobs: int = 2, verbose: bool = False) -> int:
    """Compile :data:`MODULES` into :data:`BUILD_DIR` (mypyc, needs mypy and a C compiler); 0 when done."""
    import os
    import shutil
    import tempfile

    try:
        from mypyc.build import mypycify
        from setuptools import setup
    except ImportError as exc:
        print(f"deckland speedups: {exc.name} missing (pip install -e '.[dev]')", file=sys.stderr)
        return 2
    sources = {m: source_file(m) for m in MODULES}
    with tempfile.TemporaryDirectory(prefix="deckland-speedups-") as tmp:
        # mypy cannot follow the editable install's package-dir mapping: lay the package out as installed (as
        # `make typecheck` does), with symlinks to the source folders
        tree = Path(tmp, "src")
        top = Path(source_file("deckland.cli")).parent
        (tree / "deckland").mkdir(parents=True)
        for f in top.iterdir():
            if f.name not in ("__pycache__", "_compiled"):
                os.symlink(f, tree / "deckland" / f.name)
        for pkg in ("deckland.shared", "deckland.services", "deckland.groundstation"):
            d = source_file(pkg).parent
            link = tree / "deckland" / pkg.split(".")[1]
            if not link.exists():
                os.symlink(d, link)
        paths = [str(tree / Path(*m.split("."))) + ".py" for m in MODULES]
        out, tmpdir = Path(tmp, "out"), Path(tmp, "build")
        cwd = os.getcwd()
        try:
            # mypy reads its configuration from the current folder: the repository's pyproject.toml
            os.chdir(top.parent if (top.parent / "pyproject.toml").is_file() else tmp)
            exts = mypycify(["--no-warn-unused-configs", *paths], opt_level="3", group_name=GROUP,
                            target_dir=str(Path(tmp, "c")), verbose=verbose)
            os.chdir(tmp)  # setuptools reads a pyproject.toml in the current folder: not the repository's
            setup(name="deckland-speedups", ext_modules=exts,
                  script_args=["-q", "build_ext", "--build-lib", str(out), "--build-temp", str(tmpdir),
                               "--parallel", str(jobs)])
        except SystemExit as exc:
            if exc.code not in (None, 0):
                print(f"deckland speedups: build failed ({exc.code})", file=sys.stderr)
                return 1
        finally:
            os.chdir(cwd)
        suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
        shutil.rmtree(BUILD_DIR, ignore_errors=True)
        BUILD_DIR.mkdir(parents=True)
        man: dict[str, object] = {"python": sys.implementation.cache_tag, "library": f"{GROUP}__mypyc{suffix}"}
        shutil.copy2(out / f"{GROUP}__mypyc{suffix}", BUILD_DIR / f"{GROUP}__mypyc{suffix}")
        mods: dict[str, dict[str, str]] = {}
        for m in MODULES:
            rel = Path(*m.split(".")[1:]).with_suffix(suffix)  # without the deckland/ prefix
            src = out / "deckland" / rel
            (BUILD_DIR / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, BUILD_DIR / rel)
            mods[m] = {"file": str(rel), "sha256": _sha256(sources[m])}
        man["modules"] = mods
        MANIFEST.write_text(json.dumps(man, indent=1, sort_keys=True) + "\n")
    print(f"deckland speedups: {len(MODULES)} modules compiled into {BUILD_DIR}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["build"]:
        return build(verbose="-v" in args)
    if args[:1] == ["status"]:
        files, why = check()
        print("compiled cores: " + ("built and current" if files is not None else why))
        return 0 if files is not None else 1
    print("usage: python -m deckland.speedups build|status", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
