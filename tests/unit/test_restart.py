"""The launcher's restart policies (pillars.system.launcher.RestartSupervisor), with real child processes."""
from __future__ import annotations

import time

import pytest

from pillars.system.launcher import Launcher, RestartSupervisor
from pillars.system.processes import ProcessSpec
from tests.harness import wait_until

# a module run as the child: exits with the code in its first argument after a short while
EXITS = ProcessSpec("exits", "tests.unit.exit_with", "pillar")


def _supervised(tmp_path, policy, code, **kw):
    launcher = Launcher(tmp_path / "logs", echo=False)
    sup = RestartSupervisor(launcher, policy, **kw)
    launcher.start(EXITS, [str(code)])
    return launcher, sup


def _poll_for(sup, seconds):
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        sup.poll()
        time.sleep(0.05)


def test_on_failure_restarts_a_crashed_process_with_back_off_and_counts_it(tmp_path):
    launcher, sup = _supervised(tmp_path, "on-failure", 3)
    try:
        assert wait_until(lambda: (sup.poll() or True) and sup.restarts.get("exits", 0) >= 2, 10.0)
        current = launcher.children["exits"]
        assert current.restarts >= 2 and current.args == ["3"]                # the same command again
        log = (tmp_path / "logs" / "exits.log").read_text()
        assert log.count("exiting with 3") >= 2 and "---- restart 1 ----" in log      # one file, appended
    finally:
        launcher.stop_all()


def test_on_failure_leaves_a_clean_exit_and_no_leaves_everything(tmp_path):
    for policy, code in (("on-failure", 0), ("no", 3)):
        launcher, sup = _supervised(tmp_path / policy, policy, code)
        try:
            _poll_for(sup, 2.0)
            assert sup.restarts == {} and not launcher.children["exits"].alive()
        finally:
            launcher.stop_all()


def test_unless_stopped_restarts_a_clean_exit_but_never_what_was_stopped_on_purpose(tmp_path):
    launcher, sup = _supervised(tmp_path, "unless-stopped", 0)
    try:
        assert wait_until(lambda: (sup.poll() or True) and sup.restarts.get("exits", 0) >= 1, 10.0)
        launcher.stop("exits")
        n = sup.restarts["exits"]
        _poll_for(sup, 2.0)
        assert sup.restarts["exits"] == n
    finally:
        launcher.stop_all()


def test_roles_that_end_a_run_are_never_restarted(tmp_path):
    launcher, sup = _supervised(tmp_path, "unless-stopped", 3, never=("pillar",))
    try:
        _poll_for(sup, 2.0)
        assert sup.restarts == {}
    finally:
        launcher.stop_all()


def test_an_unknown_policy_is_refused(tmp_path):
    with pytest.raises(ValueError, match="restart policy"):
        RestartSupervisor(Launcher(None, echo=False), "always")


def test_ports_handed_out_at_once_from_threads_never_overlap():
    """An experiment batch starts its runs from threads, each asking for a router port and a block of 6: the
    ports are free when checked and listened on a second later, so one process must not hand one out twice.
    A narrow range makes an overlap certain without the bookkeeping (40 blocks of 7 in 400 ports)."""
    import threading

    from pillars.system.launcher import free_port_block
    got, lock = [], threading.Lock()

    def ask():
        base = free_port_block(7, start=20000, stop=20400)
        with lock:
            got.append(base)

    threads = [threading.Thread(target=ask) for _ in range(40)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    ports = [b + i for b in got for i in range(7)]
    assert len(got) == 40 and len(set(ports)) == len(ports)
