"""`pillars up`: separate OS processes, prefixed logs, and nothing left behind on Ctrl-C or kill -9."""
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from common.config import PillarsConfig
from pillars.system.launcher import free_port, free_port_block

pytestmark = pytest.mark.integration


def _children(pid: int) -> set[int]:
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid:
                out.add(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = (Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0])
        return state != "Z"
    except OSError:
        return False


PROCESSES = ("router", "loomo_sim", "loomo_gateway", "perception", "estimation", "planning", "control")
START_TIMEOUT = 90.0                 # wall s for every process to start and log (CasADi builds, a loaded CI)


class _Output:
    """Reads `pillars up`'s output while it runs, so a test waits for what it needs, not for a fixed time."""

    def __init__(self, proc):
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._pump, args=(proc,), daemon=True)
        self._thread.start()

    def _pump(self, proc) -> None:
        for line in proc.stdout:
            with self._cond:
                self.lines.append(line)
                self._cond.notify_all()

    def wait_for(self, predicate, timeout: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self.lines), timeout)

    def text(self) -> str:
        self._thread.join(timeout=30)
        with self._cond:
            return "".join(self.lines)


def _logged(names):
    return lambda lines: all(any(line.startswith(f"[{n}") for line in lines) for n in names)


def _start_up(tmp_path):
    port = free_port()
    cfg = PillarsConfig().model_dump(mode="json")
    cfg["transport"] = {"router_listen": f"tcp/127.0.0.1:{port}", "connect": f"tcp/127.0.0.1:{port}"}
    cfg["robot"]["base_port"] = free_port_block(6)
    cfg_path = tmp_path / "c.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    proc = subprocess.Popen([sys.executable, "-m", "pillars.cli", "up", "--config", str(cfg_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
                            start_new_session=True)
    out = _Output(proc)
    # every process has started and said so (its first log line), however long that takes under load
    started = out.wait_for(_logged(PROCESSES), START_TIMEOUT)
    kids = _children(proc.pid)
    if not started:
        os.killpg(proc.pid, signal.SIGKILL)
    assert started, f"not every process logged within {START_TIMEOUT:.0f} s:\n" + "".join(out.lines)[-3000:]
    return proc, kids, out


def _wait_gone(pids, timeout=30):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


def test_ctrl_c_stops_everything(tmp_path):
    proc, kids, out = _start_up(tmp_path)
    assert len(kids) >= 7, f"only {len(kids)} processes started"
    os.killpg(proc.pid, signal.SIGINT)        # what a terminal's Ctrl-C does
    proc.wait(timeout=30)
    text = out.text()
    assert proc.returncode == 0, text[-3000:]
    assert _wait_gone(kids) == []
    for name in PROCESSES:
        assert f"[{name}" in text, f"no prefixed log line from {name}"


def test_kill_9_of_launcher_leaves_no_orphans(tmp_path):
    proc, kids, _ = _start_up(tmp_path)
    assert len(kids) >= 7
    proc.kill()
    proc.wait(timeout=10)
    left = _wait_gone(kids)
    assert left == [], "children survived their launcher: " + ", ".join(
        Path(f"/proc/{p}/cmdline").read_text().replace("\0", " ") for p in left if _alive(p))


def test_router_stops_on_a_signal_that_one_of_its_zenoh_threads_received(tmp_path):
    """The kernel may hand a process-directed signal (a launcher's PR_SET_PDEATHSIG) to any thread; the router's
    main thread must still run its handler and exit (it waited untimed, and outlived its killed launcher in CI)."""
    import ctypes
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "pillars.system.router", "--listen", f"tcp/127.0.0.1:{port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    try:
        out = _Output(proc)
        assert out.wait_for(lambda lines: any("listening" in line for line in lines), START_TIMEOUT)
        threads = sorted(int(t.name) for t in Path(f"/proc/{proc.pid}/task").iterdir())
        other = [t for t in threads if t != proc.pid]
        assert other, "the router has no thread besides its main one"
        SYS_TGKILL = 234                                                   # x86-64
        assert ctypes.CDLL(None, use_errno=True).syscall(SYS_TGKILL, proc.pid, other[-1], signal.SIGTERM) == 0
        proc.wait(timeout=10)                     # well inside STOP_GRACE: the handler ran, not the backstop
        assert proc.returncode == 0, out.text()[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
