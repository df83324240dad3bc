"""numba's njit with on-disk caching, or a no-op where numba is missing or disabled.

NUMBA_DISABLE_JIT=1 runs every kernel as plain Python (slow, for debugging)."""
try:
    from numba import njit as _njit

    def njit(fn=None, **kw):
        kw.setdefault("cache", True)
        if fn is None:
            return lambda f: _njit(**kw)(f)
        return _njit(**kw)(fn)
except ImportError:  # pragma: no cover - numba is pinned in requirements.txt
    def njit(fn=None, **kw):
        if fn is None:
            return lambda f: f
        return fn
