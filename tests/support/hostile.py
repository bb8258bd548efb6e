"""Hand-written hostile HTTP requests, in the classes of the adversarial test of issue 19.

`hostile_cases` lists requests of each class against a seeded service (bench/fuzz_api.py
`seed_database`: terrain `grid`, route configuration `c1`, run 1): deep JSON, huge numbers,
many keys, non-ASCII and raw-byte headers, malformed bodies (syntax, encoding, surrogates,
NUL, missing, wrong type), URLs that are not UTF-8, and cost parameters at their limits.
`scale` multiplies the repetitions (the test suite uses 1). `slow_readers` opens exports
that are never read. Every answer is judged by `fuzz_api.check_response`: no 5xx other
than 503, and a 4xx always has the error body.
"""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

WRITES = [
    ("POST", "/terrains/{t}/routes"),
    ("POST", "/terrains/{t}/runs"),
    ("POST", "/runs/{r}/observations"),
    ("POST", "/runs/{r}/follow"),
    ("PUT", "/profiles/fz-hostile"),
    ("DELETE", "/profiles/fz-hostile"),
]
JSON_BODIES = [
    ("POST", "/terrains/{t}/routes", "params"),
    ("POST", "/terrains/{t}/runs", "notes"),
    ("POST", "/runs/{r}/follow", "seed"),
    ("PUT", "/profiles/fz-hostile", "fit"),
]


@dataclass
class Case:
    """One hostile request: its class, method, path, raw header values and body."""

    kind: str
    method: str
    path: str
    body: bytes | None = None
    headers: dict[str, bytes] = field(default_factory=dict)

    def url(self, terrain: str, run_id: int) -> str:
        return self.path.format(t=terrain, r=run_id)


def _deep(depth: int) -> str:
    return '{"a": ' * depth + "1" + "}" * depth


def _json(kind: str, method: str, path: str, doc: str) -> Case:
    return Case(kind, method, path, doc.encode("utf-8", "surrogatepass"),
                {"Content-Type": b"application/json"})  # fmt: skip


def _deep_json() -> Iterator[Case]:
    for method, path, key in JSON_BODIES:
        extra = {"/terrains/{t}/routes": '"config": "c1", ',
                 "/terrains/{t}/runs": '"category": "H1", '}.get(path, "")  # fmt: skip
        for depth in (17, 33, 255, 1000, 100_000):
            yield _json("deep JSON", method, path, "{" + extra + f'"{key}": {_deep(depth)}}}')
        yield _json("deep JSON", method, path, "[" * 200_000)


HUGE = ["1e308", "-1e308", "1e999", "1" + "0" * 400, "9" * 5000, "-0", "NaN", "Infinity",
        "9223372036854775808", "-9223372036854775809", "1e-400", "123456789012345678901234"]  # fmt: skip


def _huge_numbers() -> Iterator[Case]:
    for number in HUGE:
        for key in ("td", "rl", "inc", "max_segments", "fov_deg", "goal_weight"):
            doc = f'{{"config": "c1", "seed": 1, "params": {{"{key}": {number}}}}}'
            yield _json("huge numbers", "POST", "/terrains/{t}/routes", doc)
        doc = f'{{"start": {{"x": {number}, "y": 0}}, "destination": "g1_1"}}'
        yield _json("huge numbers", "POST", "/terrains/{t}/routes", doc)
        yield _json("huge numbers", "POST", "/terrains/{t}/routes",
                    f'{{"config": "c1", "seed": {number}}}')  # fmt: skip
        for key in ("dt_ms", "speed", "jitter_ms", "smooth_radius", "seed"):
            yield _json("huge numbers", "POST", "/runs/{r}/follow", f'{{"{key}": {number}}}')
        yield _json("huge numbers", "PUT", "/profiles/fz-hostile",
                    f'{{"params": {{}}, "fit": {{"x": {number}}}}}')  # fmt: skip
        yield Case("huge numbers", "GET", f"/runs/{number[:300]}")
        yield Case("huge numbers", "GET", f"/runs?limit={number[:300]}&offset={number[:300]}")
        yield Case("huge numbers", "GET", f"/runs/{{r}}/metrics?v_min={number[:300]}")


