"""Compile a CasADi Function to native code once, cache it on disk, and call it through ctypes.

Why: the RTI step is about 15 k floating-point instructions plus a small QP. Interpreted by
CasADi's virtual machine and called through its Python binding (which converts every
argument to a ``DM``) it costs a few hundred microseconds; compiled with gcc and called
through ctypes on preallocated numpy buffers it costs tens. The shared object is keyed by a
hash of the generated C source, the compiler flags and the CasADi version, so a change in
the model parameters or in pvreplay gives a new file and concurrent processes never load a
half-written one (the file is written under a temporary name and renamed). When no C
compiler is available the caller falls back to the interpreted Function.

Generating the C source only to hash it cost most of a second per ``pvreplay run`` (two
RTI Functions), so ``compile_cached`` keys the object by what determines that source
instead: the caller's description of the Function (its parameters and the source of the
modules that build it), this module's source (the generator options), the CasADi version,
the compiler and its flags. On a hit neither the Function is built nor any C generated,
and the object's buffer sizes are read from the object itself (the ``<name>_n_in`` /
``_sparsity_in`` functions every generated object exports).

Loading a shared object runs its code, so the cache is trusted only as far as it is
private: a ``<name>.so.sha256`` written at compile time must match the object's bytes
(else it is compiled again), and a cache folder that others can write or that belongs to
another user is not used: a private temporary cache of this process takes its place, with a
warning (so no one else can swap the object between the check and the load).
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import functools
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pvreplay.private_cache import cache_dir
from pvreplay.private_cache import unsafe as _unsafe

if TYPE_CHECKING:
    import casadi

log = logging.getLogger(__name__)

# -O1: as fast as -O2/-O3 on this straight-line code (measured) and compiles in 2/3 of the time.
_CFLAGS = ("-O1", "-fPIC", "-shared", "-fno-math-errno")
_COMPILE_TIMEOUT_S = 300.0
# Generated solvers keep their QP memory in static arrays guarded by a non-atomic
# checkout; ctypes releases the GIL, so calls from several threads are serialised here.
_CALL_LOCK = threading.Lock()


_private: list[Path] = []  # this process's fallback cache, made once
_announced: list[bool] = []  # the first compilation of this process was announced


def _file_sha256(fd: int) -> str:
    h = hashlib.sha256()
    os.lseek(fd, 0, os.SEEK_SET)
    while chunk := os.read(fd, 1 << 20):
        h.update(chunk)
    return h.hexdigest()


def usable_cache_dir() -> Path:
    """``cache_dir()`` when it is private (created 0700 if missing), else a private temporary one."""
    folder = cache_dir()
    reason: str | None
    try:
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        reason = _unsafe(folder)
    except OSError as exc:
        reason = f"it cannot be used ({exc.strerror})"
    if reason is None:
        return folder
    if not _private:
        tmp = Path(tempfile.mkdtemp(prefix="pvreplay-cache-"))
        atexit.register(shutil.rmtree, tmp, True)
        _private.append(tmp)
        log.warning(
            "not loading compiled code from %s: %s; compiling into a private temporary cache "
            "(set PVREPLAY_CACHE_DIR to a folder only you can write)",
            folder,
            reason,
        )
    return _private[0]


def _digest_path(target: Path) -> Path:
    return target.with_name(target.name + ".sha256")


def _verified(target: Path) -> bool:
    """``target`` exists and its bytes match the sha256 recorded when it was compiled."""
    try:
        fd = os.open(target, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return False
    try:
        expected = _digest_path(target).read_text(encoding="ascii").strip()
        if _file_sha256(fd) == expected:
            return True
        log.warning("%s does not match its recorded sha256; compiling it again", target)
    except OSError:
        log.warning("%s has no recorded sha256; compiling it again", target)
    finally:
        os.close(fd)
    return False


def _casadi_paths() -> tuple[Path, Path]:
    """CasADi's package folder and headers, found without importing it (most of a second here)."""
    import importlib.util

    spec = importlib.util.find_spec("casadi")
    if spec is None or spec.origin is None:
        raise ImportError("casadi is not installed")
    root = Path(spec.origin).resolve().parent
    return root, root / "include"


def _casadi_version() -> str:
    from importlib.metadata import version

    return version("casadi")


def _link_args(libs: tuple[str, ...]) -> list[str]:
    """Linker arguments for third-party solvers the generated code calls (e.g. ``daqp``).

    The static archive shipped in the casadi wheel is preferred, so the object has no
    run-time dependency; the shared library with an rpath is the fallback.
    """
    root, _ = _casadi_paths()
    args: list[str] = []
    for lib in libs:
        static = root / f"lib{lib}stat.a"
        if static.exists():
            args.append(str(static))
        else:
            args += [f"-L{root}", f"-l{lib}", f"-Wl,-rpath,{root}"]
    return [*args, "-lm"]


