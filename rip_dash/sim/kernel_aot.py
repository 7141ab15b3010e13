"""The closed-loop kernel compiled ahead of time, so a run needs no numba at all.

``import numba`` and numba loading its cached kernel cost about 0.8 s of the 1.4 s
``rip-dash simulate`` took (the simulation itself: about 1 ms). A module built by
``numba.pycc`` from :func:`rip_dash.sim.kernel.closed_loop`'s Python function runs without
importing numba. :func:`closed_loop` (what :mod:`rip_dash.sim.simulate` calls) uses that module
when the per-user cache holds one for the current sources and the arguments' types, and
otherwise the JIT kernel, after which it starts a detached background process that builds
the module (``python -m rip_dash.sim.kernel_aot``; about 40 s of CPU per signature), so the run
that needs the JIT is not slower. Any failure to load or build is logged at debug level and
the JIT kernel is used.

Nothing here is specific to the kernel's body: the exported signatures are the JIT
dispatcher's own (``nopython_signatures``), its flags (fastmath, error model) and the host's
CPU are those the JIT compiles with, so the two give the same numbers bit for bit
(tests/test_kernel_aot.py). The cache key hashes this module and the source files of every
module the kernel's compiled functions come from (found by walking their globals), numba's version,
the Python ABI and the CPU. The build writes the module and a manifest (one per checkout:
:func:`manifest_path`) by temporary file and rename, so concurrent builds cannot leave a torn
file; a lock file keeps the background builds to one at a time.

``RIP_DASH_AOT=0`` turns it off (JIT only, no build); ``RIP_DASH_AOT_BUILD=0`` uses a built
module but never starts a build (the tests' subprocesses); ``RIP_DASH_AOT_DIR`` sets the cache
folder (default ``$XDG_CACHE_HOME/rip-dash/aot``, else ``~/.cache/rip-dash/aot``).
"""

from __future__ import annotations

import atexit
import base64
import hashlib
import importlib
import importlib.machinery
import importlib.metadata
import importlib.util
import json
import logging
import os
import pickle
import subprocess
import sys
import sysconfig
import tempfile
import time
import warnings
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = [
    "ENTRIES",
    "ENV_BUILD",
    "ENV_DIR",
    "ENV_SWITCH",
    "build",
    "cache_dir",
    "call",
    "closed_loop",
    "enabled",
    "forget",
    "load",
    "manifest_path",
]

log = logging.getLogger(__name__)

ENV_SWITCH = "RIP_DASH_AOT"
ENV_DIR = "RIP_DASH_AOT_DIR"
ENV_BUILD = "RIP_DASH_AOT_BUILD"
#: The folder holding this rip_dash package: the sources are named relative to it.
ROOT = Path(__file__).resolve().parents[2]
LOCK = "build.lock"
LOCK_STALE = 1800.0  # [s] a lock older than this is from a build that died
#: The compiled functions the module exports, by entry name: (module, attribute) of the numba
#: dispatcher. The kernel, and the wrap of ``rip_dash.sim.angles.wrap_array`` (the metrics).
ENTRIES: dict[str, tuple[str, str]] = {
    "closed_loop": ("rip_dash.sim.kernel", "closed_loop"),
    "wrap_into": ("rip_dash.sim.angles", "wrap_into"),
}
_state: dict[str, Any] = {"loaded": False, "exports": {}, "spawned": False}


def _off(variable: str) -> bool:
    return os.environ.get(variable, "1").strip().lower() in {"0", "false", "no", "off"}


def enabled() -> bool:
    """Whether the ahead-of-time kernel is used and built (``RIP_DASH_AOT`` is not ``0``)."""
    return not _off(ENV_SWITCH)


def cache_dir() -> Path:
    """The per-user folder of the built modules (module docstring)."""
    if os.environ.get(ENV_DIR):
        return Path(os.environ[ENV_DIR])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rip-dash" / "aot"


def manifest_path(folder: Path) -> Path:
    """The manifest of this checkout's module in ``folder``: one per :data:`ROOT`, so two
    checkouts (an install and a work tree) do not keep invalidating each other's module."""
    return folder / f"manifest-{hashlib.sha256(str(ROOT).encode()).hexdigest()[:12]}.json"