def _many_keys() -> Iterator[Case]:
    for n in (999, 1001, 5000, 60_000):
        keys = ", ".join(f'"k{i}": {i}' for i in range(n))
        yield _json("many keys", "POST", "/terrains/{t}/routes",
                    f'{{"config": "c1", "params": {{{keys}}}}}')  # fmt: skip
        yield _json("many keys", "POST", "/terrains/{t}/routes", f'{{"config": "c1", {keys}}}')
        yield _json("many keys", "PUT", "/profiles/fz-hostile",
                    f'{{"params": {{}}, "fit": {{{keys}}}}}')  # fmt: skip
    many = "[" + ", ".join(["1"] * 200_000) + "]"
    yield _json(
        "many keys", "PUT", "/profiles/fz-hostile", f'{{"params": {{}}, "fit": {{"a": {many}}}}}'
    )
    yield Case("many keys", "GET", "/stats?" + "&".join(f"terrain=t{i}" for i in range(2000)))


KEYS = [b"s3cret-Key_12\xc3\xa9", b"\xff\xfe", b"fuzz-key\x80", b"\xe9" * 300, b"fuzz-key ",
        "ключ".encode(), b"fuzz-ke", b"", b"x" * 8000]  # fmt: skip


def _headers() -> Iterator[Case]:
    for method, path in WRITES:
        for key in KEYS:
            body = b'{"config": "c1"}' if method != "DELETE" else None
            yield Case("non-ASCII headers", method, path, body,
                       {"X-API-Key": key, "Content-Type": b"application/json"})  # fmt: skip
    for value in (b"\xff", "Schlüssel".encode(), b"a" * 201, b"ok key", b"\x7f"):
        yield Case("non-ASCII headers", "POST", "/terrains/{t}/routes", b'{"config": "c1"}',
                   {"Idempotency-Key": value, "Content-Type": b"application/json"})  # fmt: skip
    yield Case("non-ASCII headers", "POST", "/terrains/{t}/routes", b'{"config": "c1"}',
               {"Content-Type": b"application/json; charset=\xff"})  # fmt: skip


def _bodies() -> Iterator[Case]:
    for method, path, _ in JSON_BODIES:
        for text in (b"{not json", b'{"a": 1,,}', b"\xff\xfe{}", b'{"a": "\\ud800"}',
                     b'{"notes": "a\\u0000b", "category": "H1"}', b"", b"   ", b"null", b"[]",
                     b'"x"', b"{}" * 1000, b'{"a": "caf\xe9"}'):  # fmt: skip
            yield Case(
                "malformed bodies", method, path, text, {"Content-Type": b"application/json"}
            )
        for ctype in (b"text/plain", b"application/xml", b"multipart/form-data", b""):
            yield Case("malformed bodies", method, path, b"{}", {"Content-Type": ctype})
    for ctype in (b"text/csv", b"application/x-ndjson"):
        for text in (b"timestamp_ms,x,y,z,vx,vy\n" + b"9" * 5000 + b",0,0,0,0,0\n",
                     b'{"timestamp_ms": ' + b"9" * 5000 + b"}\n", b"\xff\xfe\x00\n",
                     b'{"x": ' + b"[" * 5000 + b"}\n", b"\\.\n"):  # fmt: skip
            yield Case("malformed bodies", "POST", "/runs/{r}/observations", text,
                       {"Content-Type": ctype})  # fmt: skip


def _urls() -> Iterator[Case]:
    for path in ("/profiles/%FF", "/profiles/%C3%28", "/terrains/%ED%A0%80", "/runs?category=%FF",
                 "/terrains/%00", "/profiles/a%2Fb", "/runs/1%00", "/stats?terrain=%F0%9F"):  # fmt: skip
        yield Case("non-UTF-8 URLs", "GET", path)
    yield Case("non-UTF-8 URLs", "PUT", "/profiles/%FF", b'{"params": {}}',
               {"Content-Type": b"application/json"})  # fmt: skip


