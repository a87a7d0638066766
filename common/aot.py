"""numba kernels built ahead of time, used only when built from the very source they came from.

Why two builds of one source: ``import numba`` and loading its cache cost ~0.45 s before the first
packet of ``teleop channel`` (NS2 starts in 0.06 s) and ~1-2 s of every slave's start-up, and a
numba dispatcher costs ~0.3 us more per call than a plain extension function (the twin calls the
plant 10 000 times per simulated second). numba's AOT compiler (``numba.pycc``) turns the same
``@njit`` functions into an extension module that imports without numba. ``make`` builds them
(``python -m testbed.build_kernels``). Where there is no build -- a wheel install, a machine
without a C compiler -- or where the source was edited since, the JIT runs: the same arithmetic
(tests/test_kernels.py checks the outputs are equal), only slower to start.

A kernel module declares what it exports and with which types::

    KERNELS = Kernels(__file__, "slave._plant_aot", {"step": "void(f8[::1], f8, i8, f8, f8[::1])"})
    njit = KERNELS.njit()      # numba's njit, or "as written" when the build will run instead
    ...                        # @njit functions
    KERNELS.rebind(globals())  # at the end: the exported names become the built functions

The build records a digest of the source file's bytes; `Kernels` loads it only when it matches,
so an edited kernel never runs stale code. ``TELEOP_KERNELS=jit`` forces the JIT (the builder and
the equality tests use it).

A kernel module may call another's kernels (the slave's compiled tick calls the plant's and the
shells' receive and send): it names them in ``depends``, its digest covers their sources too (their
code is compiled into its build), and its kernels reach them through ``dependency(name)``, which is
the module itself, or, where this module runs the JIT while that one runs its build, a copy of it
imported with the JIT (numba cannot compile a call into a built extension function)::

    KERNELS = Kernels(__file__, "slave._serve_aot", {...}, depends=("slave.plant",))
    plant = KERNELS.dependency("slave.plant")   # then plant.step_sense(...) inside @njit code
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import shutil
import tempfile
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

FORCE_JIT_ENV = "TELEOP_KERNELS"
DIGEST_EXPORT = "source_digest"


def _as_written(*args: Any, **_options: Any) -> Any:
    """``@njit`` / ``@njit(...)`` that leaves the function as it is (the built one runs instead)."""
    if len(args) == 1 and callable(args[0]):
        return args[0]
    return lambda fn: fn


class Kernels:
    """The ahead-of-time build of one module's kernels, if there is a current one."""

    def __init__(self, source_file: str, extension: str, exports: Mapping[str, str],
                 depends: tuple[str, ...] = ()) -> None:
        self.source = Path(source_file)
        self.extension = extension  # dotted name, a sibling of the source module
        self.exports = dict(exports)  # name -> numba signature
        self.depends = {name: importlib.import_module(name) for name in depends}  # kernel modules it calls
        self.module = self.load()
        self.kind = "aot" if self.module is not None else "jit"
        self.as_written: dict[str, Any] = {}  # the Python functions the build replaced (rebind)

    def digest(self) -> int:
        """The first 60 bits of the SHA-256 of the source file and of every dependency's digest (an
        int64 the extension returns): a dependency edited since the build makes this one stale too."""
        h = hashlib.sha256(self.source.read_bytes())
        for mod in self.depends.values():
            h.update(mod.KERNELS.digest().to_bytes(8, "little"))
        return int(h.hexdigest()[:15], 16)

    def load(self) -> ModuleType | None:
        if os.environ.get(FORCE_JIT_ENV) == "jit":
            return None
        try:
            mod = importlib.import_module(self.extension)
        except ImportError:
            return None
        return mod if getattr(mod, DIGEST_EXPORT)() == self.digest() else None

    def njit(self, refcounts: bool = True) -> Callable[..., Any]:
        """numba's ``njit`` when the JIT runs; when the build runs, numba is never imported.

        ``refcounts=False``: the module's kernels are compiled without numba's reference counting
        (its ``_nrt`` option). numba increments and decrements, atomically, the count of every array
        argument at the entry and exit of every compiled call, and of every inlined one: a third of a
        twin trial went to ``NRT_incref``/``NRT_decref``, for contexts that live as long as the run.
        A module may opt out when its kernels allocate no array and return none (they read and write
        the caller's arrays in place): numba refuses to compile an allocation without the runtime.
        The exported entry points of a build keep the runtime (numba.pycc compiles them with it);
        the saving is in the calls between kernels, where the time goes."""
        if self.module is not None:
            return _as_written
        from numba import njit

        if refcounts:
            return njit

        jit: Any = njit  # ``_nrt`` is a numba option its type stubs do not list

        def njit_borrowing(*args: Any, **options: Any) -> Any:
            if len(args) == 1 and callable(args[0]) and not options:
                return jit(_nrt=False)(args[0])
            return jit(*args, _nrt=False, **options)

        return njit_borrowing

    def dependency(self, name: str) -> ModuleType:
        """The kernel module ``name`` (one of ``depends``) as this module's kernels call it: itself,
        or its JIT copy where this module runs the JIT and that one its build."""
        mod = self.depends[name]
        if self.module is not None or mod.KERNELS.module is None:
            return mod
        return _jit_copy(name)

    def rebind(self, namespace: dict[str, Any]) -> None:
        """Point the exported names of the kernel module at the built functions (if built)."""
        if self.module is not None:
            for name in self.exports:
                self.as_written[name] = namespace[name]
                namespace[name] = getattr(self.module, name)