def _cpu() -> str:
    """The host CPU's identity (the module is compiled for it): model and feature flags."""
    try:
        text = Path("/proc/cpuinfo").read_text()
        lines = [ln for ln in text.splitlines() if ln.startswith(("model name", "flags"))]
        return "\n".join(sorted(set(lines)))
    except OSError:
        import platform

        return platform.processor() or platform.machine()


def _key(files: list[str]) -> str:
    """Hash of the listed source files (relative to :data:`ROOT`), numba's version, the Python
    ABI and the CPU."""
    h = hashlib.sha256()
    for name in files:
        h.update(name.encode() + b"\0" + (ROOT / name).read_bytes() + b"\0")
    h.update(importlib.metadata.version("numba").encode())
    h.update(str(sysconfig.get_config_var("EXT_SUFFIX")).encode() + sys.version.encode())
    h.update(_cpu().encode())
    return h.hexdigest()


#: ``str`` of each dtype met (the kernel record's takes 0.23 ms to print, a third of a 10 s run's
#: time when done per call: measured; a dtype hashes in 0.1 µs).
_DTYPE_NAMES: dict[Any, str] = {}


def _dtype_name(dtype: Any) -> str:
    name = _DTYPE_NAMES.get(dtype)
    if name is None:
        name = _DTYPE_NAMES.setdefault(dtype, str(dtype))
    return name


def _arg_key(value: Any) -> list:
    """What an export's argument is, from the Python value (numpy only, no numba)."""
    import numpy as np

    if value is None:
        return ["none"]
    if isinstance(value, np.ndarray):
        flags = value.flags
        return [
            "array",
            value.ndim,
            _dtype_name(value.dtype),
            flags.c_contiguous,
            flags.writeable,
            flags.aligned,
        ]
    return [type(value).__name__]


def _type_key(ty: Any) -> list:
    """:func:`_arg_key` of the values a numba argument type takes."""
    from numba import types
    from numba.np.numpy_support import as_dtype

    if isinstance(ty, (types.NoneType, types.Omitted)):
        return ["none"]
    if isinstance(ty, types.Array):
        if ty.layout != "C":
            raise TypeError(f"no ahead-of-time export for {ty}")
        return ["array", ty.ndim, str(as_dtype(ty.dtype)), True, ty.mutable, ty.aligned]
    if isinstance(ty, types.Boolean):
        return ["bool"]
    if isinstance(ty, types.Integer):
        return ["int"]
    if isinstance(ty, types.Float):
        return ["float"]
    raise TypeError(f"no ahead-of-time export for {ty}")


def load() -> dict[str, list[tuple[list, Any]]]:
    """The built module's exports for the current sources: ``{entry: [(argument keys, function)]}``.

    Empty when disabled, absent, stale (another key) or unreadable (logged at debug level).
    """
    if _state["loaded"]:
        return _state["exports"]
    _state["loaded"] = True
    if not enabled():
        return {}
    try:
        folder = cache_dir()
        manifest = json.loads(manifest_path(folder).read_text())
        if manifest["key"] != _key(manifest["files"]):
            log.debug("ahead-of-time kernel is stale: sources, numba or CPU changed")
            return {}
        name = manifest["module"]
        path = folder / (name + manifest["suffix"])
        loader = importlib.machinery.ExtensionFileLoader(name, str(path))
        spec = importlib.util.spec_from_file_location(name, path, loader=loader)
        if spec is None:
            return {}
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
        exports: dict[str, list[tuple[list, Any]]] = {}
        for e in manifest["exports"]:
            exports.setdefault(e["entry"], []).append((e["args"], getattr(module, e["name"])))
        _state["exports"] = exports
    except (OSError, ImportError, ValueError, KeyError, TypeError, AttributeError) as exc:
        log.debug("ahead-of-time kernel not used: %r", exc)
    return _state["exports"]


def forget() -> None:
    """Forget the module :func:`load` loaded (or found missing): the next call looks again."""
    _state.update(loaded=False, exports={})


def _dispatcher(entry: str) -> Any:
    """The numba dispatcher of an :data:`ENTRIES` entry (imports numba)."""
    module, attribute = ENTRIES[entry]
    return getattr(importlib.import_module(module), attribute)


