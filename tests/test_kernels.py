"""The two builds of each numba kernel (common/aot.py): the ahead-of-time one runs only when built
from the current source, and gives what the JIT gives."""

from __future__ import annotations

import importlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from common import aot
from common.rt import kernels as rt_kernels
from master import core as master_core
from master import serve as master_serve
from netem.models import dcf_core
from slave import core as slave_core
from slave import plant
from slave import serve as slave_serve

ALL = (dcf_core.KERNELS, rt_kernels.KERNELS, plant.KERNELS, slave_core.KERNELS, slave_serve.KERNELS,
       master_core.KERNELS, master_serve.KERNELS)
BUILT = [k for k in ALL if k.module is not None]
NEED_BUILD = pytest.mark.skipif(len(BUILT) < len(ALL), reason="no ahead-of-time build here (make builds it)")


@NEED_BUILD
@pytest.mark.parametrize("kernels", BUILT, ids=lambda k: k.extension)
def test_a_build_from_another_source_is_not_run(monkeypatch, kernels):
    assert kernels.load() is kernels.module
    digest = kernels.module.source_digest()
    monkeypatch.setattr(kernels, "digest", lambda: digest + 1)  # the source was edited since the build
    assert kernels.load() is None
    monkeypatch.setattr(kernels, "digest", lambda: digest)
    monkeypatch.setenv(aot.FORCE_JIT_ENV, "jit")
    assert kernels.load() is None


@NEED_BUILD
def test_the_exported_names_are_the_built_functions():
    assert dcf_core.run is dcf_core.KERNELS.module.run
    assert plant.step_sense is plant.KERNELS.module.step_sense
    assert rt_kernels.relay is rt_kernels.KERNELS.module.relay  # the netem's compiled relay
    assert slave_core.step is slave_core.KERNELS.module.step  # what the slave core runs per tick
    assert slave_serve.serve is slave_serve.KERNELS.module.serve  # the real-time slave's ticks
    assert master_core.step is master_core.KERNELS.module.step
    assert master_serve.serve is master_serve.KERNELS.module.serve


@NEED_BUILD
def test_a_dependency_edited_since_the_build_makes_its_callers_stale(monkeypatch):
    """slave.serve has the core, the plant and the receive compiled into it: a build of it from
    another plant source must not run."""
    assert slave_serve.KERNELS.load() is slave_serve.KERNELS.module
    digest = plant.KERNELS.digest()
    monkeypatch.setattr(plant.KERNELS, "digest", lambda: digest + 1)
    assert slave_core.KERNELS.load() is None and slave_serve.KERNELS.load() is None


def test_a_module_that_runs_the_jit_calls_a_built_dependency_through_its_jit_copy():
    k = aot.Kernels(slave_core.__file__, "slave._no_such_build", {}, depends=("slave.plant",))
    dep = k.dependency("slave.plant")
    if plant.KERNELS.module is None:
        assert dep is plant  # both run the JIT: the module itself
    else:
        assert dep is not plant and dep.KERNELS.module is None  # numba can call only the JIT's
        assert dep.step_sense is not plant.step_sense and hasattr(dep.step_sense, "py_func")
    assert os.environ.get(aot.FORCE_JIT_ENV) != "jit" or plant.KERNELS.module is None  # the env restored


def test_the_decorator_leaves_functions_as_written_for_the_built_module(monkeypatch):
    k = aot.Kernels(plant.__file__, "slave._no_such_build", {})
    assert k.module is None and k.kind == "jit"
    monkeypatch.setattr(k, "module", object())

    def f(x):
        return x + 1

    assert k.njit()(f) is f
    assert k.njit()(cache=True, inline="always")(f) is f


def _run(env_kernels: str | None, argv: list[str]) -> dict:
    env = dict(os.environ)
    env.pop(aot.FORCE_JIT_ENV, None)
    if env_kernels:
        env[aot.FORCE_JIT_ENV] = env_kernels
    p = subprocess.run([sys.executable, "-m", "teleop", *argv, "--json"], env=env, capture_output=True, text=True,
                       check=True, timeout=300)
    return json.loads(p.stdout)


TIMING = ("load_s", "run_s", "wall_s", "packets_per_wall_s", "kernel", "realtime_factor")


@pytest.mark.slow  # the JIT compiles the kernels (~30 s) unless numba's cache is warm
@pytest.mark.parametrize("argv", [
    ["channel", "S5", "--set", "channel.model=dcf", "--duration", "3", "--set", "channel.radio.d_m=25",
     "--rate-hz", "1000"],  # saturated, two way
    ["channel", "S5", "--set", "channel.model=dcf", "--duration", "3", "--set", "channel.radio.d_m=130",
     "--set", "traffic.directions=m2s"],
    ["sim", "S3", "--duration", "5", "--seed", "7"],  # the plant, through the twin
    ["sim", "S6", "--duration", "5", "--seed", "2"],
])
def test_aot_and_jit_give_the_same_results(argv):
    if len(BUILT) < len(ALL):
        pytest.skip("no ahead-of-time build here (make builds it)")
    built, jit = _run(None, argv), _run("jit", argv)
    if "kernel" in built:
        assert (built["kernel"], jit["kernel"]) == ("aot", "jit")
    for k in TIMING:
        built.pop(k, None), jit.pop(k, None)
    assert built == jit


def test_make_builds_every_kernel_module_the_builder_lists():
    """The builder runs its modules side by side (testbed/build_kernels.py): none may be dropped,
    and its list is every module with KERNELS (a module it forgets would run the JIT for good)."""
    before = os.environ.get(aot.FORCE_JIT_ENV)
    from testbed import build_kernels

    assert os.environ.get(aot.FORCE_JIT_ENV) == before  # importing the builder leaves the env alone
    assert set(build_kernels.LONGEST_FIRST) <= set(build_kernels.KERNEL_MODULES)
    root = Path(aot.__file__).resolve().parent.parent
    listed = {".".join(f.relative_to(root).with_suffix("").parts)
              for pkg in ("common", "master", "slave", "netem", "testbed") for f in (root / pkg).rglob("*.py")
              if re.search(r"^KERNELS = Kernels\(", f.read_text(), re.MULTILINE)}
    assert listed == set(build_kernels.KERNEL_MODULES)
    if len(BUILT) < len(ALL):
        pytest.skip("no ahead-of-time build here (make builds it)")
    stale = [m for m in build_kernels.KERNEL_MODULES if importlib.import_module(m).KERNELS.module is None]
    assert not stale, f"built by make but not current: {stale}"
