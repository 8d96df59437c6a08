"""The core's hot modules compiled by Cython from their own source: the same code, run as C.

A single run spends its time in the interpreter working through the step's Python (plant,
observer, controller; docs/performance.md): compiled by Cython, unchanged, the same source runs
the paper's method about 1.5-1.8x as fast, with the same bits (every float operation is the same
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
  which sees no frames inside compiled code, or to compare); so does a process a debugger or
  coverage traces (its breakpoints and lines are in the source). A build that does not load
  warns and its module runs from source.
* Where Cython or a C compiler is missing the build says why (and is not tried again for the
  same sources and toolchain unless ``--force``) and the package runs from source, the same
  results at the old speed.
"""

from __future__ import annotations

import argparse
import ast
import fcntl
import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import warnings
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
KEEP = 8


def build_dir() -> Path:
    """Where the builds are: ``AERIAL_FTC_NATIVE_DIR``, else ``<sys.prefix>/aerial_ftc_native``."""
    chosen = os.environ.get("AERIAL_FTC_NATIVE_DIR")
    return Path(chosen) if chosen else Path(sys.prefix) / "aerial_ftc_native"


def enabled() -> bool:
    """Whether imports take the builds: not under ``AERIAL_FTC_NATIVE=0``, nor under a debugger
    or coverage (a tracer sees no lines inside compiled code: breakpoints there would never
    stop)."""
    return os.environ.get("AERIAL_FTC_NATIVE", "1") != "0" and sys.gettrace() is None


def source_key(source: Path) -> str:
    """The build a source file's present contents would have: 16 hex of the sha256 of them and
    of the build's options."""
    options = f"\0{CFLAGS}\0{DIRECTIVES}".encode()
    return hashlib.sha256(source.read_bytes() + options).hexdigest()[:16]


def _build_path(where: Path, name: str, key: str) -> Path:
    return where / f"{name}.{key}{importlib.machinery.EXTENSION_SUFFIXES[0]}"


def built_file(name: str, source: Path, where: Path | None = None) -> Path:
    """The build of module ``name`` (``observer``) from ``source`` as it is now."""
    return _build_path(where or build_dir(), name, source_key(source))


class _BuiltLoader(importlib.machinery.ExtensionFileLoader):
    """A build's loader that falls back to the source where the build cannot be loaded (a file
    cut short, a venv copied to a machine with another C library): a warning, not a package
    that does not import."""

    def __init__(self, fullname: str, path: str, source: importlib.machinery.ModuleSpec) -> None:
        super().__init__(fullname, path)
        self.source, self.from_source = source, False

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        try:
            return super().create_module(spec)
        except (ImportError, OSError) as exc:
            warnings.warn(f"aerial_ftc: the build {self.path} does not load ({exc}); "
                          f"{spec.name} runs from source", RuntimeWarning, stacklevel=2)
            self.from_source = True
            return importlib.util.module_from_spec(self.source)

    def exec_module(self, module: ModuleType) -> None:
        if self.from_source:
            self.source.loader.exec_module(module)      # type: ignore[union-attr]
        else:
            super().exec_module(module)


class _Finder(importlib.abc.MetaPathFinder):
    """Loads a module of :data:`MODULES` from its build where there is a build of the source
    file Python would import, as it is now; otherwise (no build of it, a source Python does not
    read from a file, as from a zip) leaves the import to Python."""

    def __init__(self, where: Path) -> None:
        self.where = where

    def find_spec(self, fullname: str, path: object = None, target: ModuleType | None = None
                  ) -> importlib.machinery.ModuleSpec | None:
        package, _, name = fullname.rpartition(".")
        if package != PACKAGE or name not in MODULES:
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)  # type: ignore[arg-type]
        if spec is None or not isinstance(spec.loader, importlib.machinery.SourceFileLoader):
            return spec
        try:
            built = built_file(name, Path(spec.origin or ""), self.where)
            if not built.is_file():
                return spec
        except OSError:
            return spec
        return importlib.util.spec_from_file_location(
            fullname, built, loader=_BuiltLoader(fullname, str(built), spec))


