"""Starts the processes of the table as separate OS processes, prefixes their logs, stops them all.

No orphans: each child gets PR_SET_PDEATHSIG(SIGTERM), so it is told to stop even when the launcher is
killed with -9; on a normal stop the launcher sends SIGTERM, waits, then SIGKILLs stragglers.
"""
from __future__ import annotations

import collections
import ctypes
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from pillars.system.processes import ProcessSpec

_PR_SET_PDEATHSIG = 1


# prctl is looked up here, in the parent, once: the child runs _die_with_parent between fork and exec, where only
# what is async-signal-safe is safe while other threads run (an experiment batch starts its runs from threads).
# Loading libc there (dlopen) deadlocked a forked child once in about 1000 starts: it never reached exec, and the
# batch waited on it for 36 minutes (suite goal_behind, run 2).
try:
    _PRCTL = ctypes.CDLL("libc.so.6", use_errno=True).prctl
except OSError:                   # not glibc: no parent-death signal
    _PRCTL = None
_SIGTERM = int(signal.SIGTERM)


def _die_with_parent() -> None:  # runs in the child between fork and exec
    if _PRCTL is not None:
        _PRCTL(_PR_SET_PDEATHSIG, _SIGTERM)


def _ephemeral_ports() -> tuple[int, int]:
    """The range the kernel takes outgoing connections' local ports from (Linux; its default elsewhere)."""
    try:
        lo, hi = (int(v) for v in open("/proc/sys/net/ipv4/ip_local_port_range").read().split()[:2])
        return lo, hi
    except (OSError, ValueError):
        return 32768, 60999


def free_port() -> int:
    """A free port on 127.0.0.1 to listen on."""
    return free_port_block(1)


# Ports handed out by this process, most recent last: runs started at once from threads of one process (an
# experiment batch) each check their ports free, then listen a second later; without this two of them were handed
# overlapping ports (a batch run failed with "Address already in use": its robot block held the other's router).
_HANDED_OUT: collections.deque[int] = collections.deque(maxlen=4096)
_HANDED_OUT_LOCK = threading.Lock()


def free_port_block(n: int, start: int = 10000, stop: int | None = None) -> int:
    """A port p such that p .. p+n-1 are all free on 127.0.0.1 (the robot needs 6 in a row), below the kernel's
    ephemeral range, and none handed out by this process recently: a port picked inside the ephemeral range, free
    when checked, was taken by some outgoing connection (a Zenoh session's, of a run in parallel) before the
    simulated Loomo listened on it ("Address already in use")."""
    import random
    if stop is None:
        lo, hi = _ephemeral_ports()
        stop = lo if lo - start > 1000 else 65536        # an ephemeral range reaching down to `start`: all ports
    with _HANDED_OUT_LOCK:
        recent = set(_HANDED_OUT)
        for _ in range(200):
            base = random.randrange(start, stop - n)
            if any(base + i in recent for i in range(n)):
                continue
            socks = []
            try:
                for i in range(n):
                    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                    socks.append(s)
                    s.bind(("127.0.0.1", base + i))
            except OSError:
                continue
            finally:
                for s in socks:
                    s.close()
            _HANDED_OUT.extend(range(base, base + n))
            return base
    raise RuntimeError("no free block of ports")


def wait_port(host: str, port: int, timeout: float, alive=lambda: True) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not alive():
            return False
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False


