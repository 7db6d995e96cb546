"""The server under hostile and careless use (issue #15, the server and process parts), each
against a real ``satcompass serve`` subprocess: half-open connections and slow bodies are closed
on deadlines, oversized headers refused, the connection caps make room for a real client, proxy
headers are not believed unless configured, bad starts are one line and exit 2 with nothing
created, and tokens and abrupt WebSocket closes stay out of the log.

Bounded: a test opens at most a few hundred sockets, all on 127.0.0.0/8."""

from __future__ import annotations

import contextlib
import os
import select
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.conftest import free_port
from tests.serving import ROOT, Server, serve, wait_until

# generous everywhere: the machine may be busy; the deadlines under test are short
TIMEOUTS = """
[server]
header_timeout_s = 1.0
body_timeout_s = 2.0
keep_alive_s = 1.0
max_header_bytes = 8192
max_headers = 40
max_connections = 60
max_connections_per_address = 30
"""


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    tmp = tmp_path_factory.mktemp("security-server")
    cfg = tmp / "limits.toml"
    cfg.write_text(TIMEOUTS)
    with serve(tmp, args=("--config", str(cfg))) as s:
        yield s


def _addr(server: Server) -> tuple[str, int]:
    host, port = server.base.removeprefix("http://").split(":")
    return host, int(port)


def _connect(server: Server, source: str = "127.0.0.1") -> socket.socket:
    s = socket.create_connection(_addr(server), timeout=30, source_address=(source, 0))
    return s


def _closed_by_server(s: socket.socket) -> bool:
    """True when the server has closed (EOF, possibly after a short reply), without blocking."""
    while True:
        r, _, _ = select.select([s], [], [], 0)
        if not r:
            return False
        try:
            data = s.recv(65536)
        except ConnectionResetError:
            return True
        if not data:
            return True


def _reply(s: socket.socket, timeout_s: float = 30.0) -> bytes:
    s.settimeout(timeout_s)
    out = b""
    with contextlib.suppress(ConnectionResetError):
        while chunk := s.recv(65536):
            out += chunk
    return out


def _fds(server: Server) -> int:
    return len(os.listdir(f"/proc/{server.proc.pid}/fd"))


# ------------------------------------------------------------------------------ deadlines


def test_a_request_line_and_nothing_more_is_answered_408_and_closed_after_the_header_timeout(
    server: Server,
) -> None:
    socks = [_connect(server, f"127.0.0.{2 + i % 3}") for i in range(20)]
    try:
        for s in socks:
            s.sendall(b"GET /api/v1/healthz HTTP/1.1\r\n")
        t0 = time.monotonic()
        replies = [_reply(s) for s in socks]
        assert all(r.startswith(b"HTTP/1.1 408") for r in replies), replies[:3]
        assert time.monotonic() - t0 < 25  # 1 s configured; a busy machine is not 25 s late
    finally:
        for s in socks:
            s.close()


def test_a_connection_that_never_sends_a_byte_is_closed_too(server: Server) -> None:
    s = _connect(server, "127.0.0.2")
    try:
        assert _reply(s).startswith(b"HTTP/1.1 408")
    finally:
        s.close()


def test_a_body_that_stops_arriving_is_cut_off_after_the_body_timeout(server: Server) -> None:
    before = len(server.log.read_bytes())
    s = _connect(server, "127.0.0.3")
    try:
        s.sendall(
            b"POST /login HTTP/1.1\r\nhost: x\r\ncontent-type: application/x-www-form-urlencoded"
            b"\r\ncontent-length: 1000\r\n\r\nname=admin"
        )
        t0 = time.monotonic()
        wait_until(lambda: _closed_by_server(s), 30)
        assert time.monotonic() - t0 >= 1.0  # the body deadline (2 s), not the header one
    finally:
        s.close()
    assert httpx.get(server.base + "/api/v1/healthz", timeout=30).status_code == 200
    log = server.log.read_bytes()[before:].decode(errors="replace")
    assert "Traceback" not in log, log[-2000:]  # the route saw a disconnect, quietly