def install() -> None:
    """Put the finder of the builds first, once, unless :func:`enabled` says not or there are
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
            loader = getattr(getattr(module, "__spec__", None), "loader", None)
            out[name] = isinstance(loader, _BuiltLoader) and not loader.from_source
    return out


def toolchain() -> dict[str, str]:
    """What a build's success depends on besides the sources: a failed build is tried again
    where any of it changed (a compiler installed, another Cython)."""
    cc = os.environ.get("CC") or str(sysconfig.get_config_var("CC") or "cc")
    try:
        import Cython
        cython = Cython.__version__
    except ImportError:
        cython = "none"
    return {"cc": cc, "cc_path": str(shutil.which(cc.split()[0]) if cc.split() else None),
            "cython": cython,
            "headers": str(Path(sysconfig.get_paths()["include"], "Python.h").is_file())}


def refusal(source: Path) -> str | None:
    """Why ``source`` must not be compiled, or None. rclpy's logging keeps each call site's
    severity and filters (once, throttle, skip_first) by the calling Python frame, and compiled
    code has none: compiled, a module's second kind of log call would raise ValueError or be
    dropped (docs/performance.md, "The nodes compiled too"). So a source that gets an rclpy
    logger or imports rclpy's logging is refused (a logger handed in from elsewhere is not
    seen: the check reads the source)."""
    tree = ast.parse(source.read_text(), str(source))
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr == "get_logger":
            return f"{source.name}:{node.lineno} gets an rclpy logger"
        if isinstance(node, ast.ImportFrom):
            names = [node.module or ""] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        if any(n == "rclpy.logging" or n.startswith(("rclpy.logging.", "rclpy.impl"))
               for n in names):
            return f"{source.name}:{node.lineno} imports rclpy's logging"
    return None


def _read_json(path: Path) -> dict:
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return value if isinstance(value, dict) else {}


def _write_atomic(path: Path, data: bytes) -> None:
    handle, staged = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(handle, "wb") as f:
        f.write(data)
    os.replace(staged, path)


def build(where: Path | None = None, modules: tuple[str, ...] = MODULES, jobs: int = 2,
          force: bool = False) -> str:
    """Compile each of ``modules`` whose build for its present source is missing; keep the
    newest :data:`KEEP` builds of each. Returns what was done, one line ("" where every build
    is there); raises RuntimeError with the reason where it cannot (no Cython, no C compiler, a
    source Cython refuses, a source :func:`refusal` refuses). A failed build is not tried again
    for the same sources and toolchain (``failed.json`` says why) unless ``force``. One build at
    a time per directory (a lock)."""
    where = where or build_dir()
    sources = {name: SOURCE_DIR / f"{name}.py" for name in modules}
    keys = {name: source_key(source) for name, source in sources.items()}
    missing = [n for n in modules if not _build_path(where, n, keys[n]).is_file()]
    if not missing:
        return ""
    keys = {name: keys[name] for name in missing}
    refused = [why for why in (refusal(sources[n]) for n in missing) if why]
    if refused:
        raise RuntimeError(f"not compiled: {'; '.join(refused)}, and compiled code breaks rclpy's "
                           f"logging (its call sites are Python frames; docs/performance.md)")
    where.mkdir(parents=True, exist_ok=True)
    failed, tools = where / "failed.json", toolchain()
    record = _read_json(failed)
    if not force and record.get("keys") == keys and record.get("toolchain") == tools:
        raise RuntimeError(f"{record.get('reason')}\n(this failed before with the same sources "
                           f"and toolchain: `python -m aerial_ftc.compile_core build --force` "
                           f"tries again)")
    if tools["cython"] == "none":
        raise RuntimeError("Cython is not installed (pip install -r requirements.txt)")
    with open(where / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)        # another build here: wait for it, then look again
        missing = [n for n in missing if not _build_path(where, n, keys[n]).is_file()]
        if missing:
            _compile(where, {n: sources[n] for n in missing}, {n: keys[n] for n in missing},
                     jobs, failed, tools)
    return f"compiled {len(missing)} of {len(modules)} core modules into {where}"


def _compile(where: Path, sources: dict[str, Path], keys: dict[str, str], jobs: int,
             failed: Path, tools: dict[str, str]) -> None:
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    with tempfile.TemporaryDirectory(prefix="aerial_ftc_native_") as tmp:
        # the sources in a package tree of their own, so that Cython names each module
        # aerial_ftc.core.<name> (its relative imports resolve against the real package)
        pkg = Path(tmp, *PACKAGE.split("."))
        pkg.mkdir(parents=True)
        for init in (pkg.parent / "__init__.py", pkg / "__init__.py"):
            init.write_text("")
        for name, source in sources.items():
            shutil.copyfile(source, pkg / f"{name}.py")
        command = [sys.executable, "-m", "Cython.Build.Cythonize", "-i", "-3", "-q",
                   "-X", DIRECTIVES, "-j", str(max(1, jobs)),
                   *(str(pkg / f"{n}.py") for n in sources)]
        # the build's own flags only: a CFLAGS of the shell (-ffast-math, -march=native) would
        # change the bits without changing the builds' names
        done = subprocess.run(command, cwd=tmp, env={**os.environ, "CFLAGS": CFLAGS},
                              capture_output=True, text=True)
        built = [n for n in sources if (pkg / f"{n}{suffix}").is_file()]
        if done.returncode != 0 or len(built) < len(sources):
            log = (done.stderr + done.stdout).strip().splitlines()
            cython_error = any("Error compiling Cython file" in line for line in log)
            what = ("Cython refused a source (an edit it cannot compile?)" if cython_error else
                    f"the C compiler failed ({tools['cc']}; a C compiler and Python's headers "
                    f"are needed)")
            reason = (f"could not compile {', '.join(n for n in sources if n not in built)}: "
                      f"{what}:\n" + "\n".join(log[-6:]))
            _write_atomic(failed, json.dumps({"keys": keys, "toolchain": tools,
                                              "reason": reason}).encode())
        for name in built:                      # what did compile is kept
            _write_atomic(_build_path(where, name, keys[name]),
                          (pkg / f"{name}{suffix}").read_bytes())
            _prune(where, name, suffix)
        if len(built) < len(sources):
            raise RuntimeError(reason)
    failed.unlink(missing_ok=True)
    options = {"cython": tools["cython"], "cflags": CFLAGS, "directives": DIRECTIVES,
               "backend": "annotation_typing=True (its header)", "python": sys.version.split()[0]}
    _write_atomic(where / "build.json", json.dumps(options).encode())


def _prune(where: Path, name: str, suffix: str) -> None:
    """The newest KEEP builds of ``name``: this tree's and a few others' (a worktree of another
    commit beside it, `bench --compare`)."""
    def age(f: Path) -> float:
        try:
            return f.stat().st_mtime
        except OSError:
            return 0.0
    for stale in sorted(where.glob(f"{name}.*{suffix}"), key=age, reverse=True)[KEEP:]:
        stale.unlink(missing_ok=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m aerial_ftc.compile_core",
                                     description="Compile the core's hot modules with Cython "
                                                 "(docs/performance.md).")
    parser.add_argument("command", choices=("build", "status"))
    parser.add_argument("--dir", type=Path, default=None, help="where the builds go "
                        "(default: AERIAL_FTC_NATIVE_DIR, else <sys.prefix>/aerial_ftc_native; "
                        "imports read AERIAL_FTC_NATIVE_DIR)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--modules", nargs="+", choices=MODULES, default=list(MODULES),
                        help="only these (default: all of them)")
    parser.add_argument("--force", action="store_true",
                        help="try again a build that failed with the same sources and toolchain")
    args = parser.parse_args(argv)
    where = args.dir or build_dir()
    if args.command == "status":
        if not enabled():
            print("imports run every module from source (AERIAL_FTC_NATIVE=0, or a debugger or "
                  "coverage is tracing)")
        elif where != build_dir():
            print(f"imports read {build_dir()}, not {where}: set AERIAL_FTC_NATIVE_DIR={where}")
        for name in args.modules:
            state = ("compiled" if built_file(name, SOURCE_DIR / f"{name}.py", where).is_file()
                     else "from source (no build of it as it is now)")
            print(f"{PACKAGE}.{name}: {state}")
        return 0
    try:
        done = build(where, tuple(args.modules), jobs=args.jobs, force=args.force)
    except RuntimeError as exc:
        print(f"aerial_ftc: the core runs from source, at about 2/3 of the compiled speed: {exc}",
              file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"aerial_ftc: cannot write the builds to {where} ({exc}); set "
              f"AERIAL_FTC_NATIVE_DIR to a directory you can write (and for the programs that "
              f"run), or the core runs from source", file=sys.stderr)
        return 1
    if done:
        print(done)
        if where != build_dir():
            print(f"(imports read them where AERIAL_FTC_NATIVE_DIR={where})")
    return 0