def _costs() -> Iterator[Case]:
    route = "/terrains/{t}/routes"
    for td, rl, inc in ((0, 0, 0), (1, 1, 0), (0, 1e9, 0), (1e9, 0, 1e9), (1e-9, 1e-9, 1e-9)):
        params = {"td": td, "rl": rl, "inc": inc, "max_segments": 1000, "fov_deg": 0}
        yield _json("cost limits", "POST", route,
                    json.dumps({"config": "c1", "seed": 7, "params": params}))  # fmt: skip
    for follow in ({"dt_ms": 1}, {"dt_ms": 1, "speed": 1e-9}, {"smooth_radius": 1e9},
                   {"jitter_ms": 60000, "dt_ms": 1}, {"dt_ms": 60000, "speed": 1e9}):  # fmt: skip
        yield _json("cost limits", "POST", "/runs/{r}/follow", json.dumps(follow))
    for path in ("/runs?limit=1000&offset=10000000", "/runs/{r}/metrics?v_min=0",
                 "/terrains/{t}/metrics?v_min=1e9", "/stats?terrain={t}&confidence=0.999999",
                 "/bands?profile=reference&terrain={t}", "/runs/{r}/observations?format=ndjson",
                 "/stats/classification?terrain={t}", "/runs/{r}/assessment"):  # fmt: skip
        yield Case("cost limits", "GET", path)


CLASSES = (_deep_json, _huge_numbers, _many_keys, _headers, _bodies, _urls, _costs)


def hostile_cases(scale: int = 1) -> list[Case]:
    """Every hand-written case, each class repeated `scale` times."""
    return [c for make in CLASSES for _ in range(scale) for c in make()]


def send(base: str, case: Case, terrain: str, run_id: int, key: bytes | None,
         timeout: float = 120) -> tuple[int, bytes, float]:  # fmt: skip
    """Send `case` over a raw socket (headers as raw bytes); status, body, seconds."""
    host, port = base.rsplit("//", 1)[1].rsplit(":", 1)
    headers = {"Host": host.encode(), "Connection": b"close"}
    if key is not None and "X-API-Key" not in case.headers:
        headers["X-API-Key"] = key
    headers.update(case.headers)
    body = case.body or b""
    head = [f"{case.method} {case.url(terrain, run_id)} HTTP/1.1".encode()]
    head += [k.encode() + b": " + v for k, v in headers.items()]
    if case.body is not None:
        head.append(b"Content-Length: %d" % len(body))
    t0 = time.perf_counter()
    with socket.create_connection((host, int(port)), timeout=timeout) as sock:
        sock.sendall(b"\r\n".join(head) + b"\r\n\r\n" + body)
        data = b""
        while part := sock.recv(1 << 16):
            data += part
    seconds = time.perf_counter() - t0
    head_bytes, _, payload = data.partition(b"\r\n\r\n")
    status = int(head_bytes.split(b" ", 2)[1]) if head_bytes else 0
    if b"transfer-encoding: chunked" in head_bytes.lower():
        payload = _dechunk(payload)
    return status, payload, seconds


def _dechunk(data: bytes) -> bytes:
    out = b""
    while data:
        size_line, _, rest = data.partition(b"\r\n")
        size = int(size_line.split(b";")[0] or b"0", 16)
        if size == 0:
            break
        out += rest[:size]
        data = rest[size + 2 :]
    return out


def slow_readers(base: str, path: str, n: int, hold_s: float) -> list[socket.socket]:
    """Open `n` requests of `path` whose answers are never read; the caller closes them."""
    host, port = base.rsplit("//", 1)[1].rsplit(":", 1)
    socks = []
    for _ in range(n):
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        s.settimeout(30)
        s.connect((host, int(port)))
        s.sendall(f"GET {path} HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())
        socks.append(s)
    time.sleep(hold_s)
    return socks