_JIT_COPIES: dict[str, ModuleType] = {}


def _jit_copy(name: str) -> ModuleType:
    """A second import of the kernel module ``name`` with the JIT forced, kept out of sys.modules
    (the process's own import of it keeps its build); made once per name."""
    if name not in _JIT_COPIES:
        spec = importlib.util.find_spec(name)
        assert spec is not None and spec.loader is not None, name
        copy = importlib.util.module_from_spec(spec)
        before = os.environ.get(FORCE_JIT_ENV)
        os.environ[FORCE_JIT_ENV] = "jit"
        try:
            spec.loader.exec_module(copy)
        finally:
            if before is None:
                os.environ.pop(FORCE_JIT_ENV, None)
            else:
                os.environ[FORCE_JIT_ENV] = before
        _JIT_COPIES[name] = copy
    return _JIT_COPIES[name]


def missing_tool() -> str | None:
    """What an ahead-of-time build needs and this machine lacks (None: nothing)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numba.pycc announces its own future deprecation
            import numba.pycc  # noqa: F401
    except ImportError:
        return "this numba has no numba.pycc"
    if not any(shutil.which(c) for c in (os.environ.get("CC", "cc"), "cc", "gcc")):
        return "no C compiler (cc, gcc)"
    return None


def build(kernels: Kernels, functions: Mapping[str, Any], out_dir: Path | None = None) -> Path:
    """Compile ``functions`` (name -> numba dispatcher, from a module imported with the JIT) into
    ``kernels.extension`` beside the source, with the source digest baked in."""
    if kernels.module is not None:
        raise RuntimeError(f"{kernels.source.name} was imported with its build in use: set {FORCE_JIT_ENV}=jit first")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from numba.pycc import CC
    out_dir = out_dir or kernels.source.parent
    digest = kernels.digest()
    cc = CC(kernels.extension.rpartition(".")[2])
    tmp = Path(tempfile.mkdtemp(prefix=".aot-build-", dir=out_dir))
    cc.output_dir = str(tmp)
    cc.target_cpu = "host"  # what the JIT compiles for, so both builds do the same arithmetic
    for name, sig in kernels.exports.items():
        cc.export(name, sig)(functions[name].py_func)

    def source_digest() -> int:
        return digest  # a closure constant: numba freezes it into the module

    cc.export(DIGEST_EXPORT, "i8()")(source_digest)
    try:
        cc.compile()
        for built in tmp.iterdir():  # renamed into place: a process using the old build keeps its file
            os.replace(built, out_dir / built.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out_dir
