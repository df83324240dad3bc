"""numba's njit with on-disk caching, or a no-op where numba is missing or disabled.

numba's cache does not notice when a kernel's callee in another file changes, so the cache lives
in a folder keyed by a hash of every source file of sprbm_sim and sprbm_control (subpackages
included, so the controllers' files too): changed
code can never run stale machine code. The ROS adapters (the `ros` subpackages) are left out:
no kernel lives there or calls into them (a test holds them to it), so editing a node does not
recompile the plant. NUMBA_CACHE_DIR set by the user wins.
NUMBA_DISABLE_JIT=1 runs every kernel as plain Python (slow, for debugging).
"""
import glob
import hashlib
import importlib.util
import os


def _kernel_cache_dir():
    h = hashlib.sha256()
    here = os.path.dirname(os.path.abspath(__file__))
    folders = [here]
    spec = importlib.util.find_spec("sprbm_control")
    if spec is not None and spec.submodule_search_locations:
        folders += list(spec.submodule_search_locations)
    for folder in folders:
        for path in sorted(glob.glob(os.path.join(folder, "**", "*.py"), recursive=True)):
            if os.path.relpath(path, folder).split(os.sep)[0] == "ros":
                continue
            with open(path, "rb") as fh:
                h.update(os.path.relpath(path, folder).encode() + fh.read())
    return os.path.join(cache_root(), h.hexdigest()[:16])


def cache_root():
    """The folder of every source tree's kernel caches (make clean removes it)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "sprbm-numba")


if "NUMBA_CACHE_DIR" not in os.environ:
    try:
        os.environ["NUMBA_CACHE_DIR"] = _kernel_cache_dir()
    except OSError:  # pragma: no cover - unreadable sources: numba's default cache
        pass

# Fused multiply-adds and reassociated sums (vectorized dot products) in the borrow kernels:
# 6-8 % off the offline run. Not "nnan"/"ninf": the kernels test for NaN and Inf (the plant's
# finiteness checks), which those flags would let the compiler delete.
BORROW_FASTMATH = {"contract", "reassoc", "nsz", "arcp"}

def _lock_cache_saves():
    """numba saves a kernel's cache index by read, modify, write, without a lock: two processes
    that compile two versions of one kernel at once (compile_once's two, pytest's workers, the
    graph's nodes on a cold cache) can lose an entry or point it at the other's data file. Each
    save here holds an exclusive lock on a file beside that index."""
    import fcntl
    from numba.core import caching
    cls = getattr(caching, "IndexDataCacheFile", None)
    if cls is None or getattr(cls.save, "locked", False):
        return
    plain = cls.save

    def save(self, key, data):
        os.makedirs(self._cache_path, exist_ok=True)
        with open(self._index_path + ".lock", "w") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                return plain(self, key, data)
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)
    save.locked = True
    cls.save = save


def _link_only_pipeline():
    """numba's compiler for the inner kernels (njit(inner=True)), whose code is only ever linked
    into their callers. numba finalizes every compiled function's library on its own: it links
    the callees' code in, optimizes the whole module and emits its machine code, and a caller then
    links that module again, optimizes it again with its own and emits it all again, so a kernel
    deep in the plant's chain (closure -> dynamics -> RK4 stage -> RK4 step -> capture step) is
    optimized and emitted once per level above it. An inner kernel's library here only links its
    callees' IR: its caller, at the top of the chain (an entry point or a function pointer, which
    numba finalizes as usual), optimizes and emits the chain once. Cached as the IR to link
    (bitcode) instead of machine code; a Python call is refused anyway (KernelOnly)."""
    import llvmlite.binding as ll
    from numba.core import codegen, compiler

    class _NoEnv:
        """The codegen of a link-only library: an environment (numba's per-function object for
        calls back into Python) is set where the code runs, in the caller's library."""
        def __init__(self, cg):
            self._cg = cg

        def __getattr__(self, name):
            return getattr(self._cg, name)

        def set_env(self, env_name, env):
            pass

    class LinkOnlyLibrary(codegen.JITCodeLibrary):
        @property
        def codegen(self):
            return _NoEnv(self._codegen)

        def finalize(self):
            codegen.require_global_compiler_lock()
            self._raise_if_finalized()
            seen = set()
            for library in self._linking_libraries:
                if library not in seen:
                    self._reload_init.update(library._reload_init)
                    seen.add(library)
                    self._final_module.link_in(library._get_module_for_linking(), preserve=True)
            self._finalized = True

        def get_pointer_to_function(self, name):
            return 0                    # never run on its own: no machine code

        def serialize_using_object_code(self):
            self._ensure_finalized()
            return (self.name, "link-only", self._get_module_for_linking().as_bitcode())

    plain_unserialize = codegen.JITCodeLibrary._unserialize.__func__

    def _unserialize(cls, cg, state):
        name, kind, data = state
        if kind != "link-only":
            return plain_unserialize(cls, cg, state)
        lib = LinkOnlyLibrary(cg, name)
        lib._shared_module = ll.parse_bitcode(data)
        lib._finalized = True
        return lib
    codegen.JITCodeLibrary._unserialize = classmethod(_unserialize)

    class LinkOnlyCompiler(compiler.Compiler):
        def compile_extra(self, func):
            if self.state.library is None:
                self.state.library = LinkOnlyLibrary(self.state.targetctx.codegen(), func.__qualname__)
            return super().compile_extra(func)
    return LinkOnlyCompiler


