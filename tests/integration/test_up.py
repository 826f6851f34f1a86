"""`pillars up`: separate OS processes, prefixed logs, and nothing left behind on Ctrl-C or kill -9."""
import os
import signal
import subprocess
import sys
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
    deadline = time.monotonic() + 40
    kids: set[int] = set()
    while time.monotonic() < deadline:
        kids = _children(proc.pid)
        if len(kids) >= 7:           # router, sim, gateway, perception, estimation, planning, control
            break
        time.sleep(0.2)
    time.sleep(3.0)                  # let them connect and exchange data
    return proc, kids


def _wait_gone(pids, timeout=30):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


def test_ctrl_c_stops_everything(tmp_path):
    proc, kids = _start_up(tmp_path)
    assert len(kids) >= 7, f"only {len(kids)} processes started"
    os.killpg(proc.pid, signal.SIGINT)        # what a terminal's Ctrl-C does
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out[-3000:]
    assert _wait_gone(kids) == []
    for name in ("router", "loomo_sim", "loomo_gateway", "perception", "estimation", "planning", "control"):
        assert f"[{name}" in out, f"no prefixed log line from {name}"


def test_kill_9_of_launcher_leaves_no_orphans(tmp_path):
    proc, kids = _start_up(tmp_path)
    assert len(kids) >= 7
    proc.kill()
    proc.wait(timeout=10)
    left = _wait_gone(kids)
    assert left == [], "children survived their launcher: " + ", ".join(
        Path(f"/proc/{p}/cmdline").read_text().replace("\0", " ") for p in left if _alive(p))
