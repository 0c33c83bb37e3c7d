"""Start a viser server on a given host and port, or say clearly why not."""

from __future__ import annotations

import socket
from typing import Any

from fpte.errors import ViewerError

INSTALL_HINT = "install the viewer extra: pip install 'fpte[viewer]'"


def import_viser() -> Any:
    try:
        import viser
    except ImportError as exc:
        raise ViewerError(f"the viewer needs viser, which is not installed ({exc}); {INSTALL_HINT}") from exc
    return viser


def check_port_free(host: str, port: int) -> None:
    """Raise ViewerError if ``host:port`` cannot be bound (in use, or not an address here)."""
    if not 0 < port < 65536:
        raise ViewerError(f"--port {port}: must be in 1..65535")
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError as exc:
            raise ViewerError(
                f"cannot listen on {host}:{port} ({exc.strerror or exc}); the port is in use or the "
                "host is not an address of this machine: pick another --port or --host"
            ) from exc


def start_server(host: str = "127.0.0.1", port: int = 8080) -> Any:
    """A running `viser.ViserServer` on exactly ``host:port`` (z up). Stop it with ``.stop()``."""
    viser = import_viser()
    check_port_free(host, port)
    server = viser.ViserServer(host=host, port=port, verbose=False)
    if int(server.get_port()) != port:
        server.stop()
        raise ViewerError(f"port {port} was taken while the viewer started; pick another --port")
    server.scene.set_up_direction("+z")
    server.initial_camera.position = (2.0, -1.2, 1.7)
    server.initial_camera.look_at = (0.6, 0.0, 0.7)
    return server


def url(server: Any) -> str:
    host = server.get_host()
    host = "127.0.0.1" if host in ("0.0.0.0", "") else host
    return f"http://{host}:{server.get_port()}"