try:
    from numba import njit as _njit
    _lock_cache_saves()
    _LINK_ONLY = _link_only_pipeline()

    from numba.core.registry import CPUDispatcher as _CPUDispatcher

    class KernelOnly(_CPUDispatcher):
        """A kernel compiled for calls from other kernels only (njit(inner=True)): numba's
        Python wrapper, which unboxes every argument for a call from Python, is not built (for
        a kernel of the plant's or the loop's large tuples most of its compilation), so a call
        from Python, which would jump into a missing wrapper, is refused here."""

        def __call__(self, *args, **kws):
            raise TypeError(f"{self.py_func.__module__}.{self.py_func.__qualname__} is compiled for calls "
                            "from other kernels only (sprbm_sim._jit.njit(inner=True)): call its entry point")

    def njit(fn=None, *, borrow=False, first_class=False, inner=False, **kw):
        """first_class=True: a kernel passed to another as a function pointer (a controller's
        step and the closed loop's parts, closed_loop.py), which needs numba's C-callable
        wrapper; every other kernel is compiled without it (no_cfunc_wrapper), which takes ~1 s
        of compilation off each kernel of the plant's and the loop's large tuples.

        borrow=True: a kernel that allocates nothing and keeps no reference to its arguments
        after it returns (it only reads and writes arrays its caller holds) is compiled without
        the runtime's reference counting (numba's _nrt=False). numba otherwise increments and
        decrements, atomically, the count of every array argument, tuple field and view at
        every call; with the kd and PlantData tuples (16 and 59 arrays) that was most of the hot
        kernels' time (docs/performance.md). An allocation inside such a kernel fails to
        compile, so the promise is checked. Such kernels (and what they call) also get
        BORROW_FASTMATH.

        A literal argument in a call from one kernel to another (True, 25) is typed as that
        literal, and numba compiles a version of the callee for each: a callee called with
        several passes a value instead (bool(True), np.int64(25); dynamics_terms' and
        newton_closure's callers), one version, ~15 s of compilation less each.

        inner=True: a kernel that only other kernels call (never Python: a test in
        tests/test_code_rules.py reads every call site) is compiled without numba's Python
        wrapper either (KernelOnly), a third of the plant's compilation, and by the link-only
        pipeline (_link_only_pipeline: no machine code of its own; its callers optimize and
        emit it), a quarter of the rest."""
        kw.setdefault("cache", True)
        if not first_class:
            kw.setdefault("no_cfunc_wrapper", True)
        if borrow:
            kw["_nrt"] = False
            kw.setdefault("fastmath", BORROW_FASTMATH)

        def make(f):
            if inner:
                kw["no_cpython_wrapper"] = True
                kw["pipeline_class"] = _LINK_ONLY
            d = _njit(**kw)(f)
            if inner and isinstance(d, _CPUDispatcher):     # NUMBA_DISABLE_JIT: the function itself
                d.__class__ = KernelOnly
            return d
        return make if fn is None else make(fn)
except ImportError:  # pragma: no cover - numba is pinned in requirements.txt
    def njit(fn=None, *, borrow=False, first_class=False, inner=False, **kw):
        if fn is None:
            return lambda f: f
        return fn


def _make_cycle_counter():
    """cycle_counter(): the CPU's constant-rate time-stamp counter, readable inside compiled
    code (numba has no clock) and cacheable (an LLVM intrinsic, not a ctypes pointer). Calibrate
    its rate against time.perf_counter over a run."""
    try:
        from llvmlite import ir
        from numba.core import cgutils, types
        from numba.extending import intrinsic
    except ImportError:  # pragma: no cover
        return lambda: 0

    @intrinsic
    def cycle_counter(typingctx):
        def codegen(context, builder, signature, args):
            fnty = ir.FunctionType(ir.IntType(64), [])
            fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.readcyclecounter")
            return builder.call(fn, [])
        return types.int64(), codegen
    return cycle_counter


cycle_counter = _make_cycle_counter()
