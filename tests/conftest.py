from __future__ import annotations

import socket
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from common.records import block_path

# bench/ and tools/ sit beside tests/ and are not installed: importable from every test module,
# whichever runs first or alone
ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _checkout_entries() -> set[str]:
    """What the checkout holds at its top and in runs/ (dot-entries aside: caches, .venv, .git)."""
    top = {p.name for p in ROOT.iterdir() if not p.name.startswith(".")}
    runs = ROOT / "runs"
    return top | ({f"runs/{p.name}" for p in runs.iterdir()} if runs.is_dir() else set())


@pytest.fixture(autouse=True, scope="session")
def _caches_in_a_temporary_directory(tmp_path_factory):
    """Nor into the home directory: what a tool caches there (tools/omni_bridge.py builds its C
    servo tick into $XDG_CACHE_HOME) goes into this session's temporary directory, for the test
    processes and every process they start."""
    mp = pytest.MonkeyPatch()
    mp.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("xdg-cache")))
    yield
    mp.undo()


@pytest.fixture(autouse=True)
def _nothing_written_into_the_checkout():
    """Tests write only into temporary directories (issue 27 item 14: `make test` left empty
    runs/master-*, runs/netem-*, runs/slave-* behind). Checked around every test, so that the
    failure names the test that wrote."""
    before = _checkout_entries()
    yield
    new = sorted(_checkout_entries() - before)
    if new:
        pytest.fail(f"the test wrote into the checkout: {', '.join(new)} (write into tmp_path: --out, --run-dir)",
                    pytrace=False)


def free_udp_ports(n: int) -> list[int]:
    """n distinct UDP ports free on 127.0.0.1 right now (bound together, then released)."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


@pytest.fixture
def testbed_ports() -> list[int]:
    """Free ports for master, netem (master side), netem (slave side), slave."""
    return free_udp_ports(4)


@pytest.fixture
def port_overrides(testbed_ports) -> list[str]:
    names = ("master_port", "netem_master_port", "netem_slave_port", "slave_port")
    return [f"realtime.{k}={p}" for k, p in zip(names, testbed_ports, strict=True)]


def pid_of(role: str, run_dir: Path) -> int | None:
    """The pid of the testbed process of ``role`` writing into ``run_dir`` (from /proc)."""
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            argv = (p / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if role.encode() in argv and str(run_dir).encode() in argv and b"--orchestrated" in argv:
            return int(p.name)
    return None


class _Watcher(threading.Thread):
    """A fault injector's thread whose failure is raised by ``join()``, in the test that joins it
    (raised in the thread itself, pytest would report it in whichever test ran next)."""

    def __init__(self, watch: Callable[[], None]) -> None:
        super().__init__(target=self._guarded, args=(watch,), daemon=True)
        self.error: BaseException | None = None

    def _guarded(self, watch: Callable[[], None]) -> None:
        try:
            watch()
        except BaseException as e:  # noqa: BLE001 -- handed to join()
            self.error = e

    def join(self, timeout: float | None = None) -> None:
        super().join(timeout)
        if self.error is not None:
            raise self.error


def when_under_way(role: str, run_dir: Path, act: Callable[[int], None], after_B: int = 96_000,
                   timeout_s: float = 120.0) -> threading.Thread:
    """A started thread that calls ``act(pid)`` once, as soon as the master's trace has grown past
    ``after_B`` bytes (the run is under way: ~1.5 s at 96 000, 64 B a row in the blocks the run
    writes, common/records.py) and ``role``'s process is found; its
    ``join()`` fails if that does not happen within ``timeout_s`` (generous: on a loaded host the
    start-up alone has taken 7 s and more). The wall-clock tests' fault injectors (kill, stop,
    freeze) share it."""

    def watch() -> None:
        deadline = time.monotonic() + timeout_s
        trace = block_path(run_dir / "master.csv")
        while time.monotonic() < deadline:
            if trace.exists() and trace.stat().st_size > after_B:
                pid = pid_of(role, run_dir)
                if pid:
                    act(pid)
                    return
            time.sleep(0.02)
        raise AssertionError(f"the {role} was not found under way within {timeout_s:g} s")

    th = _Watcher(watch)
    th.start()
    return th


WIDTHS = ("column", "page")  # the two widths every figure is checked at (3.5 in and 7 in)


def assert_print_ready(fig, width: str) -> None:
    """A figure as it would go to print: the width asked for, no text too small, overlapping or
    outside the figure, every artist labelled (analysis/style.py checks)."""
    import pytest

    from analysis import style

    w, _ = fig.get_size_inches()
    assert w == pytest.approx(style.width_in(width))
    drawn = style.texts(fig)  # the figure drawn once for the three checks of its texts
    small = style.small_texts(fig, among=drawn)
    assert not small, [t.get_text() for t in small]
    assert not style.overlapping_texts(fig, among=drawn)
    assert not style.outside_figure(fig, among=drawn)
    assert not style.unlabelled_artists(fig), [a.get_label() for a in style.unlabelled_artists(fig)]


def png_dpi(data: bytes) -> float:
    """The resolution a PNG declares (its pHYs chunk, pixels per metre), in dots per inch."""
    import struct

    i = data.index(b"pHYs")
    ppm_x, _, unit = struct.unpack(">IIB", data[i + 4:i + 13])
    assert unit == 1
    return ppm_x * 0.0254
