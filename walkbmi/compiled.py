"""Compile CasADi functions to C once, cache the shared library, and call it with low overhead.

A CasADi ``Function`` called from Python costs 15-45 us of conversion overhead, more than the
arithmetic of the whole biped model. :class:`CompiledFunction` generates C with CasADi's code
generator, compiles it with the system C compiler into a cache folder (keyed by a hash of the C
source, so each distinct function compiles once per machine), and calls the symbol through
``ctypes`` on preallocated numpy buffers. Without a C compiler it falls back to CasADi's own
virtual machine (same results, slower) and says so once.

The cache folder is ``$WALKBMI_CACHE`` or ``~/.cache/walkbmi``.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import time
import warnings
from contextlib import contextmanager
from pathlib import Path

import casadi as ca
import numpy as np

from walkbmi.io import write_bytes

_CASADI_INT = ctypes.c_longlong


def cache_dir() -> Path:
    """Folder for compiled functions (created on demand).

    Returns
    -------
    Path
        ``$WALKBMI_CACHE`` if set, else ``~/.cache/walkbmi``.

    Examples
    --------
    >>> from walkbmi.compiled import cache_dir
    >>> cache_dir().is_dir()
    True
    """
    d = Path(os.environ.get("WALKBMI_CACHE", Path.home() / ".cache" / "walkbmi"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def _compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")


#: The C compiler's flags (besides ``-shared -fPIC``). CasADi's generated code is one long
#: straight-line function per output block (about 1 MB of C for a closed-loop phase); at -O1,
#: GCC 12 spends a third of its time in temporary-expression replacement and the dominator
#: optimizations, which do not make that code faster (measured by ``bench/bench_compile.py``:
#: compile 0.65-0.7x of plain -O1, the same or faster calls, bit-identical results).
FLAGS = ("-O1", "-fno-tree-ter", "-fno-tree-dominator-opts")

#: C compiles of this process: how many and the seconds spent (:func:`compile_stats`)
_STATS = {"functions": 0, "seconds": 0.0}
_LOCK = threading.Lock()


def compile_stats() -> dict:
    """How many functions this process compiled to C, and the wall-clock seconds it took (cache
    hits are not counted; a parallel batch counts once): the first-run compile time, reported
    apart from the work.

    Returns
    -------
    dict
        ``functions`` and ``seconds`` (a copy).

    Examples
    --------
    >>> from walkbmi.compiled import compile_stats
    >>> sorted(compile_stats())
    ['functions', 'seconds']
    """
    return dict(_STATS)


def compile_library(fn: ca.Function, flags=FLAGS, links=()) -> Path | None:
    """Generate C for ``fn`` and compile it to a cached shared library.

    The library's name holds a hash of the C source, the flags and the compiler, so each
    distinct function compiles once per machine; concurrent processes never load a half-written
    library.

    Parameters
    ----------
    fn : casadi.Function
        The function to compile.
    flags : sequence of str
        Compiler flags (besides ``-shared -fPIC``).
    links : sequence of Path
        Shared libraries ``fn``'s C calls into (its external functions,
        :meth:`walkbmi.control.ClosedLoop.rhs_casadi`), linked by their absolute paths.

    Returns
    -------
    Path or None
        The shared library; None without a C compiler or when compiling fails (with a warning).

    Examples
    --------
    >>> import casadi as ca
    >>> from walkbmi.compiled import compile_library
    >>> x = ca.SX.sym("x", 2)
    >>> lib = compile_library(ca.Function("doctest_norm2", [x], [ca.sumsqr(x)]))
    >>> lib is None or lib.name.startswith("doctest_norm2_")
    True
    """
    cc = _compiler()
    if cc is None:
        return None
    links = _absolute(links)
    source, lib = _source_and_library(fn, flags, cc, links)
    return lib if lib.exists() else _build(fn.name(), source, lib, flags, cc, links)


def _absolute(links) -> tuple:
    return tuple(str(Path(link).resolve()) for link in links)


def _source_and_library(fn: ca.Function, flags, cc: str, links=()) -> tuple:
    """The C source of ``fn`` and the cache path its library has (a hash of source, flags,
    compiler and linked libraries in the name)."""
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
        cg.add(fn)
        cg.generate(tmp + os.sep)
        source = (Path(tmp) / f"{fn.name()}.c").read_text()
    text = source + " ".join(flags) + cc + " ".join(links)
    key = hashlib.sha256(text.encode()).hexdigest()[:16]
    return source, cache_dir() / f"{fn.name()}_{key}.so"


def _build(name: str, source: str, lib: Path, flags, cc: str, links=(),
           timed: bool = True) -> Path | None:
    """Compile ``source`` to ``lib`` (None, with a warning, if the compiler fails); ``timed``
    adds its seconds to :func:`compile_stats` (a parallel batch adds its wall time instead).

    One process at a time compiles a given library: the others (pytest-xdist or Dask workers
    that start together) wait for it and load its result instead of compiling it again."""
    with _build_lock(lib):
        if lib.exists():  # built by another process while this one waited
            return lib
        return _compile(name, source, lib, flags, cc, links, timed)


@contextmanager
def _build_lock(lib: Path):
    """An exclusive lock on ``<lib>.lock`` across processes (none where ``fcntl`` is missing)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: concurrent builds stay possible, and harmless (atomic write)
        yield
        return
    with open(lib.with_suffix(".lock"), "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _compile(name: str, source: str, lib: Path, flags, cc: str, links,
             timed: bool) -> Path | None:
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / f"{name}.c"
        src.write_text(source)
        out = Path(tmp) / "out.so"
        t0 = time.perf_counter()
        proc = subprocess.run([cc, *flags, "-shared", "-fPIC", str(src), *links, "-o", str(out)],
                              capture_output=True, text=True)
        with _LOCK:
            _STATS["functions"] += 1
            if timed:
                _STATS["seconds"] += time.perf_counter() - t0
        if proc.returncode != 0:
            warnings.warn(f"compiling {name} failed, using CasADi's VM: {proc.stderr[-500:]}")
            return None
        write_bytes(lib, out.read_bytes())  # atomic: concurrent processes never load half a library
    return lib