def call(entry: str, *args: Any) -> Any:
    """Run an :data:`ENTRIES` function: the ahead-of-time export for the arguments' types, else numba's.

    Takes and returns what the numba function does. Without a matching export it runs the
    JIT function and, once per process, has the background build start at exit with every
    signature the process compiled (module docstring).
    """
    keys = [_arg_key(a) for a in args]
    for arg_keys, func in load().get(entry, ()):
        if arg_keys == keys:
            return func(*args)
    out = _dispatcher(entry)(*args)
    if enabled() and not _off(ENV_BUILD) and not _state["spawned"]:
        _state["spawned"] = True
        atexit.register(_spawn_build)
    return out


def closed_loop(*args: Any) -> Any:
    """:func:`rip_dash.sim.kernel.closed_loop`, run by the ahead-of-time module when it has the types."""
    return call("closed_loop", *args)


def _compiled_signatures() -> dict[str, list[tuple]]:
    """The argument types each entry's dispatcher has compiled (or loaded) in this process."""
    out = {}
    for entry, (module, attribute) in ENTRIES.items():
        dispatcher = vars(sys.modules[module]).get(attribute) if module in sys.modules else None
        if dispatcher is not None and hasattr(dispatcher, "nopython_signatures"):
            out[entry] = [tuple(s.args) for s in dispatcher.nopython_signatures]
    return out


def _spawn_build() -> None:
    """Start ``python -m rip_dash.sim.kernel_aot`` detached, the signatures on its stdin."""
    try:
        data = pickle.dumps(_compiled_signatures())
        package_root = str(Path(__file__).resolve().parents[2])  # this rip_dash, not another install
        pythonpath = os.pathsep.join(p for p in (package_root, os.environ.get("PYTHONPATH")) if p)
        env = dict(os.environ, PYTHONPATH=pythonpath)
        proc = subprocess.Popen(
            [sys.executable, "-m", "rip_dash.sim.kernel_aot"],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
            env=env,
        )
        assert proc.stdin is not None
        proc.stdin.write(data)
        proc.stdin.close()
    except Exception as exc:
        log.debug("ahead-of-time build not started: %r", exc)


def _source_files(dispatcher: Any) -> list[str]:
    """Source files of every module the compiled function and the ones it calls come from.

    Walks the names each function's code uses (nested code too): a numba dispatcher adds its
    module and is walked in turn; a class, function or module of ``rip_dash`` adds its module
    (others, numpy or math, none); a constant adds the loaded ``rip_dash`` modules that bind
    the same object under that name (where it is defined and where it is re-exported).
    """
    from numba.core.dispatcher import Dispatcher

    mods = {m: v for m, v in sys.modules.items() if m.split(".")[0] == "rip_dash" and hasattr(v, "__file__")}
    files: set[str] = set()
    seen: set[int] = set()
    todo = [dispatcher.py_func]
    while todo:
        func = todo.pop()
        if id(func) in seen:
            continue
        seen.add(id(func))
        files.add(sys.modules[func.__module__].__file__)
        names: set[str] = set()
        codes = [func.__code__]
        while codes:
            code = codes.pop()
            names.update(code.co_names)
            codes.extend(c for c in code.co_consts if hasattr(c, "co_names"))
        for name in names:
            value = func.__globals__.get(name)
            if isinstance(value, Dispatcher):
                todo.append(value.py_func)
                continue
            # a module (module.attribute), class or function: its own module, when ours
            owner = value.__name__ if isinstance(value, ModuleType) else getattr(value, "__module__", None)
            if isinstance(owner, str):
                if owner in mods:
                    files.add(mods[owner].__file__)
            elif value is not None:  # a constant: every module of ours that binds it
                files.update(m.__file__ for m in mods.values() if getattr(m, name, None) is value)
    return sorted(files)


