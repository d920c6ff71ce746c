"""``--scheduler``: check the address, warn about plain TCP, and make sure a Dask scheduler answers.

Why: ``dask.distributed.Client`` given an endpoint that is not a Dask scheduler reads its
bytes as a frame length and fails with a ``MemoryError``/``ValueError`` (or a ``TypeError``
for ``tls://`` without certificates), and its half-built client then hangs at exit. So the
address is parsed first, and the scheduler is asked who it is over one bounded connection
before a client is made; anything else is one ``error:`` line, exit 2.
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
from typing import Any

from pvreplay.errors import InputError

log = logging.getLogger(__name__)

#: Seconds to connect to the scheduler and for its answer.
TIMEOUT_S = 5.0
_FORM = "tcp://HOST:PORT"


def _host_port(address: str) -> tuple[str, str, int]:
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    host, colon, port_text = rest.rpartition(":")
    host = host.strip("[]")
    if not colon or not host or "/" in rest or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise InputError(f"--scheduler is not a Dask address ({_FORM}): {address!r}")
    return scheme, host, int(port_text)


def _loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def checked_scheduler(address: str) -> str:
    """The address as ``tcp://host:port``; refuses other schemes, warns when traffic leaves the host.

    ``inproc://`` (a scheduler inside this process, as a test's ``LocalCluster`` has) passes as is.
    """
    if address.startswith("inproc://"):
        return address
    scheme, host, port = _host_port(address.strip())
    if scheme == "tls":
        raise InputError(
            "--scheduler tls:// needs Dask TLS certificates, which pvreplay does not configure",
            hint="reach the scheduler through an SSH tunnel on tcp://127.0.0.1:PORT",
        )
    if scheme != "tcp":
        raise InputError(f"--scheduler supports {_FORM}, not {scheme}://")
    normal = f"tcp://{'[' + host + ']' if ':' in host else host}:{port}"
    if not _loopback(host):
        log.warning(
            "the traffic to the Dask scheduler at %s is not encrypted (plain tcp://): "
            "log paths, configuration and results cross the network readable; "
            "use an SSH tunnel to a tcp://127.0.0.1 address on untrusted networks",
            normal,
        )
    return normal


async def _identity(address: str, timeout: float) -> Any:
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout)
    try:
        await comm.write({"op": "identity", "reply": True})
        return await asyncio.wait_for(comm.read(), timeout)
    finally:
        comm.abort()


def probe(address: str, timeout: float = TIMEOUT_S) -> None:
    """Raise ``InputError`` unless a Dask scheduler answers at ``address`` within ``timeout`` (twice)."""
    try:
        reply = asyncio.run(asyncio.wait_for(_identity(address, timeout), 2 * timeout))
    except Exception as exc:  # garbage bytes give MemoryError/ValueError/OSError/TimeoutError
        detail = str(exc) or type(exc).__name__
        raise InputError(f"cannot reach the Dask scheduler at {address}: {detail}") from exc
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise InputError(f"cannot reach the Dask scheduler at {address}: the endpoint is not one")


def connect(client_class: Any, address: str) -> Any:
    """A ``Client`` for ``address`` once ``probe`` found a scheduler there."""
    if not address.startswith("inproc://"):
        probe(address)
    try:
        return client_class(address, timeout=TIMEOUT_S)
    except Exception as exc:
        raise InputError(f"cannot reach the Dask scheduler at {address}: {exc}") from exc
