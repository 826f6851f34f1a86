"""Issue 12 case 1: nobody without credentials talks on the router, and each process puts only its own keys and
is sent only its inputs (pillars.system.access), checked with real Zenoh sessions on loopback."""
from __future__ import annotations

import time

import pytest

from common.bus import credentials, open_client, open_router
from common.topics import TOPICS
from pillars.system.access import (DICTIONARY, OBSERVER, RATE_HEADROOM, ROUTER_USER, acl_config, allowed,
                                   known_keys, rate_limits, session_users, write_credentials)
from pillars.system.launcher import free_port
from pillars.system.processes import process
from tests.harness import wait_until

NS = "loomo"


# ---- the generated rules, from the tables -------------------------------------------------------------------
def test_each_user_may_put_only_what_the_topic_table_says_it_publishes():
    for user in session_users():
        puts, reads = allowed(user, NS)
        if user == OBSERVER:
            assert puts == set() and reads == set(known_keys(NS))
            continue
        spec = process(user)
        assert {k for k in puts if "@" not in k} == {TOPICS[n].key(NS) for n in spec.publishes}
        # sent its inputs, and its own outputs (for its health check with its own credentials)
        assert {k for k in reads if "@" not in k} == {TOPICS[n].key(NS) for n in spec.subscribes + spec.publishes}
    writers = [u for u in session_users() if f"{NS}/control_cmds" in allowed(u, NS)[0]]
    assert writers == ["control"]


def test_the_acl_denies_every_known_key_a_user_does_not_own():
    acl = acl_config(NS)
    rules = {r["id"]: r for r in acl["rules"]}
    for user in session_users():
        puts, reads = allowed(user, NS)
        deny_put = set(rules[f"{user}-put"]["key_exprs"])
        assert deny_put == set(known_keys(NS)) - puts and not deny_put & puts
        read_rule = rules.get(f"{user}-read")
        assert set(read_rule["key_exprs"] if read_rule else ()) == set(known_keys(NS)) - reads
    assert {s["id"] for s in acl["subjects"]} == set(session_users())


def test_credentials_are_private_and_one_per_user(tmp_path):
    files = write_credentials(tmp_path / "c")
    assert {p.name for p in files} == {f"{u}.cred" for u in [*session_users(), ROUTER_USER]} | {DICTIONARY}
    assert (tmp_path / "c").stat().st_mode & 0o077 == 0          # nobody else may enter the directory
    pw = {credentials(u, tmp_path / "c")[1] for u in session_users()}
    assert len(pw) == len(session_users())                       # no two users share a password
    with pytest.raises(FileExistsError):
        write_credentials(tmp_path / "c")
    with pytest.raises(ConnectionError, match="no Zenoh credentials"):
        credentials("nobody", tmp_path / "c")


# ---- a real router with them ------------------------------------------------------------------------------
@pytest.fixture
def secured(tmp_path):
    creds = tmp_path / "credentials"
    write_credentials(creds)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_router(endpoint, creds / DICTIONARY, acl_config(NS), credentials(ROUTER_USER, creds))
    sessions = []

    def connect(user, directory=creds):
        s = open_client(endpoint, user, directory)
        sessions.append(s)
        return s

    yield endpoint, creds, connect
    for s in sessions:
        s.close()
    router.close()


def _collect(session, key):
    got = []
    session.declare_subscriber(key, lambda sample: got.append((str(sample.key_expr), sample.payload.to_bytes())))
    return got


def test_a_client_without_valid_credentials_cannot_connect(secured, tmp_path):
    endpoint, creds, connect = secured
    with pytest.raises(ConnectionError):
        open_client(endpoint, None)                              # a plain Zenoh client
    forged = tmp_path / "forged"
    forged.mkdir()
    (forged / "control.cred").write_text("control:not-the-password\n")
    with pytest.raises(ConnectionError, match="wrong credentials"):
        open_client(endpoint, "control", forged)


