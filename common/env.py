"""The only environment variables Pillars reads.  They are for deployment (compose, several hosts);
every algorithm parameter comes from the configuration file.

PILLARS_ROUTER   Zenoh endpoint every service connects to, e.g. tcp/10.0.0.2:7447 (overrides transport.connect)
PILLARS_CONFIG   path of the configuration file (overridden by --config)
PILLARS_ROBOT_HOST  address of the Loomo (or simulated Loomo) for the gateway (overrides robot.host)
"""
from __future__ import annotations

import os

ENV_VARS = {
    "PILLARS_ROUTER": "Zenoh endpoint to connect to (overrides transport.connect)",
    "PILLARS_CONFIG": "configuration file path (overridden by --config)",
    "PILLARS_ROBOT_HOST": "robot address for the gateway (overrides robot.host)",
}


def env(name: str) -> str | None:
    if name not in ENV_VARS:
        raise KeyError(f"{name} is not a documented Pillars environment variable")
    value = os.environ.get(name)
    return value or None