def _export_all(signatures: dict[str, list[tuple]], name: str, folder: str) -> list[dict]:
    """Compile ``signatures`` of each entry into extension ``name`` in ``folder``."""
    import llvmlite.binding as ll

    with warnings.catch_warnings():  # pycc is "pending deprecation" (numba 0.57), still shipped
        warnings.simplefilter("ignore")
        import numba.pycc.compiler as pycc_compiler
        from numba.pycc import CC

    # pycc compiles with default flags: give each function its dispatcher's (fastmath, error
    # model), as the JIT does, so both make the same code
    by_func = {}
    original = pycc_compiler.compile_extra

    def compile_extra(typingctx, targetctx, func, args, return_type, flags, locals, **kw):
        dispatcher = by_func[func]
        options = {k: v for k, v in dispatcher.targetoptions.items() if k != "cache"}
        flags = dispatcher.targetdescr.options.parse_as_flags(flags, options)
        flags.no_compile = True
        return original(typingctx, targetctx, func, args, return_type, flags, locals, **kw)

    cc = CC(name)
    cc.output_dir = folder
    cc.target_cpu = ll.get_host_cpu_name()  # the JIT's CPU: same instructions (FMA), same numbers
    exports = []
    for entry, sigs in signatures.items():
        dispatcher = _dispatcher(entry)
        by_func[dispatcher.py_func] = dispatcher
        for i, args in enumerate(sigs):
            try:
                keys = [_type_key(t) for t in args]
            except TypeError as exc:  # e.g. a non-contiguous array: that call stays on the JIT
                log.debug("not exported: %r", exc)
                continue
            dispatcher.compile(args)  # the return type, as the JIT infers it
            sig = dispatcher.overloads[tuple(args)].signature
            cc.export(f"{entry}_{i}", sig)(dispatcher.py_func)
            pickled = base64.b64encode(pickle.dumps(tuple(args))).decode()
            exports.append({"entry": entry, "name": f"{entry}_{i}", "args": keys, "sig": pickled})
    pycc_compiler.compile_extra = compile_extra
    try:
        cc.compile()
    finally:
        pycc_compiler.compile_extra = original
    return exports


def build(signatures: dict[str, list[tuple]] | None = None, folder: Path | None = None) -> Path:
    """Build the ahead-of-time module of the :data:`ENTRIES` functions.

    Parameters
    ----------
    signatures : dict of str to list of tuple, optional
        Per entry, argument types (numba types) to export, added to those of a current
        module in the folder. Default: those the dispatchers compiled in this process.
    folder : Path, optional
        The cache folder; default :func:`cache_dir`.

    Returns
    -------
    Path
        The manifest written.
    """
    folder = cache_dir() if folder is None else folder
    folder.mkdir(parents=True, exist_ok=True)
    # the functions' sources, and this module's (how they are built)
    files = {__file__} | {f for entry in ENTRIES for f in _source_files(_dispatcher(entry))}
    files = sorted(os.path.relpath(f, ROOT) for f in files)
    key = _key(files)
    wanted = {e: list(s) for e, s in (_compiled_signatures() if signatures is None else signatures).items()}
    try:
        old = json.loads(manifest_path(folder).read_text())
        if old["key"] == key:
            for e in old["exports"]:
                wanted.setdefault(e["entry"], []).append(pickle.loads(base64.b64decode(e["sig"])))
    except (OSError, ValueError, KeyError, TypeError, pickle.UnpicklingError):
        pass
    unique = {e: list(dict.fromkeys(tuple(s) for s in sigs)) for e, sigs in wanted.items() if sigs}
    name = f"rip_dash_kernel_{key[:16]}_{os.getpid()}_{int(time.time())}"
    with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
        exports = _export_all(unique, name, tmp)
        (built,) = Path(tmp).glob(name + "*")
        suffix = built.name[len(name) :]
        os.replace(built, folder / built.name)
    manifest = {"key": key, "files": files, "module": name, "suffix": suffix, "exports": exports}
    fd, tmp_manifest = tempfile.mkstemp(dir=folder, prefix=".manifest-")
    with os.fdopen(fd, "w") as fh:
        json.dump(manifest, fh)
    os.replace(tmp_manifest, manifest_path(folder))
    for old_module in folder.glob("rip_dash_kernel_*"):  # superseded builds
        if old_module.name != built.name and time.time() - old_module.stat().st_mtime > 60:
            old_module.unlink(missing_ok=True)
    return manifest_path(folder)


def _main() -> int:
    """The background build: signatures pickled on stdin, one build at a time (a lock file)."""
    folder = cache_dir()
    lock = folder / LOCK
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if lock.exists() and time.time() - lock.stat().st_mtime > LOCK_STALE:
            lock.unlink(missing_ok=True)
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except OSError:
        return 0  # another build is running
    try:
        os.close(fd)
        build(pickle.loads(sys.stdin.buffer.read()), folder)
    except Exception as exc:
        log.debug("ahead-of-time build failed: %r", exc)
        return 1
    finally:
        lock.unlink(missing_ok=True)
    return 0


if __name__ == "__main__":
    sys.exit(_main())