def test_only_control_drives_and_nobody_is_sent_what_it_does_not_read(secured):
    endpoint, creds, connect = secured
    gateway = connect("loomo_gateway")
    cmds = _collect(gateway, f"{NS}/control_cmds")
    everything = _collect(connect("planning"), f"{NS}/**")          # planning reads x_v, map_obj, ...: not camera
    time.sleep(0.5)                                                  # the declarations reach the router
    connect("perception").put(f"{NS}/control_cmds", b"perception")
    connect(OBSERVER).put(f"{NS}/control_cmds", b"observer")
    connect("estimation").put(f"{NS}/control_cmds", b"estimation")
    connect("loomo_gateway").put(f"{NS}/control_cmds", b"gateway")     # (another session: no local delivery)
    connect("control").put(f"{NS}/control_cmds", b"control")
    connect("loomo_gateway").put(f"{NS}/camera", b"image")
    connect("estimation").put(f"{NS}/x_v", b"state")
    assert wait_until(lambda: (f"{NS}/x_v", b"state") in everything, 3.0)
    time.sleep(0.3)
    assert [p for _, p in cmds] == [b"control"]
    # neither the camera nor the commands are planning's inputs: the router never sends them to it
    assert [k for k, _ in everything] == [f"{NS}/x_v"]


# ---- rate limits per session --------------------------------------------------------------------------------
def test_rate_limits_follow_the_topic_table_and_the_clock():
    from common.config import PillarsConfig
    cfg = PillarsConfig()
    (item,) = rate_limits(cfg)
    assert item["flows"] == ["ingress"]
    freq = {r["key_expr"]: r["freq"] for r in item["rules"]}
    assert set(freq) == {t.key(NS) for t in TOPICS.values()}
    assert freq[f"{NS}/x_v"] == pytest.approx(RATE_HEADROOM / cfg.estimation.dt)           # loop-paced
    assert freq[f"{NS}/camera"] == pytest.approx(RATE_HEADROOM * TOPICS["camera"].nominal_hz)  # robot-paced
    fast = cfg.model_copy(update={"clock": cfg.clock.model_copy(update={"rate": 2.0})})
    assert {r["key_expr"]: r["freq"] for r in rate_limits(fast)[0]["rules"]}[f"{NS}/x_v"] == pytest.approx(
        2 * freq[f"{NS}/x_v"])
    driven = cfg.model_copy(update={"clock": cfg.clock.model_copy(update={"mode": "lockstep"})})
    assert rate_limits(driven) == []
    # a loop that reacts to its inputs publishes up to every REACT_GAP (the router's downsampling keeps a minimum
    # interval: a path right after the cycle's was dropped)
    from common.clock import REACT_GAP
    from common.config import config_from_dict
    data = cfg.model_dump(mode="json")
    data["planning"]["react"], data["control"]["react"] = True, False
    reacting = {r["key_expr"]: r["freq"] for r in rate_limits(config_from_dict(data))[0]["rules"]}
    assert reacting[f"{NS}/path"] == pytest.approx(RATE_HEADROOM / REACT_GAP)
    assert reacting[f"{NS}/control_cmds"] == pytest.approx(RATE_HEADROOM / data["control"]["dt"])


def test_a_session_flooding_its_own_key_is_held_to_its_limit_and_another_session_is_not(tmp_path):
    """Issue 12 case 6: the router drops what one session puts beyond RATE_HEADROOM × a key's rate; a second
    session on the same key keeps its own allowance (Zenoh's windows are per session)."""
    from common.config import PillarsConfig
    creds = tmp_path / "credentials"
    write_credentials(creds)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    limits = rate_limits(PillarsConfig())
    router = open_router(endpoint, creds / DICTIONARY, acl_config(NS), credentials(ROUTER_USER, creds), limits)
    limit = {r["key_expr"]: r["freq"] for r in limits[0]["rules"]}[f"{NS}/x_v"]
    sessions = [open_client(endpoint, u, creds) for u in ("planning", "estimation", "estimation")]
    try:
        got = _collect(sessions[0], f"{NS}/x_v")
        time.sleep(0.5)
        flood, steady = sessions[1].declare_publisher(f"{NS}/x_v"), sessions[2].declare_publisher(f"{NS}/x_v")
        t0, n, k = time.monotonic(), 0, 0
        while time.monotonic() - t0 < 2.0:
            flood.put(b"flood")
            n += 1
            if time.monotonic() - t0 >= k * 0.05:          # 20 Hz, the nominal rate
                steady.put(b"steady")
                k += 1
        time.sleep(0.5)
        flooded = sum(p == b"flood" for _, p in got)
        assert n > 20 * limit * 2.0                        # it did flood
        assert flooded <= limit * 2.0 * 1.1 + 2
        assert sum(p == b"steady" for _, p in got) >= k - 2
    finally:
        for s in sessions:
            s.close()
        router.close()
