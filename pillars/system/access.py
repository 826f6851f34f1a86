"""Who may talk on the router: per-process credentials and Zenoh access control, generated from the process and
topic tables (issue 12).

* Authentication: Zenoh user/password.  `pillars credentials --out DIR` writes one `<user>.cred` file per user
  ("user:password", in a directory of mode 0700) and the router's dictionary `router.dict`; `pillars run` and `pillars up` make a
  fresh set in each session's folder.  A process finds its file through $PILLARS_CREDENTIALS (common.env); the
  router refuses every session without a valid pair.  Users: every process of the table that opens a session
  (gateway and pillars, by their process names) and `observer` (the recorder, `pillars topics`, the health
  checks, the run's watch: they read, they publish nothing).
* Access control on the router: each user may put only on the keys it publishes (topic table: `publisher`, and
  its own @stats / @clock/ack keys) and is sent only the keys it reads (`subscribers`, @clock) and its own;
  `observer` reads
  everything and puts nothing.  So only control's session can put `control_cmds`.

Why deny rules over a default of "allow" rather than "deny everything, allow a list": measured on
eclipse-zenoh 1.10.2, (1) with default "deny" no liveliness query is ever answered, whatever the rules allow,
so health checks break; (2) a "deny" rule wins over an "allow" rule that matches the same message, so "deny
loomo/**, allow loomo/control_cmds" denies both.  The rules therefore deny, per user, exactly the namespace's
known keys it has no business with.  A key outside the tables is not denied, but no process subscribes to one.
Liveliness tokens are not filtered by that Zenoh version's ACL at all (a declared rule is ignored), so an
authenticated process could hold another's token: the health check (pillars.system.health) also requires the
process's outputs at their nominal rate, which only that process can publish.
* Rate limits on the router (`rate_limits`, Zenoh's ingress downsampling): from any one session, each Table 1 key
  passes at most RATE_HEADROOM times its rate (the configured sample time, at the clock's rate; robot-paced keys
  their nominal rate); the rest is dropped at the router.  Zenoh keeps the windows per session (measured: two
  sessions flooding one key limited to 20 Hz delivered 78 messages in 2 s), so a process that floods its own key
  cannot crowd out another's.  Seen without it: perception's password flooding all keys at 100,000 puts/s
  (bboxes passing the access control) kept the gateway's Zenoh thread decoding garbage, control's commands
  reached it 1-3 s late and were refused as stale, and the robot never moved.
"""
from __future__ import annotations

import argparse
import os
import secrets
from pathlib import Path

from common.clock import ACK_KEY, CLOCK_KEY, REACT_GAP, STATS_KEY
from common.topics import TOPICS, reacts, sample_time
from pillars.system.processes import PROCESSES, process

OBSERVER = "observer"            # read-only tools: the recorder, pillars topics / record, health checks
DICTIONARY = "router.dict"       # the router's user:password list
CRED_SUFFIX = ".cred"
ROUTER_USER = "router"           # the router's own pair (Zenoh wants one beside the dictionary)


def session_users() -> list[str]:
    """Every user that opens a Zenoh client session in a deployment."""
    return _session_processes() + [OBSERVER]


def _session_processes() -> list[str]:
    """The processes of the table that open a Zenoh session (the router serves them; the robot speaks sockets)."""
    return [p.name for p in PROCESSES if p.role in ("gateway", "pillar")]


def known_keys(namespace: str) -> list[str]:
    """Every key the tables name: the topics, the driven clock, each process's @stats and @clock/ack."""
    keys = [t.key(namespace) for t in TOPICS.values()] + [f"{namespace}/{CLOCK_KEY}"]
    for name in _session_processes():
        keys += [f"{namespace}/{STATS_KEY}/{name}", f"{namespace}/{ACK_KEY}/{name}"]
    return keys


def allowed(user: str, namespace: str) -> tuple[set[str], set[str]]:
    """(keys the user may put, keys the router sends it) among known_keys."""
    if user == OBSERVER:
        return set(), set(known_keys(namespace))
    spec = process(user)
    puts = {TOPICS[n].key(namespace) for n in spec.publishes}
    puts |= {f"{namespace}/{STATS_KEY}/{user}", f"{namespace}/{ACK_KEY}/{user}"}
    # it is also sent what it publishes itself: its health check, run with its credentials, counts its outputs
    reads = {TOPICS[n].key(namespace) for n in spec.subscribes} | {f"{namespace}/{CLOCK_KEY}"} | puts
    return puts, reads


