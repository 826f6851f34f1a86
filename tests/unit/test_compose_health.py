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
from tests.harness import wait_until

ROOT = Path(__file__).resolve().parents[2]


def run_health(*args):
    env = {k: v for k, v in os.environ.items() if not k.startswith("PILLARS_")}
    return subprocess.run([sys.executable, "-m", "pillars.system.health", *args], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=30)


def test_process_token_alive_then_gone(router_endpoint):
    bus = Bus(open_client(router_endpoint, None), "loomo", "planning", Clock())
    try:
        # the token reaches the router a moment after the session opens (on a loaded CI machine, after the
        # first 2-s query had given up): asked again until it is there
        assert wait_until(lambda: health.process_alive(router_endpoint, "loomo", "planning", timeout=1.0)[0], 10.0), \
            health.process_alive(router_endpoint, "loomo", "planning", timeout=1.0)[1]
        assert not health.process_alive(router_endpoint, "loomo", "control", timeout=0.5)[0]
        assert not health.process_alive(router_endpoint, "other_ns", "planning", timeout=0.5)[0]
    finally:
        bus.close()
    assert not health.process_alive(router_endpoint, "loomo", "planning", timeout=0.5)[0]


def test_cli_exit_codes(router_endpoint):
    bus = Bus(open_client(router_endpoint, None), "loomo", "estimation", Clock())
    try:
        assert run_health("estimation", "--connect", router_endpoint, "--quiet", "--window", "0").returncode == 0
        # the token without the outputs (x_v, map_obj) is not healthy
        r = run_health("estimation", "--connect", router_endpoint, "--window", "1")
        assert r.returncode == 1 and "loomo/x_v at 0.0 Hz" in r.stderr, r.stderr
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


def test_a_process_is_healthy_only_while_its_outputs_keep_their_rate(router_endpoint):
    import threading
    import time

    from common.config import load_config
    cfg = load_config()                                  # x_v and map_obj every 0.05 s: 20 Hz each
    session = open_client(router_endpoint, None)
    bus = Bus(session, "loomo", "estimation", Clock())
    keys = ["loomo/x_v", "loomo/map_obj"]
    stop = threading.Event()

    def publish():
        while not stop.is_set():
            for k in keys:
                session.put(k, b"counted, not decoded")
            time.sleep(0.05)
    th = threading.Thread(target=publish, daemon=True)
    th.start()
    try:
        ok, why = health.process_alive(router_endpoint, "loomo", "estimation", 2.0, cfg, window=1.0)
        assert ok, why
        keys.remove("loomo/map_obj")                     # Mapping stalls
        ok, why = health.process_alive(router_endpoint, "loomo", "estimation", 2.0, cfg, window=1.0)
        assert not ok and "loomo/map_obj at 0.0 Hz of 20.0" in why and "x_v" not in why, why
    finally:
        stop.set()
        th.join()
        bus.close()
