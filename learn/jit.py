"""The shared model kernels compiled for the twin: the same source, numba-compiled.

The world's models (world/model/, mesh/geometry.py, the service judge in mesh/tasks.py) are
written once, as ``@elementwise`` math and ``@batched`` loops in a few primitives
(mesh/geometry.py); numpy runs them in the world. Here they are compiled with numba: the
same functions, their primitives bound to numba's (``select`` to a plain choice, since
``np.where`` on a scalar allocates; ``prange`` to numba's), their callees compiled the same
way. ``kernel(**options)`` compiles a twin kernel that calls them.

Numba's cache does not notice when a compiled callee's source changes, so every kernel built
here is cached under a directory named for the digest of the shared sources: change a model
and the twin compiles afresh.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import inspect
from pathlib import Path

import numba as nb

from mesh.geometry import copy_with, rebind

SOURCES = ("mesh.geometry", "mesh.tasks", "world.model.radio", "world.model.scan",
           "world.model.placement", "learn.jit")


def _choose(c, a, b):
    return a if c else b


PRIMS = {"select": nb.njit(inline="always")(_choose), "prange": nb.prange}


def _digest() -> str:
    h = hashlib.blake2b(nb.__version__.encode(), digest_size=6)
    for name in SOURCES:
        h.update(inspect.getsource(importlib.import_module(name)).encode())
    return h.hexdigest()


CACHE_DIR = Path(__file__).resolve().parent / "__pycache__" / f"kernels-{_digest()}"


@contextlib.contextmanager
def _cache_here():
    old = nb.config.CACHE_DIR
    nb.config.CACHE_DIR = str(CACHE_DIR)      # read when a cached dispatcher is made
    try:
        yield
    finally:
        nb.config.CACHE_DIR = old


def _compile(f, **options):
    with _cache_here():
        return nb.njit(cache=True, error_model="numpy", **options)(f)


def _compile_inline(f):
    return _compile(f, inline="always")


_memo: dict = {}


def compiled(fn):
    """A shared ``@elementwise`` / ``@batched`` function, numba-compiled (serial)."""
    return rebind(fn, PRIMS, _compile_inline, _memo)


def kernel(**options):
    """Decorator: compile a function (a twin kernel, or a shared ``@batched`` loop passed
    directly) whose globals name shared functions, with those compiled by ``compiled``."""
    def deco(fn):
        return _compile(copy_with(fn, PRIMS, _compile_inline, _memo), **options)
    return deco
