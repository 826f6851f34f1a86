"""The only environment variables Pillars reads.  They are for deployment (compose, several hosts);
every algorithm parameter comes from the configuration file.

PILLARS_ROUTER   Zenoh endpoint every service connects to, e.g. tcp/10.0.0.2:7447 (overrides transport.connect)
PILLARS_CONFIG   path of the configuration file (overridden by --config)
PILLARS_ROBOT_HOST  address of the Loomo (or simulated Loomo) for the gateway (overrides robot.host)
PILLARS_STATE_DIR   directory where a pillar keeps what must survive its restart (estimation's world origin);
                    unset: nothing is kept (`pillars run` and `pillars up` set a fresh one per session)
PILLARS_CREDENTIALS directory of Zenoh credentials (`pillars credentials`): a process reads <user>.cred, the
                    router router.dict; unset: no authentication, no access control (development only)
"""
from __future__ import annotations

import os

ENV_VARS = {
    "PILLARS_ROUTER": "Zenoh endpoint to connect to (overrides transport.connect)",
    "PILLARS_CONFIG": "configuration file path (overridden by --config)",
    "PILLARS_ROBOT_HOST": "robot address for the gateway (overrides robot.host)",
    "PILLARS_STATE_DIR": "directory for state that survives a pillar's restart (unset: none kept)",
    "PILLARS_CREDENTIALS": "directory of Zenoh credentials, <user>.cred and router.dict (unset: open router)",
}


def env(name: str) -> str | None:
    if name not in ENV_VARS:
        raise KeyError(f"{name} is not a documented Pillars environment variable")
    value = os.environ.get(name)
    return value or None