def test_an_idle_kept_alive_connection_is_closed(server: Server) -> None:
    s = _connect(server, "127.0.0.4")
    try:
        s.sendall(b"GET /api/v1/healthz HTTP/1.1\r\nhost: x\r\n\r\n")
        s.settimeout(30)
        assert s.recv(65536).startswith(b"HTTP/1.1 200")
        wait_until(lambda: _closed_by_server(s), 30)
    finally:
        s.close()


def test_a_browser_sized_request_is_answered(server: Server) -> None:
    headers = {f"x-extra-{i}": "v" * 100 for i in range(20)}
    r = httpx.get(server.base + "/api/v1/healthz", headers=headers, timeout=30)
    assert r.status_code == 200


@pytest.mark.parametrize(
    "headers",
    [
        b"x-big: " + b"a" * 20_000 + b"\r\n",  # one header beyond max_header_bytes
        b"".join(b"x-%d: 1\r\n" % i for i in range(60)),  # beyond max_headers, small in bytes
        b"x-slow: " + b"a" * 20_000,  # still unfinished, already too big
        b"x-big: " + b"a" * 20_000 + b"\r\n\r\n",  # complete in the same read
    ],
    ids=["one-big-header", "too-many-headers", "unfinished-big-header", "big-and-complete"],
)
def test_headers_beyond_the_limits_are_refused_with_431(server: Server, headers: bytes) -> None:
    s = _connect(server, "127.0.0.5")
    try:
        s.sendall(b"GET /api/v1/healthz HTTP/1.1\r\nhost: x\r\n" + headers)
        if headers.endswith(b"\r\n") and not headers.endswith(b"\r\n\r\n"):
            s.sendall(b"\r\n")
        assert _reply(s).startswith(b"HTTP/1.1 431")
    finally:
        s.close()
    assert httpx.get(server.base + "/api/v1/healthz", timeout=30).status_code == 200


# ------------------------------------------------------------------------------ caps


def test_a_flood_of_half_open_connections_neither_holds_descriptors_nor_keeps_a_client_out(
    server: Server,
) -> None:
    fds0 = _fds(server)
    token = server.token("read", "flood-watcher")
    stream = httpx.Client(base_url=server.base, timeout=30)
    flood: list[socket.socket] = []
    with stream.stream(
        "GET", "/api/v1/stream", headers={"authorization": f"Bearer {token}"}
    ) as events:
        lines = events.iter_lines()
        wait_until(lambda: next(lines).startswith("event:"), 30)
        try:
            for i in range(300):  # 5x max_connections, from ten addresses
                s = _connect(server, f"127.0.1.{1 + i % 10}")
                s.sendall(b"GET / HTTP/1.1\r\n")
                flood.append(s)
            # the server holds at most its cap (plus its own descriptors)
            assert _fds(server) <= fds0 + 60 + 5
            # a client that sends its request at once still gets in, from any address
            for src in ("127.0.0.1", "127.0.1.1"):
                with httpx.Client(
                    base_url=server.base,
                    timeout=30,
                    transport=httpx.HTTPTransport(local_address=src),
                ) as c:
                    assert c.get("/api/v1/heading", headers={"authorization": f"Bearer {token}"}
                                 ).status_code == 200  # fmt: skip
            # the open stream (in a request, not waiting) was never taken for room
            wait_until(lambda: next(lines).startswith("event:"), 30)
        finally:
            for s in flood:
                s.close()
    stream.close()


# ------------------------------------------------------------------------------ proxy headers


