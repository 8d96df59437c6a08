"""The core's hot modules compiled by Cython from their own source: the same code, run as C.

A single run spends its time in the interpreter working through the step's Python (plant,
observer, controller; docs/performance.md): compiled by Cython, unchanged, the same source runs
the paper's method about 1.3-1.6x as fast, with the same bits (every float operation is the same
IEEE operation, on Python floats or, in the scalar backend's functions, C doubles; every
function the same C library's; the golden numbers and ``test/test_native.py`` compare them).
There is no second implementation: the compiled module *is* the ``.py`` file, built by
``scripts/setup.sh`` (``python -m aerial_ftc.compile_core build``), and loaded only while it is
the build of that file's present contents.

* :data:`MODULES` -- what is compiled: the modules the step runs through. The loop's own
  modules (``simulate``, ``loop``) stay Python, so the interpreter checks for Ctrl-C every
  step, as before.
* The builds live in ``<sys.prefix>/aerial_ftc_native/`` (``AERIAL_FTC_NATIVE_DIR`` to
  choose another), one file per module and source: ``observer.<sha256 of the source and
  the build's options, 16 hex>.<ABI tag>.so``. :func:`install` (run by
  ``aerial_ftc/core/__init__.py``) puts a finder before Python's own that loads a module's
  build where one exists for its source as it is now, else the source: an edited file runs as
  edited, never a stale build.
* ``AERIAL_FTC_NATIVE=0`` runs everything from source (to profile the step with cProfile,
  which sees no frames inside compiled code, or to compare).
* Where Cython or a C compiler is missing the build says so and the package runs from source,
  the same results at the old speed.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from types import ModuleType

#: the modules a step runs through (docs/performance.md, "The core compiled")
MODULES = ("backend", "rotations", "model", "cascade", "observer", "smc", "pid")
PACKAGE = "aerial_ftc.core"
#: C flags of a build: -O1 runs as fast as -O3 here at a third of the compile time; no
#: contraction of a*b+c into one rounding (an FMA), should Cython ever emit C arithmetic
CFLAGS = "-O1 -g0 -ffp-contract=off"
#: Python's semantics, nothing of Cython's own: type hints are hints (with annotation typing a
#: ``float`` parameter becomes a C double, a ``str`` or ``type`` one refuses a subclass). The
#: exception is the scalar backend (its header turns typing on): its float functions, some 240
#: calls a step, are most of the gain as C doubles (the paper's method 1.25x as fast compiled
#: without, 1.3x that with them: docs/performance.md); a float in, the same float out
DIRECTIVES = "annotation_typing=False"
SOURCE_DIR = Path(__file__).resolve().parent
#: builds kept per module (of as many versions of its source), newest first
KEEP = 4


def build_dir() -> Path:
    """Where the builds are: ``AERIAL_FTC_NATIVE_DIR``, else ``<sys.prefix>/aerial_ftc_native``."""
    chosen = os.environ.get("AERIAL_FTC_NATIVE_DIR")
    return Path(chosen) if chosen else Path(sys.prefix) / "aerial_ftc_native"


def enabled() -> bool:
    return os.environ.get("AERIAL_FTC_NATIVE", "1") != "0"


def source_key(source: Path) -> str:
    """The build a source file's present contents would have: 16 hex of the sha256 of them and
    of the build's options."""
    options = f"\0{CFLAGS}\0{DIRECTIVES}".encode()
    return hashlib.sha256(source.read_bytes() + options).hexdigest()[:16]


def built_file(name: str, source: Path, where: Path | None = None) -> Path:
    """The build of module ``name`` (``observer``) from ``source`` as it is now."""
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    return (where or build_dir()) / f"{name}.{source_key(source)}{suffix}"


class _Finder(importlib.abc.MetaPathFinder):
    """Loads a module ``aerial_ftc.core.<module>`` from its build where there is a build of the
    source file Python would import, as it is now; otherwise leaves the import to Python."""

    def __init__(self, where: Path) -> None:
        self.where = where

    def find_spec(self, fullname: str, path: object = None, target: ModuleType | None = None
                  ) -> importlib.machinery.ModuleSpec | None:
        package, _, name = fullname.rpartition(".")
        if package != PACKAGE or name == "native":
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)  # type: ignore[arg-type]
        if spec is None or not spec.origin or not spec.origin.endswith(".py"):
            return spec
        built = built_file(name, Path(spec.origin), self.where)
        if not built.is_file():
            return spec
        loader = importlib.machinery.ExtensionFileLoader(fullname, str(built))
        return importlib.util.spec_from_file_location(fullname, built, loader=loader)


def install() -> None:
    """Put the finder of the builds first, once, unless ``AERIAL_FTC_NATIVE=0`` or there are
    none."""
    where = build_dir()
    if not enabled() or not where.is_dir():
        return
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.insert(0, _Finder(where))


