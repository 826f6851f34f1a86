"""Liveness checks for container healthchecks (compose.yaml) and scripts: exit 0 when healthy, 1 when not.

    python -m pillars.system.health PROCESS          that process's Bus is up: its liveliness token
                                             <namespace>/@alive/PROCESS is seen through the router, and
                                             its loop-paced outputs (topic table) arrive at >= half
                                             their rate over --window s
    python -m pillars.system.health --router         the Zenoh router answers (a client session opens)
    python -m pillars.system.health --listening PORT a TCP socket listens on PORT in this network namespace

The router endpoint is --connect, else $PILLARS_ROUTER, else transport.connect; the namespace comes from
the configuration ($PILLARS_CONFIG or the default).  --listening reads /proc/net/tcp{,6} and never
connects: the simulated Loomo serves one client per port and a probe connection would replace the
gateway's (common.loomo.ProtocolServer), so a connect-based check would break the robot link.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from common.env import env
from common.runtime import add_deployment_arguments, resolve_config_or_report, resolve_endpoint
from pillars.system.access import OBSERVER

EXIT_OK, EXIT_UNHEALTHY, EXIT_CONFIG = 0, 1, 2
RATE_SHARE = 0.5     # an output below this share of its loop's rate is unhealthy
TCP_LISTEN = "0A"    # the kernel's st value for LISTEN in /proc/net/tcp


def listening_ports(proc_net: Path = Path("/proc/net")) -> set[int]:
    """Local ports of the TCP sockets in LISTEN state in this network namespace."""
    ports: set[int] = set()
    for name in ("tcp", "tcp6"):
        try:
            lines = (proc_net / name).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if len(f) > 3 and f[3] == TCP_LISTEN:
                ports.add(int(f[1].rsplit(":", 1)[1], 16))
    return ports


def _user_for(process: str) -> str:
    """The process's own credentials where they are (its container holds only those), else the observer's."""
    d = env("PILLARS_CREDENTIALS")
    return process if d is not None and (Path(d) / f"{process}.cred").is_file() else OBSERVER


def expected_outputs(process: str, cfg) -> dict[str, float]:
    """Loop-paced topics the process publishes -> their rate [Hz, wall clock] in this configuration."""
    from common.topics import TOPICS, sample_time
    from pillars.system.processes import process as spec_of
    out = {}
    for name in spec_of(process).publishes:
        dt = sample_time(name, cfg)
        if dt is not None and TOPICS[name].rate_param:
            out[TOPICS[name].key(cfg.namespace)] = cfg.clock.rate / dt
    return out


def process_alive(endpoint: str, namespace: str, process: str, timeout: float, cfg=None,
                  window: float = 0.0) -> tuple[bool, str]:
    """Its liveliness token, then (cfg given, window > 0) its loop-paced outputs for `window` s: each at least
    RATE_SHARE of its rate.  The token alone is not proof (an authenticated process could hold another's: Zenoh
    1.10's access control does not filter tokens); the outputs only that process may publish."""
    from common.bus import open_client
    try:
        session = open_client(endpoint, _user_for(process))
    except ConnectionError as e:
        return False, str(e)
    try:
        key = f"{namespace}/@alive/{process}"
        if not any(reply.ok is not None for reply in session.liveliness().get(key, timeout=timeout)):
            return False, f"no liveliness token {key} at {endpoint}"
        rates = expected_outputs(process, cfg) if cfg is not None and window > 0 else {}
        if not rates:
            return True, f"{key} alive"
        counts = dict.fromkeys(rates, 0)

        def counter(k):
            def count(_sample):
                counts[k] += 1
            return count
        subs = [session.declare_subscriber(k, counter(k)) for k in rates]
        time.sleep(window)
        for s in subs:
            s.undeclare()
        slow = {k: n / window for k, n in counts.items() if n < RATE_SHARE * rates[k] * window}
        if slow:
            return False, f"{key} alive, but " + ", ".join(
                f"{k} at {hz:.1f} Hz of {rates[k]:.1f}" for k, hz in slow.items())
        return True, f"{key} alive; " + ", ".join(f"{k} {counts[k] / window:.1f} Hz" for k in rates)
    finally:
        session.close()


def router_alive(endpoint: str) -> tuple[bool, str]:
    from common.bus import open_client
    try:
        open_client(endpoint, OBSERVER).close()
    except ConnectionError as e:
        return False, str(e)
    return True, f"router at {endpoint} answers"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m pillars.system.health", description=__doc__.split("\n\n")[0])
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("process", nargs="?", help="process name of the table (its Bus liveliness token)")
    what.add_argument("--router", action="store_true", help="the Zenoh router answers a client session")
    what.add_argument("--listening", type=int, metavar="PORT", help="a TCP socket listens on PORT")
    add_deployment_arguments(p)
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for the token (default 2)")
    p.add_argument("--window", type=float, default=3.0,
                   help="seconds to count the process's loop-paced outputs (0: the token only; default 3)")
    p.add_argument("-q", "--quiet", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.listening is not None:
        ok = args.listening in listening_ports()
        why = f"port {args.listening} {'is' if ok else 'is not'} listening"
    else:
        cfg = resolve_config_or_report("health", args.config)
        if cfg is None:
            return EXIT_CONFIG
        endpoint = resolve_endpoint(args.connect, cfg)
        if args.router:
            ok, why = router_alive(endpoint)
        else:
            ok, why = process_alive(endpoint, cfg.namespace, args.process, args.timeout, cfg, args.window)
    if not args.quiet or not ok:
        print(f"health: {'ok' if ok else 'UNHEALTHY'}: {why}", file=sys.stdout if ok else sys.stderr)
    return EXIT_OK if ok else EXIT_UNHEALTHY


if __name__ == "__main__":
    raise SystemExit(main())