def compile_all(fns, compile: bool = True, flags=FLAGS, links=()) -> list:
    """:class:`CompiledFunction` of each of ``fns``, the missing libraries compiled in parallel.

    The C compiler runs as a separate process per function, so a stage that needs several
    functions at once (one per phase, say) compiles them on all cores instead of one after the
    other; each library is cached as by :func:`compile_library`.

    Parameters
    ----------
    fns : sequence of casadi.Function
        The functions (dense inputs and outputs).
    compile : bool
        False: CasADi's VM for all (as :class:`CompiledFunction`).
    flags : sequence of str
        Compiler flags (besides ``-shared -fPIC``).
    links : sequence of Path
        Shared libraries that the functions' C calls into (as :func:`compile_library`'s).

    Returns
    -------
    list of CompiledFunction
        In the order of ``fns``.

    Examples
    --------
    >>> import casadi as ca
    >>> from walkbmi.compiled import compile_all
    >>> x = ca.SX.sym("x", 2)
    >>> f, g = compile_all([ca.Function("doctest_sum", [x], [ca.sum1(x)]),
    ...                     ca.Function("doctest_prod", [x], [x[0] * x[1]])])
    >>> float(f([1.0, 2.0])[0][0]), float(g([3.0, 4.0])[0][0])
    (3.0, 12.0)
    """
    from concurrent.futures import ThreadPoolExecutor

    fns = list(fns)
    cc = _compiler() if compile else None
    if cc is None:
        return [CompiledFunction(fn, compile=compile) for fn in fns]
    links = _absolute(links)
    found = [_source_and_library(fn, flags, cc, links) for fn in fns]
    todo = [(fn.name(), source, lib) for fn, (source, lib) in zip(fns, found)
            if not lib.exists()]
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=max(1, min(len(todo), os.cpu_count() or 1))) as pool:
        built = dict(zip((lib for _, _, lib in todo),
                         pool.map(lambda t: _build(*t, flags, cc, links, timed=False), todo)))
    if todo:
        with _LOCK:
            _STATS["seconds"] += time.perf_counter() - t0
    libs = [built.get(lib, lib) for _, lib in found]  # None: its build failed (warned once)
    return [CompiledFunction(fn, compile=lib is not None, library=lib)
            for fn, lib in zip(fns, libs)]