def test_a_forged_x_forwarded_for_does_not_reach_the_audit_trail(server: Server) -> None:
    token = server.token("operate", "xff-operator")
    auth = {"authorization": f"Bearer {token}"}
    r = httpx.post(
        server.base + "/api/v1/corrections/override",
        json={"value_deg": 1.5, "reason": "xff test"},
        headers={**auth, "x-forwarded-for": "203.0.113.77", "x-real-ip": "203.0.113.78"},
        timeout=30,
    )
    assert r.status_code == 200, r.text
    actions = httpx.get(server.base + "/api/v1/actions", headers=auth, timeout=30).json()
    assert "203.0.113.7" not in str(actions)
    mine = [a for a in actions["items"] if a.get("reason") == "xff test"]
    assert mine and mine[0]["remote_addr"] == "127.0.0.1", mine


def test_a_configured_proxy_is_believed(tmp_path: Path) -> None:
    cfg = tmp_path / "proxy.toml"
    cfg.write_text('[server]\ntrusted_proxies = ["127.0.0.0/8"]\n')
    with serve(tmp_path, args=("--config", str(cfg))) as s:
        token = s.token("operate", "via-proxy")
        auth = {"authorization": f"Bearer {token}"}
        r = httpx.post(
            s.base + "/api/v1/corrections/override",
            json={"value_deg": 2.5, "reason": "via proxy"},
            headers={**auth, "x-forwarded-for": "192.0.2.10"},
            timeout=30,
        )
        assert r.status_code == 200, r.text
        actions = httpx.get(s.base + "/api/v1/actions", headers=auth, timeout=30).json()
        mine = [a for a in actions["items"] if a.get("reason") == "via proxy"]
        assert mine and mine[0]["remote_addr"] == "192.0.2.10", mine


# ------------------------------------------------------------------------------ bad starts


def _serve_once(tmp: Path, *args: str, env: dict[str, str] | None = None) -> tuple[int, str]:
    db = tmp / "never.db"
    p = subprocess.run(
        [sys.executable, "-m", "app.cli", "serve", "--db", str(db), *args],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
        env={**os.environ, "SATCOMPASS_ADMIN_PASSWORD": "", **(env or {})},
    )  # fmt: skip
    assert not db.exists() and not list(tmp.glob("never.db*")), "the database was created"
    assert "created user" not in p.stdout + p.stderr  # no admin password printed
    return p.returncode, p.stderr


@pytest.mark.parametrize(
    "case",
    ["not-utf8", "bad-engine", "short-admin-password", "port-in-use", "bad-host", "bad-proxy"],
)
def test_a_bad_start_is_one_line_exit_2_and_nothing_created(tmp_path: Path, case: str) -> None:
    cfg = tmp_path / "c.toml"
    port = str(free_port())
    args: list[str] = ["--host", "127.0.0.1", "--port", port]
    env: dict[str, str] = {}
    holder = None
    if case == "not-utf8":
        cfg.write_bytes(b'[server]\nhost = "127.0.0.1"\n# caf\xe9\n')
        args += ["--config", str(cfg)]
    elif case == "bad-engine":
        cfg.write_text('[engine]\nwindow_samples = "many"\n')
        args += ["--config", str(cfg)]
    elif case == "short-admin-password":
        env["SATCOMPASS_ADMIN_PASSWORD"] = "short"
    elif case == "port-in-use":
        holder = socket.socket()
        holder.bind(("127.0.0.1", int(port)))
        holder.listen()
    elif case == "bad-host":
        args = ["--host", "no-such-host.invalid", "--port", port]
    elif case == "bad-proxy":
        cfg.write_text('[server]\ntrusted_proxies = ["my-proxy"]\n')
        args += ["--config", str(cfg)]
    try:
        code, err = _serve_once(tmp_path, *args, env=env)
    finally:
        if holder is not None:
            holder.close()
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("satcompass serve: "), err
    assert "Traceback" not in err


# ------------------------------------------------------------------------------ logs


def _stream_clients(server: Server, token: str) -> float:
    r = httpx.get(
        server.base + "/api/v1/metrics", headers={"authorization": f"Bearer {token}"}, timeout=30
    )
    for line in r.text.splitlines():
        if line.startswith("satcompass_stream_clients "):
            return float(line.split()[1])
    raise AssertionError(r.text[:500])


