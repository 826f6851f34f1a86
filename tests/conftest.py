import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


@pytest.fixture()
def router_endpoint():
    """A Zenoh router on a free local port: yields its endpoint "tcp/127.0.0.1:<port>", closed after the test."""
    from common.bus import open_router
    from pillars.system.launcher import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_router(endpoint)
    yield endpoint
    router.close()