class CompiledFunction:
    """A CasADi function with dense inputs and outputs, evaluated through compiled C.

    Calling it with numpy arrays returns a tuple of numpy arrays shaped like the outputs
    (vectors as 1-D arrays). The returned arrays are fresh copies.

    Parameters
    ----------
    fn : casadi.Function
        Function with dense inputs and outputs (SX or MX).
    compile : bool
        If False, or no C compiler is found, evaluate with CasADi's VM instead.
    library : Path, optional
        Its compiled library, already built (:func:`compile_all`); None (the default) finds or
        builds it here when ``compile``.

    Attributes
    ----------
    compiled : bool
        Whether calls go through compiled C (False: CasADi's VM).
    library : Path or None
        The shared library (None with CasADi's VM).

    Raises
    ------
    ValueError
        If an input of ``fn`` is sparse.

    Examples
    --------
    >>> import casadi as ca
    >>> import numpy as np
    >>> from walkbmi.compiled import CompiledFunction
    >>> x = ca.SX.sym("x", 2)
    >>> f = CompiledFunction(ca.Function("doctest_outer", [x], [x @ x.T, ca.sumsqr(x)]))
    >>> outer, norm2 = f(np.array([1.0, 2.0]))
    >>> outer, norm2
    (array([[1., 2.],
           [2., 4.]]), array([5.]))
    """

    def __init__(self, fn: ca.Function, compile: bool = True, library: Path | None = None):
        self.fn = fn
        self.name = fn.name()
        for i in range(fn.n_in()):
            if not fn.sparsity_in(i).is_dense():
                raise ValueError(f"{self.name}: input {i} must be dense")
        self._in_shapes = [fn.size_in(i) for i in range(fn.n_in())]
        self._out_shapes = [fn.size_out(i) for i in range(fn.n_out())]
        self._out_dense = [fn.sparsity_out(i).is_dense() for i in range(fn.n_out())]
        lib = library if library is not None else (compile_library(fn) if compile else None)
        self.compiled = lib is not None
        self.library = lib
        if not self.compiled:
            return
        self._lib = ctypes.CDLL(str(lib))
        self._c = getattr(self._lib, self.name)
        self._c.restype = ctypes.c_int
        self._in = [np.zeros(r * c) for r, c in self._in_shapes]
        self._out = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        arg = (ctypes.c_void_p * max(fn.sz_arg(), 1))()
        res = (ctypes.c_void_p * max(fn.sz_res(), 1))()
        for i, b in enumerate(self._in):
            arg[i] = b.ctypes.data
        for i, b in enumerate(self._out):
            res[i] = b.ctypes.data
        self._iw = (_CASADI_INT * max(fn.sz_iw(), 1))()
        self._w = np.zeros(max(fn.sz_w(), 1))
        self._args = (arg, res, self._iw, self._w.ctypes.data_as(ctypes.c_void_p), ctypes.c_int(0))

    def _shape_out(self, i, flat):
        r, c = self._out_shapes[i]
        if not self._out_dense[i]:
            return np.array(ca.DM(self.fn.sparsity_out(i), flat).full())
        if c == 1:
            return flat.copy()
        return flat.reshape((c, r)).T.copy()  # CasADi is column-major

    def __call__(self, *inputs, outputs=None):
        """Evaluate on numpy arrays.

        Parameters
        ----------
        *inputs : array_like
            One array per input of the function, of the input's size (any shape).
        outputs : sequence of int, optional
            The outputs to return, in this order (default: all). The others are computed but
            not copied out: on a function of six outputs called for one, that is 2 us a call.

        Returns
        -------
        tuple of ndarray
            One fresh array per output asked for, 1-D for column vectors.

        Raises
        ------
        TypeError
            If the number of inputs is wrong.
        ValueError
            If an input has the wrong size.
        RuntimeError
            If the compiled code reports a failure.
        """
        if len(inputs) != len(self._in_shapes):
            raise TypeError(f"{self.name} takes {len(self._in_shapes)} inputs, got {len(inputs)}")
        which = range(len(self._out_shapes)) if outputs is None else outputs
        if not self.compiled:
            outs = self.fn.call([np.asarray(x, dtype=float) for x in inputs])
            return tuple(np.array(outs[i].full()).squeeze(axis=1) if outs[i].size2() == 1
                         else np.array(outs[i].full()) for i in which)
        for buf, x, (r, c) in zip(self._in, inputs, self._in_shapes):
            x = np.asarray(x, dtype=float)
            if x.size != buf.size:
                raise ValueError(f"{self.name}: input of size {x.size}, expected {r}x{c}")
            buf[:] = x.ravel(order="F")
        if self._c(*self._args) != 0:
            raise RuntimeError(f"{self.name}: evaluation failed")
        return tuple(self._shape_out(i, self._out[i]) for i in which)