def _nnz(sparsity: ctypes._Pointer[ctypes.c_longlong]) -> int:
    """Non-zeros of a generated sparsity pattern: ``[nrow, ncol, 1]`` when dense, else CCS."""
    nrow, ncol = int(sparsity[0]), int(sparsity[1])
    if int(sparsity[2]) == 1:  # CasADi's compact form of a dense pattern (colind[0] is 0 otherwise)
        return nrow * ncol
    return int(sparsity[2 + ncol])


def _sizes(lib: ctypes.CDLL, name: str) -> tuple[list[int], list[int]]:
    """Non-zeros of each input and output, as the generated object itself describes them."""
    out: list[list[int]] = []
    for io in ("in", "out"):
        count = getattr(lib, f"{name}_n_{io}")
        count.restype, count.argtypes = ctypes.c_longlong, []
        pattern = getattr(lib, f"{name}_sparsity_{io}")
        pattern.restype, pattern.argtypes = ctypes.POINTER(ctypes.c_longlong), [ctypes.c_longlong]
        out.append([_nnz(pattern(i)) for i in range(int(count()))])
    return out[0], out[1]


class NativeFunction:
    """A compiled CasADi Function called on fixed numpy buffers.

    Inputs and outputs are dense float64 buffers in CasADi's column-major order; the
    caller writes inputs into ``inputs[i]`` and reads ``outputs[i]`` after ``__call__``.
    ``f`` is the Function (its sizes are checked against the object's) or only its name.
    """

    def __init__(self, lib_path: Path, f: casadi.Function | str) -> None:
        self.path = lib_path
        self._lib = ctypes.CDLL(str(lib_path))
        name = f if isinstance(f, str) else f.name()
        nnz_in, nnz_out = _sizes(self._lib, name)
        if not isinstance(f, str) and (
            nnz_in != [f.nnz_in(i) for i in range(f.n_in())]
            or nnz_out != [f.nnz_out(i) for i in range(f.n_out())]
        ):
            raise OSError(f"{lib_path} does not have the inputs and outputs of {name}")
        self._fn = getattr(self._lib, name)
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [
            ctypes.c_void_p,
            ctypes.c_void_p,
            ctypes.c_void_p,
            ctypes.c_void_p,
            ctypes.c_int,
        ]
        sizes = [ctypes.c_longlong(0) for _ in range(4)]
        getattr(self._lib, f"{name}_work")(*(ctypes.byref(s) for s in sizes))
        n_arg, n_res, n_iw, n_w = (int(s.value) for s in sizes)
        getattr(self._lib, f"{name}_incref")()
        self.inputs = [np.zeros(n, dtype=np.float64) for n in nnz_in]
        self.outputs = [np.zeros(n, dtype=np.float64) for n in nnz_out]
        self._arg = (ctypes.c_void_p * max(n_arg, 1))()
        self._res = (ctypes.c_void_p * max(n_res, 1))()
        for i, buf in enumerate(self.inputs):
            self._arg[i] = buf.ctypes.data
        for i, buf in enumerate(self.outputs):
            self._res[i] = buf.ctypes.data
        self._iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(n_w, 1), dtype=np.float64)
        self._iw_p = self._iw.ctypes.data
        self._w_p = self._w.ctypes.data

    def __call__(self) -> int:
        """Evaluate on the current ``inputs``; returns CasADi's flag (0 = success)."""
        with _CALL_LOCK:
            return int(self._fn(self._arg, self._res, self._iw_p, self._w_p, 0))


def _compiler() -> str | None:
    compiler = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if compiler is None:
        log.info("no C compiler found; the NMPC runs interpreted (slower)")
    return compiler


def _generate(f: casadi.Function, folder: str) -> Path:
    """Write the C source of ``f`` into ``folder``; returns its path."""
    import casadi as ca

    src_name = f"{f.name()}.c"
    cg = ca.CodeGenerator(src_name, {"with_header": False, "casadi_int": "long long int"})
    cg.add(f)
    cg.generate(folder + os.sep)
    return Path(folder) / src_name


