"""The explorer's ``Host`` guard (DNS rebinding: a page of another site makes the browser
reach this server under the site's own name, which the ``Host`` header then
carries). A server bound to loopback answers only ``Host`` values that are
loopback addresses or ``localhost`` (any port), and requests without the
header. A server bound to another address (``--host 0.0.0.0``, a LAN
address) keeps a guard instead of dropping it: it answers a ``Host`` that is
an IP address (any: a rebinding page cannot bring an address literal, as
its origin would then be that address, not its own site), ``localhost``,
this machine's name (:func:`socket.gethostname`) or the name given to
``--host``; every other name is refused with HTTP 403 and one line. The
command warns, in one line on stderr, that such a server is open to anyone
who can reach it, and names the guard.
"""

from __future__ import annotations

import ipaddress
import socket
from collections.abc import Collection
from urllib.parse import urlsplit

__all__ = ["allowed_host_names", "guard_text", "host_header_allowed", "is_loopback"]


def is_loopback(host: str) -> bool:
    """True when every address ``host`` names is a loopback address."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None)
    except OSError:
        return False
    return bool(infos) and all(ipaddress.ip_address(i[4][0]).is_loopback for i in infos)


def _normal_name(name: str) -> str:
    return name.strip().rstrip(".").lower()


def allowed_host_names(host: str) -> frozenset[str]:
    """The names a server bound to the non-loopback ``host`` answers to, besides
    IP addresses and ``localhost``: this machine's name and ``host`` (lower case).

    Parameters
    ----------
    host
        The address or name given to ``--host``.
    """
    names = {_normal_name(socket.gethostname()), _normal_name(host)}
    return frozenset(n for n in names if n)


def host_header_allowed(host_header: str | None,
                        names: Collection[str] | None = None) -> bool:
    """True when the server answers a request with this ``Host`` header (module docstring).

    A page on another site can make the browser send requests to this
    server under its own domain name (DNS rebinding); the ``Host`` header
    then carries that name. A request without the header (HTTP/1.0) is
    answered.

    Parameters
    ----------
    host_header
        The header's value, or None when the request has none.
    names
        None for a server bound to loopback: only loopback addresses and
        ``localhost`` (any port) are answered. For a server bound to another
        address, the names it answers to besides any IP address and
        ``localhost`` (:func:`allowed_host_names`; compared in lower case,
        without a trailing dot).
    """
    if host_header is None:
        return True
    try:
        name = urlsplit("//" + host_header.strip()).hostname
    except ValueError:  # e.g. an unclosed IPv6 bracket
        return False
    if not name:
        return False
    name = _normal_name(name)
    if name == "localhost" or name.endswith(".localhost"):
        return True
    try:
        address = ipaddress.ip_address(name)
    except ValueError:
        return names is not None and name in {_normal_name(n) for n in names}
    return names is not None or address.is_loopback


def guard_text(names: Collection[str]) -> str:
    """The open server's guard, for its warning and its 403 line."""
    return "an IP address, localhost" + "".join(f", {n}" for n in sorted(names))