def _ws_open(server: Server, path: str) -> socket.socket:
    s = _connect(server)
    s.sendall(
        f"GET {path} HTTP/1.1\r\nhost: {_addr(server)[0]}\r\nupgrade: websocket\r\n"
        "connection: Upgrade\r\nsec-websocket-key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
        "sec-websocket-version: 13\r\n\r\n".encode()
    )
    s.settimeout(30)
    head = b""
    while b"\r\n\r\n" not in head:
        chunk = s.recv(4096)
        assert chunk, head
        head += chunk
    assert head.startswith(b"HTTP/1.1 101"), head
    return s


def test_a_websocket_token_never_reaches_the_log_and_abrupt_closes_print_no_traceback(
    server: Server,
) -> None:
    token = server.token("read", "ws-logger")
    before = len(server.log.read_bytes())
    # abrupt: gone without waiting for the server's close frame (a tab closed), or without one
    for how in ("close-frame", "fin", "half-close", "reset") * 3:
        s = _ws_open(server, f"/api/v1/ws?token={token}")
        s.recv(1)  # the first event frame has begun
        if how == "close-frame":  # 1000, masked with b"abcd"
            s.sendall(b"\x88\x82abcd" + bytes([0x03 ^ ord("a"), 0xE8 ^ ord("b")]))
        elif how == "half-close":
            s.shutdown(socket.SHUT_WR)
            wait_until(lambda s=s: _closed_by_server(s), 30)
        elif how == "reset":
            s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00" + bytes(4))
        s.close()
    # the server has let go of each (no stream client left), and answered once more after
    wait_until(lambda: _stream_clients(server, token) == 0, 60)
    assert httpx.get(server.base + "/api/v1/healthz", timeout=30).status_code == 200
    log = server.log.read_bytes()[before:].decode(errors="replace")
    assert "[accepted]" in log  # the lines are there, only the token is not
    assert token not in log
    assert token[:12] not in log
    assert "Exception in ASGI application" not in log and "Traceback" not in log, log[-3000:]


# ------------------------------------------------------------------------------ descriptors


def _limits_of(pid: int) -> tuple[int, int]:
    for line in Path(f"/proc/{pid}/limits").read_text().splitlines():
        if line.startswith("Max open files"):
            soft, hard = line.split()[3:5]
            return int(soft), int(hard)
    raise AssertionError("no open-files limit")


def test_serve_raises_its_descriptor_limit_to_the_hard_limit_and_keeps_the_cap_below_it(
    tmp_path: Path,
) -> None:
    import resource

    _, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard == resource.RLIM_INFINITY or hard < 1024:
        pytest.skip(f"hard descriptor limit {hard}")
    port = free_port()
    log = tmp_path / "serve.log"
    with log.open("wb") as out:
        p = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port",
             str(port), "--db", str(tmp_path / "s.db")],
            cwd=ROOT, stdout=out, stderr=subprocess.STDOUT,
            env={**os.environ, "SATCOMPASS_ADMIN_PASSWORD": "fd-limit-password-1"},
            preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_NOFILE, (512, hard)),
        )  # fmt: skip
        try:
            wait_until(
                lambda: p.poll() is not None or _limits_of(p.pid)[0] == hard, 120, step_s=0.05
            )
            assert p.poll() is None, log.read_text()
            assert _limits_of(p.pid) == (hard, hard)
        finally:
            p.terminate()
            p.wait(timeout=60)
    # a limit too low for the default cap: the cap comes down, and says so
    p2 = subprocess.run(
        [sys.executable, "-c",
         "import resource, sys; resource.setrlimit(resource.RLIMIT_NOFILE, (1000, 1000)); "
         "from app.cli import _serve_limits; from app.config import load_config; "
         "print(_serve_limits(load_config(None)).max_connections)"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert p2.returncode == 0, p2.stderr
    assert int(p2.stdout) == (1000 - 256) // 2
    assert "max_connections 1000 lowered to 372" in p2.stderr