def _build(name: str, source: Path, target: Path, compiler: str, link: list[str]) -> bool:
    """Compile ``source`` into ``target`` (with its recorded sha256); False (logged) on failure."""
    _, include = _casadi_paths()
    if not _announced:  # tens of seconds of silence otherwise: shown without -v (cli: "notice")
        _announced.append(True)
        log.info("compiling the NMPC (first run, cached after) ...", extra={"notice": True})
    try:
        log.info("compiling %s once (a few seconds), cached as %s", name, target)
        t0 = time.perf_counter()
        partial = target.with_suffix(f".{os.getpid()}.tmp")
        cmd = [compiler, *_CFLAGS, f"-I{include}", str(source), "-o", str(partial), *link]
        log.debug("running %s", " ".join(cmd))
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=_COMPILE_TIMEOUT_S, check=False)
        if proc.returncode != 0:
            log.warning("compiling %s failed; running interpreted: %s", name, proc.stderr[-500:])
            partial.unlink(missing_ok=True)
            return False
        _install(partial, target)
        log.info("compiled %s in %.1f s", name, time.perf_counter() - t0)
    except (OSError, subprocess.SubprocessError) as exc:
        log.warning("compiling %s failed; running interpreted: %s", name, exc)
        return False
    return True


def _load(target: Path, f: casadi.Function | str) -> NativeFunction | None:
    try:
        return NativeFunction(target, f)
    except (OSError, AttributeError) as exc:
        log.warning("loading %s failed; running interpreted: %s", target, exc)
        return None


def compile_function(f: casadi.Function, libs: tuple[str, ...] = ()) -> NativeFunction | None:
    """Generate C for ``f``, compile it (or reuse the object cached for that source) and load it.

    Returns ``None`` when no compiler is found or compilation fails; the reason is logged
    and the caller keeps the interpreted Function.
    """
    compiler = _compiler()
    if compiler is None:
        return None
    with tempfile.TemporaryDirectory(prefix="pvreplay_cg_") as tmp:
        source = _generate(f, tmp)
        link = _link_args(libs)
        key = hashlib.sha256(
            "\n".join([source.read_text(), compiler, *(_CFLAGS), *link, _casadi_version()]).encode()
        ).hexdigest()[:24]
        target = usable_cache_dir() / f"{f.name()}_{key}.so"
        if not _verified(target) and not _build(f.name(), source, target, compiler, link):
            return None
    return _load(target, f)


@functools.cache
def _own_source_digest() -> str:
    """sha256 of this module: the code generator's options are part of what it generates."""
    return hashlib.sha256(Path(__file__).read_bytes()).hexdigest()


def generation_key(name: str, description: str, libs: tuple[str, ...] = ()) -> str | None:
    """The cache key ``compile_cached`` files ``name`` under (None: no compiler)."""
    compiler = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if compiler is None:
        return None
    parts = [name, description, _own_source_digest(), _casadi_version(), compiler, *_CFLAGS]
    return hashlib.sha256("\n".join([*parts, *_link_args(libs)]).encode()).hexdigest()[:24]


def compile_cached(
    name: str, description: str, build: Callable[[], casadi.Function], libs: tuple[str, ...] = ()
) -> NativeFunction | None:
    """The compiled Function ``name``, from the cache when ``description`` was compiled before.

    ``description`` must determine the generated code: the caller puts in the Function's
    parameters and the source of the code that builds it (``build``, called only on a
    miss; its Function must be called ``name``). The object is loaded only from a private
    cache folder and after its bytes matched the sha256 recorded when it was compiled
    (``usable_cache_dir``, ``_verified``). None when no compiler is found or compiling fails.
    """
    compiler = _compiler()
    key = generation_key(name, description, libs)
    if compiler is None or key is None:
        return None
    target = usable_cache_dir() / f"{name}_g{key}.so"
    if _verified(target):
        log.debug("%s: compiled code from the cache (%s)", name, target)
        native = _load(target, name)
        if native is None:  # this process has it loaded (once per path): the next one rebuilds
            for stale in (target, _digest_path(target)):
                stale.unlink(missing_ok=True)
        return native
    f = build()
    if f.name() != name:
        raise ValueError(f"compile_cached({name!r}): the built Function is called {f.name()!r}")
    with tempfile.TemporaryDirectory(prefix="pvreplay_cg_") as tmp:
        if not _build(name, _generate(f, tmp), target, compiler, _link_args(libs)):
            return None
    return _load(target, f)


def _install(partial: Path, target: Path) -> None:
    """Record the new object's sha256 beside it, then move both in place."""
    digest = _digest_path(target)
    digest_partial = digest.with_name(f"{digest.name}.{os.getpid()}.tmp")
    try:
        fd = os.open(partial, os.O_RDONLY | os.O_CLOEXEC)
        try:
            digest_partial.write_text(_file_sha256(fd) + "\n", encoding="ascii")
        finally:
            os.close(fd)
        partial.replace(target)
        digest_partial.replace(digest)
    except BaseException:
        for p in (partial, digest_partial):
            with contextlib.suppress(OSError):
                p.unlink()
        raise
