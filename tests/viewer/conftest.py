from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parents[1] / "data"))


@pytest.fixture
def server() -> Iterator[Any]:
    pytest.importorskip("viser", reason="the viewer extra (viser) is not installed")
    from ports import free_port

    from fpte.viewer.server import start_server

    srv = start_server("127.0.0.1", free_port())
    yield srv
    srv.stop()
