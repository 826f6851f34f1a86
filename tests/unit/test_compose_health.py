"""pillars.system.health, the containers' liveness checks: each says healthy when it is and unhealthy when it is not."""
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from pillars.system import health
from common.bus import Bus, open_client
from common.clock import Clock
from pillars.system.launcher import free_port

ROOT = Path(__file__).resolve().parents[2]


def run_health(*args):
    env = {k: v for k, v in os.environ.items() if not k.startswith("PILLARS_")}
    return subprocess.run([sys.executable, "-m", "pillars.system.health", *args], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=30)


def test_process_token_alive_then_gone(router_endpoint):
    bus = Bus(open_client(router_endpoint), "loomo", "planning", Clock())
    try:
        ok, why = health.process_alive(router_endpoint, "loomo", "planning", timeout=2.0)
        assert ok, why
        assert not health.process_alive(router_endpoint, "loomo", "control", timeout=0.5)[0]
        assert not health.process_alive(router_endpoint, "other_ns", "planning", timeout=0.5)[0]
    finally:
        bus.close()
    assert not health.process_alive(router_endpoint, "loomo", "planning", timeout=0.5)[0]


def test_cli_exit_codes(router_endpoint):
    bus = Bus(open_client(router_endpoint), "loomo", "estimation", Clock())
    try:
        assert run_health("estimation", "--connect", router_endpoint, "--quiet").returncode == 0
        r = run_health("perception", "--connect", router_endpoint)
        assert r.returncode == 1 and "UNHEALTHY" in r.stderr
    finally:
        bus.close()
    assert run_health("--router", "--connect", router_endpoint).returncode == 0
    dead = f"tcp/127.0.0.1:{free_port()}"
    assert run_health("--router", "--connect", dead).returncode == 1
    assert run_health("estimation", "--connect", dead).returncode == 1


def test_listening_without_connecting():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        assert port not in health.listening_ports()        # bound is not listening
        s.listen(1)
        assert port in health.listening_ports()
        assert run_health("--listening", str(port), "--quiet").returncode == 0
        s.settimeout(0.2)
        with pytest.raises(socket.timeout):
            s.accept()                                     # the check never connected
    assert run_health("--listening", str(port)).returncode == 1
