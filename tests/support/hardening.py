"""Helpers of the hardening tests: raw HTTP/1.1 on one socket, hostile JSON documents."""

from __future__ import annotations

import socket


def deep(depth: int, leaf: str = "1") -> str:
    """JSON text of `depth` nested objects {"a": {"a": … leaf}}."""
    return '{"a": ' * depth + leaf + "}" * depth


def read_response(sock: socket.socket) -> tuple[int, dict[str, str], bytes]:
    """One HTTP/1.1 response with a Content-Length from `sock`: status, headers, body."""
    data = b""
    while b"\r\n\r\n" not in data:
        part = sock.recv(65536)
        if not part:
            raise ConnectionError(f"the server closed the connection after {data[:200]!r}")
        data += part
    head, _, body = data.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split(" ")[1])
    headers = {k.strip().lower(): v.strip() for k, v in (h.split(":", 1) for h in lines[1:])}
    length = int(headers.get("content-length", "0"))
    while len(body) < length:
        part = sock.recv(65536)
        if not part:
            raise ConnectionError("the server closed the connection inside a body")
        body += part
    return status, headers, body[:length]


def raw_request(
    sock: socket.socket, method: str, path: str, headers: dict[str, bytes], body: bytes = b""
) -> tuple[int, dict[str, str], bytes]:
    """Send one request (header values as raw bytes) and read its response."""
    lines = [f"{method} {path} HTTP/1.1".encode(), b"Host: 127.0.0.1"]
    lines += [k.encode() + b": " + v for k, v in headers.items()]
    lines.append(b"Content-Length: %d" % len(body))
    sock.sendall(b"\r\n".join(lines) + b"\r\n\r\n" + body)
    return read_response(sock)
