"""The addresses `--rerun serve=HOST[:PORT]` and `--rerun connect=URL` take, checked before anything
is created (no rerun import here: bad usage is answered at once). rig.recording uses the same
reading of them, so what was checked is what is started.

    serve_address("0.0.0.0:9877") -> ("0.0.0.0", 9877)      serve_address("[::1]") -> ("::1", 9876)
    check_connect_url("rerun+http://127.0.0.1:9876/proxy")   # ValueError saying what is wrong
"""

from __future__ import annotations

import errno
import socket
import urllib.parse

SERVE_BIND, SERVE_PORT = "127.0.0.1", 9876  # where `--rerun serve` listens unless told
CONNECT_SCHEMES = ("rerun", "rerun+http", "rerun+https")  # what Rerun's gRPC client takes
CONNECT_PATH = "/proxy"  # the one path a Rerun viewer's gRPC endpoint has


def _port(text: str, what: str) -> int:
    if not (text.isascii() and text.isdigit()) or not 1 <= int(text) <= 65535:
        raise ValueError(f"{what}: the port must be a number in 1..65535, not {text!r}")
    return int(text)


def _host(host: str, what: str) -> str:
    """A host name or an IP address (an IPv6 one without its brackets)."""
    if not host or any(c.isspace() or c in "/[]@?#" for c in host):
        raise ValueError(f"{what}: {host!r} is not a host name or IP address")
    try:
        host.encode("idna")
    except UnicodeError:
        raise ValueError(f"{what}: {host!r} is not a host name or IP address") from None
    return host


def serve_address(text: str | None) -> tuple[str, int]:
    """(host, port) of `serve=HOST`, `serve=HOST:PORT`, `serve=[IPv6]:PORT` or `serve=IPv6`;
    127.0.0.1:9876 for what is not given. ValueError if it is no such address."""
    what = f"--rerun serve={text}"
    text = (text or "").strip()
    if text.startswith("["):  # [IPv6] or [IPv6]:PORT
        host, bracket, rest = text[1:].partition("]")
        if not bracket or (rest and not rest.startswith(":")) or ":" not in host:
            raise ValueError(f"{what}: an IPv6 address goes in brackets, [::1] or [::1]:PORT")
        port = rest[1:] if rest else str(SERVE_PORT)
    elif text.count(":") > 1:  # a bare IPv6 address: no port
        host, port = text, str(SERVE_PORT)
    else:
        host, colon, port = text.partition(":")
        host = host or SERVE_BIND
        port = port if colon else str(SERVE_PORT)
    return _host(host, what), _port(port, what)


def serve_url(host: str, port: int) -> str:
    """The URL a viewer connects to (`rerun --connect URL`), an IPv6 host in brackets."""
    return f"rerun+http://{f'[{host}]' if ':' in host else host}:{port}{CONNECT_PATH}"


def check_can_serve(host: str, port: int) -> None:
    """ValueError if nothing can listen on host:port here: an address of no interface of this
    machine, a host that does not resolve, or a port something listens on already."""
    what = f"--rerun serve={f'[{host}]' if ':' in host else host}:{port}"
    try:
        found = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as err:
        raise ValueError(f"{what}: {host!r} does not resolve ({getattr(err, 'strerror', None) or err})") from None
    family, kind, proto, _, address = found[0]
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # a closed server's TIME_WAIT is no listener
        try:
            probe.bind(address)
        except OSError as err:
            why = "something on this machine listens there already: choose another port" \
                if err.errno == errno.EADDRINUSE else (err.strerror or str(err))
            raise ValueError(f"{what}: cannot listen there: {why}") from None


def check_connect_url(url: str) -> str:
    """The viewer's URL as Rerun takes it, rerun+http://HOST:PORT/proxy (rerun:// or rerun+https://
    too); ValueError saying what is wrong with it."""
    what = f"--rerun connect={url}"
    example = "e.g. connect=rerun+http://127.0.0.1:9876/proxy"
    try:
        parts = urllib.parse.urlsplit(url.strip())
        port = parts.port  # ValueError for a port that is not a number or beyond 65535
    except ValueError as err:
        raise ValueError(f"{what}: not a URL ({err}); {example}") from None
    if parts.scheme not in CONNECT_SCHEMES:
        raise ValueError(f"{what}: the URL must begin with {', '.join(s + '://' for s in CONNECT_SCHEMES)}; {example}")
    if not parts.hostname:
        raise ValueError(f"{what}: the URL names no host; {example}")
    _host(parts.hostname, what)
    if port is not None and not 1 <= port <= 65535:
        raise ValueError(f"{what}: the port must be a number in 1..65535, not {port}")
    if parts.path != CONNECT_PATH or parts.query or parts.fragment or parts.username or parts.password:
        raise ValueError(f"{what}: a Rerun viewer's URL ends in :PORT{CONNECT_PATH} and nothing else; {example}")
    return url.strip()


__all__ = ["CONNECT_PATH", "CONNECT_SCHEMES", "SERVE_BIND", "SERVE_PORT", "check_can_serve", "check_connect_url",
           "serve_address", "serve_url"]