def loaded() -> dict[str, bool]:
    """Per module of :data:`MODULES` imported so far, whether it runs compiled."""
    out = {}
    for name in MODULES:
        module = sys.modules.get(f"{PACKAGE}.{name}")
        if module is not None:
            out[name] = not str(getattr(module, "__file__", "")).endswith(".py")
    return out


def build(where: Path | None = None, modules: tuple[str, ...] = MODULES, jobs: int = 2) -> str:
    """Compile each of ``modules`` whose build for its present source is missing; keep the
    newest :data:`KEEP` builds of each. Returns what was done, one line ("" where every build
    is there); raises RuntimeError with the reason where it cannot (no Cython, no C compiler).
    A failed build is not tried again for the same sources (``failed.json`` says why; remove
    it to try again)."""
    where = where or build_dir()
    sources = {name: SOURCE_DIR / f"{name}.py" for name in modules}
    missing = [n for n, s in sources.items() if not built_file(n, s, where).is_file()]
    if not missing:
        return ""
    keys = {name: source_key(sources[name]) for name in missing}
    failed = where / "failed.json"
    if failed.is_file():
        record = json.loads(failed.read_text())
        if record.get("keys") == keys:
            raise RuntimeError(f"{record.get('reason')}\n(the same sources failed before: "
                               f"remove {failed} to try again)")
    try:
        import Cython
    except ImportError as exc:
        raise RuntimeError("Cython is not installed (pip install -r requirements.txt)") from exc
    where.mkdir(parents=True, exist_ok=True)
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    with tempfile.TemporaryDirectory(prefix="aerial_ftc_native_") as tmp:
        # the sources in a package tree of their own, so that Cython names each module
        # aerial_ftc.core.<name> (its relative imports resolve against the real package)
        pkg = Path(tmp, *PACKAGE.split("."))
        pkg.mkdir(parents=True)
        for init in (pkg.parent / "__init__.py", pkg / "__init__.py"):
            init.write_text("")
        for name in missing:
            shutil.copyfile(sources[name], pkg / f"{name}.py")
        command = [sys.executable, "-m", "Cython.Build.Cythonize", "-i", "-3", "-q",
                   "-X", DIRECTIVES, "-j", str(max(1, jobs)),
                   *(str(pkg / f"{n}.py") for n in missing)]
        env = {**os.environ, "CFLAGS": f"{os.environ.get('CFLAGS', '')} {CFLAGS}".strip()}
        done = subprocess.run(command, cwd=tmp, env=env, capture_output=True, text=True)
        if done.returncode != 0 or not all((pkg / f"{n}{suffix}").is_file() for n in missing):
            tail = "\n".join((done.stderr or done.stdout).strip().splitlines()[-5:])
            reason = (f"Cython {Cython.__version__} could not compile the core (is a C compiler "
                      f"installed?):\n{tail}")
            failed.write_text(json.dumps({"keys": keys, "reason": reason}))
            raise RuntimeError(reason)
        for name in missing:
            target = where / f"{name}.{keys[name]}{suffix}"
            staged = target.with_name(target.name + ".part")
            shutil.copyfile(pkg / f"{name}{suffix}", staged)
            os.replace(staged, target)
            # the newest KEEP builds of each module: this tree's and a few others' (a worktree
            # of another commit beside it, `bench --compare`)
            for stale in sorted(where.glob(f"{name}.*{suffix}"), key=lambda f: f.stat().st_mtime,
                                reverse=True)[KEEP:]:
                stale.unlink()
    failed.unlink(missing_ok=True)
    options = {"cython": Cython.__version__, "cflags": CFLAGS, "directives": DIRECTIVES,
               "python": sys.version.split()[0]}
    (where / "build.json").write_text(json.dumps(options))
    return f"compiled {len(missing)} of {len(modules)} core modules into {where}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m aerial_ftc.compile_core",
                                     description="Compile the core's hot modules with Cython "
                                                 "(docs/performance.md).")
    parser.add_argument("command", choices=("build", "status"))
    parser.add_argument("--dir", type=Path, default=None, help="where the builds go "
                        "(default: AERIAL_FTC_NATIVE_DIR, else <sys.prefix>/aerial_ftc_native)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--modules", nargs="+", choices=MODULES, default=list(MODULES),
                        help="only these (default: all of them)")
    args = parser.parse_args(argv)
    where = args.dir or build_dir()
    if args.command == "status":
        for name in args.modules:
            state = "compiled" if built_file(name, SOURCE_DIR / f"{name}.py", where).is_file() \
                else "source (no build of it as it is now)"
            print(f"{PACKAGE}.{name}: {state}")
        return 0
    try:
        done = build(where, tuple(args.modules), jobs=args.jobs)
    except RuntimeError as exc:
        print(f"aerial_ftc: the core runs from source, at about 2/3 of the compiled speed: {exc}",
              file=sys.stderr)
        return 1
    if done:
        print(done)
    return 0


if __name__ == "__main__":
    sys.exit(main())