def acl_config(namespace: str) -> dict:
    """The router's `access_control` section."""
    keys = known_keys(namespace)
    rules, subjects, policies = [], [], []
    for user in session_users():
        puts, reads = allowed(user, namespace)
        ids = []
        no_put = [k for k in keys if k not in puts]
        if no_put:
            rules.append({"id": f"{user}-put", "permission": "deny", "flows": ["ingress"],
                          "messages": ["put", "delete"], "key_exprs": no_put})
            ids.append(f"{user}-put")
        no_read = [k for k in keys if k not in reads]
        if no_read:
            rules.append({"id": f"{user}-read", "permission": "deny", "flows": ["egress"],
                          "messages": ["put", "delete"], "key_exprs": no_read})
            ids.append(f"{user}-read")
        subjects.append({"id": user, "usernames": [user]})
        if ids:
            policies.append({"id": user, "rules": ids, "subjects": [user]})
    return {"enabled": True, "default_permission": "allow", "rules": rules, "subjects": subjects,
            "policies": policies}


RATE_HEADROOM = 4.0     # a key's limit per session: this × its rate (jitter and a late tick's catch-up pass)


def rate_limits(cfg) -> list[dict]:
    """The router's `downsampling` section for configuration `cfg`: one ingress rule per Table 1 key.  Only for
    a wall clock: a driven clock (replay, lock-step) runs as fast as its driver, with no rate to hold it to."""
    if cfg.clock.mode != "wall":
        return []
    rules = []
    for t in TOPICS.values():
        dt = sample_time(t.name, cfg)
        hz = 1.0 / dt if dt else t.nominal_hz
        if reacts(t.name, cfg):
            # Zenoh's downsampling keeps a minimum interval between two messages: a reaction right after a
            # tick (REACT_GAP later at least) was dropped at the router, 70 % of the paths (issue 15)
            hz = max(hz, 1.0 / REACT_GAP)
        rules.append({"key_expr": t.key(cfg.namespace), "freq": round(RATE_HEADROOM * hz * cfg.clock.rate, 3)})
    return [{"id": "pillars-rates", "flows": ["ingress"], "messages": ["put", "delete"], "rules": rules}]


def _write(path: Path, text: str) -> None:
    # 0644 inside a 0700 directory: no other host user can reach the files, while a container whose user has
    # another uid (compose.yaml runs uid 10001) can read the one file bind-mounted into it
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(path, 0o644)


def write_credentials(directory: Path, overwrite: bool = False) -> list[Path]:
    """A fresh random password per user: DIR/<user>.cred and DIR/router.dict, in a directory only its owner
    may enter."""
    directory = Path(directory)
    dictionary = directory / DICTIONARY
    if dictionary.exists() and not overwrite:
        raise FileExistsError(f"{dictionary} exists (pass --force to replace every password)")
    directory.mkdir(parents=True, exist_ok=True)
    os.chmod(directory, 0o700)
    pairs = {user: secrets.token_urlsafe(24) for user in [*session_users(), ROUTER_USER]}
    written = []
    for user, pw in pairs.items():
        path = directory / f"{user}{CRED_SUFFIX}"
        _write(path, f"{user}:{pw}\n")
        written.append(path)
    _write(dictionary, "".join(f"{u}:{pw}\n" for u, pw in pairs.items() if u != ROUTER_USER))
    written.append(dictionary)
    return written


def register(sub) -> None:
    s = sub.add_parser("credentials", help="write per-process Zenoh credentials (never commit them)",
                       description="One random password per process user and the router's dictionary, for "
                                   "PILLARS_CREDENTIALS (pillars run / up make their own per session).")
    s.add_argument("--out", required=True, help="directory to write (created, mode 0700)")
    s.add_argument("--force", action="store_true", help="replace an existing set")
    s.set_defaults(fn=_cmd_credentials)


def _cmd_credentials(a: argparse.Namespace) -> int:
    try:
        paths = write_credentials(Path(a.out), overwrite=a.force)
    except FileExistsError as e:
        print(f"pillars credentials: {e}")
        return 2
    print(f"{len(paths)} files in {a.out}: {', '.join(p.name for p in paths)}")
    return 0