def cpu_seconds(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    started: float
    log_path: Path | None
    lines: list[str] = field(default_factory=list)
    spec: ProcessSpec | None = None
    args: list[str] = field(default_factory=list)
    env: dict | None = None
    restarts: int = 0                  # how often this process has been started again
    stopping: bool = False             # stopped on purpose: never restarted

    def alive(self) -> bool:
        return self.proc.poll() is None


RESTART_POLICIES = ("no", "on-failure", "unless-stopped")     # as compose's `restart:`
RESTART_DELAY = (0.5, 10.0)        # [s] first back-off, doubling up to this
RESTART_RESET_AFTER = 30.0         # [s] a process that ran this long starts again at the first back-off


class Launcher:
    def __init__(self, log_dir: Path | None = None, echo: bool = True, python: str = sys.executable,
                 env: dict | None = None):
        """env: variables every child gets (a start's own env adds to them)."""
        self.log_dir, self.echo, self.python = log_dir, echo, python
        self.env = dict(env or {})
        self.children: dict[str, Child] = {}
        self._print_lock = threading.Lock()
        width = 14
        self._fmt = "[{:<%d}] {}" % width
        if log_dir:
            log_dir.mkdir(parents=True, exist_ok=True)

    def start(self, spec: ProcessSpec, args: list[str], env: dict | None = None, restarts: int = 0) -> Child:
        full_env = dict(os.environ, PYTHONUNBUFFERED="1")
        for k, v in {**self.env, **(env or {})}.items():          # None: the variable is removed for the child
            if v is None:
                full_env.pop(k, None)
            else:
                full_env[k] = v
        cmd = [self.python, "-m", spec.module, *args]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
                                env=full_env, preexec_fn=_die_with_parent)
        log_path = self.log_dir / f"{spec.name}.log" if self.log_dir else None
        child = Child(spec.name, proc, time.monotonic(), log_path, spec=spec, args=list(args), env=env,
                      restarts=restarts)
        self.children[spec.name] = child
        threading.Thread(target=self._pump, args=(child,), daemon=True, name=f"log-{spec.name}").start()
        return child

    def _pump(self, child: Child) -> None:
        # a restarted process's log goes on in the same file
        f = open(child.log_path, "a" if child.restarts else "w") if child.log_path else None
        if f and child.restarts:
            f.write(f"---- restart {child.restarts} ----\n")
        try:
            for line in child.proc.stdout:
                line = line.rstrip("\n")
                child.lines.append(line)
                if len(child.lines) > 2000:
                    del child.lines[:1000]
                if f:
                    f.write(line + "\n")
                    f.flush()
                if self.echo:
                    with self._print_lock:
                        print(self._fmt.format(child.name, line), flush=True)
        finally:
            if f:
                f.close()

    def cpu_report(self) -> dict[str, tuple[float, float]]:
        """name -> (cpu seconds, wall seconds) for the children still running."""
        now = time.monotonic()
        out = {}
        for c in self.children.values():
            cpu = cpu_seconds(c.proc.pid)
            if cpu is not None:
                out[c.name] = (cpu, now - c.started)
        return out

    def stop(self, name: str, timeout: float = 5.0) -> None:
        c = self.children.get(name)
        if c:
            c.stopping = True
        if c and c.alive():
            c.proc.send_signal(signal.SIGTERM)
            try:
                c.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                c.proc.kill()
                c.proc.wait()

    def stop_all(self, timeout: float = 5.0, order: list[str] | None = None) -> None:
        names = order or list(reversed(list(self.children)))
        for n in names:
            c = self.children.get(n)
            if c:
                c.stopping = True
            if c and c.alive():
                c.proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout
        for n in names:
            c = self.children.get(n)
            if not c:
                continue
            try:
                c.proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.proc.kill()
                c.proc.wait()

    def dead(self) -> list[Child]:
        return [c for c in self.children.values() if not c.alive()]


class RestartSupervisor:
    """Restart policies for the launcher's children, as compose's `restart:` (issue 12): "no"; "on-failure" (a
    non-zero exit code or a signal); "unless-stopped" (any exit).  A process the launcher stops on purpose, and
    the roles in `never` (the simulator ends a run; the recorder would start a new file), are never restarted.
    Back-off: RESTART_DELAY[0] after the exit, doubling per restart up to RESTART_DELAY[1]; a process that ran
    RESTART_RESET_AFTER s starts again at the first delay.  `poll()` is called from the owner's loop; each
    restart is logged and counted in `restarts` (process -> count)."""

    def __init__(self, launcher: Launcher, policy: str = "on-failure", never: tuple[str, ...] = ("robot", "tool"),
                 log=None):
        if policy not in RESTART_POLICIES:
            raise ValueError(f"restart policy {policy!r}: one of {', '.join(RESTART_POLICIES)}")
        self.launcher, self.policy, self.never = launcher, policy, never
        self.restarts: dict[str, int] = {}
        self._due: dict[str, float] = {}           # process -> monotonic time of its restart
        self._log = log

    def wants(self, c: Child) -> bool:
        if c.stopping or self.policy == "no" or c.spec is None or c.spec.role in self.never:
            return False
        return self.policy == "unless-stopped" or c.proc.returncode != 0

    def poll(self) -> list[str]:
        """Restart what is due; returns the names restarted now."""
        now = time.monotonic()
        done = []
        for c in list(self.launcher.children.values()):
            if c.alive() or not self.wants(c):
                continue
            if c.name not in self._due:
                ran = now - c.started
                n = 0 if ran >= RESTART_RESET_AFTER else c.restarts
                delay = min(RESTART_DELAY[1], RESTART_DELAY[0] * 2 ** n)
                self._due[c.name] = now + delay
                if self._log:
                    self._log.warning("process %s exited (code %s) after %.1f s; restarting it in %.1f s "
                                      "(policy %s)", c.name, c.proc.returncode, ran, delay, self.policy)
                continue
            if now < self._due[c.name]:
                continue
            del self._due[c.name]
            self.launcher.start(c.spec, c.args, c.env, restarts=c.restarts + 1)
            self.restarts[c.name] = self.restarts.get(c.name, 0) + 1
            done.append(c.name)
            if self._log:
                self._log.warning("process %s restarted (restart %d)", c.name, self.restarts[c.name])
        return done

    def pending(self, name: str) -> bool:
        """A restart of `name` is scheduled."""
        return name in self._due
