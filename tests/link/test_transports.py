"""Transports over real loopback sockets and real ptys: one suite over every pair kind.

As pyserial runs one test suite over real and virtual ports, ``pair`` yields (near, far)
transports of each kind: a UDP server with a client attached, and a pty whose slave is opened
with the ``serial:`` scheme.
"""

from __future__ import annotations

import os
import selectors
import termios

import numpy as np
import pytest

from link.transports import TransportError, open_transport
from link.transports.pty import PENDING_LIMIT_BYTES


def _udp_pair():
    server = open_transport("udpin:127.0.0.1:0")
    client = open_transport("udpout:" + server.endpoint.removeprefix("udp:"))
    return server, client


def _pty_pair():
    master = open_transport("pty:")
    slave = open_transport(f"serial:{master.endpoint}?baud=115200")
    return master, slave


def _tcp_pair():
    server = open_transport("tcpin:127.0.0.1:0")
    client = open_transport(server.endpoint + "?timeout=2")
    return server, client


PAIRS = {"udp": _udp_pair, "pty": _pty_pair, "tcp": _tcp_pair}


@pytest.fixture(params=sorted(PAIRS))
def pair(request):
    near, far = PAIRS[request.param]()
    if request.param == "udp":
        far.write(b"hello")  # the server learns its peer from the first datagram
        assert near.read(1.0) == b"hello"
    if request.param == "tcp":
        near.read(1.0)  # the server accepts its peer when the listening socket is readable
        assert near.connected and far.connected
    yield near, far
    near.close()
    far.close()


def _read_exactly(t, n: int, timeout_s: float = 5.0) -> bytes:
    out = bytearray()
    for _ in range(int(timeout_s / 0.05)):
        out += t.read(0.05)
        if len(out) >= n:
            break
    return bytes(out)


def test_bytes_pass_both_ways(pair):
    near, far = pair
    near.write(b"\xfd\x09down")
    assert _read_exactly(far, 6) == b"\xfd\x09down"
    far.write(b"\xfe\x05up")
    assert _read_exactly(near, 4) == b"\xfe\x05up"
    assert near.stats.bytes_written >= 6 and far.stats.bytes_read == 6


def test_control_bytes_pass_untouched(pair):
    """CR, LF, ^C, XON/XOFF, DEL, NUL: a cooked tty would eat or map these."""
    near, far = pair
    special = bytes([0x0D, 0x0A, 0x03, 0x11, 0x13, 0x7F, 0x00, 0x1A, 0x04, 0xFF]) * 3
    near.write(special)
    assert _read_exactly(far, len(special)) == special
    far.write(special)
    assert _read_exactly(near, len(special)) == special


def test_random_stream_arrives_intact_and_in_order(pair):
    near, far = pair
    rng = np.random.default_rng(4)
    data = rng.integers(0, 256, 200_000, dtype=np.uint8).tobytes()
    got = bytearray()
    for i in range(0, len(data), 1000):
        near.write(data[i : i + 1000])
        got += far.read(0.0)
    got += _read_exactly(far, len(data) - len(got))
    assert bytes(got) == data


def test_read_times_out_empty(pair):
    near, far = pair
    assert near.read(0.05) == b""
    assert far.read(0.0) == b""


def test_fileno_works_with_selectors(pair):
    near, far = pair
    with selectors.DefaultSelector() as sel:
        sel.register(far.fileno(), selectors.EVENT_READ)
        assert sel.select(0.0) == []
        near.write(b"x")
        assert sel.select(2.0)
    assert far.read(1.0) == b"x"


def test_vanished_peer_never_raises(pair):
    near, far = pair
    far.close()
    for _ in range(5):
        near.write(b"into the void")
        near.read(0.01)
    assert not near.closed
    assert far.read(0.0) == b"" and far.write(b"closed") is None


def test_context_manager_closes():
    with open_transport("udpin:127.0.0.1:0") as t:
        fd = t.fileno()
        assert fd >= 0
    assert t.closed
    with open_transport("pty:") as p:
        path = p.endpoint
        assert os.path.exists(path)
    assert p.closed


def test_udpin_before_any_peer_counts_drops():
    with open_transport("udpin:127.0.0.1:0") as t:
        t.write(b"nobody")
        assert t.stats.bytes_dropped == 6 and t.stats.notes["no_peer"] == 1


def test_udpin_replies_to_the_last_peer():
    with open_transport("udpin:127.0.0.1:0") as server:
        addr = server.endpoint.removeprefix("udp:")
        with open_transport("udpout:" + addr) as a, open_transport("udpout:" + addr) as b:
            a.write(b"a")
            assert server.read(1.0) == b"a"
            b.write(b"b")
            assert server.read(1.0) == b"b"
            server.write(b"reply")
            assert b.read(1.0) == b"reply"
            assert a.read(0.05) == b""


def test_udpout_to_closed_port_counts_errors():
    with open_transport("udpin:127.0.0.1:0") as gone:
        addr = gone.endpoint.removeprefix("udp:")
    with open_transport("udpout:" + addr) as t:
        for _ in range(3):
            t.write(b"ping")
            assert t.read(0.05) == b""
        assert t.stats.read_errors + t.stats.write_errors >= 1


def test_udpin_ephemeral_port_is_reported():
    with open_transport("udpin:127.0.0.1:0") as t:
        host, port = t.endpoint.removeprefix("udp:").rsplit(":", 1)
        assert host == "127.0.0.1" and int(port) > 0


def test_pty_master_and_slave_are_raw():
    with open_transport("pty:") as p:
        for fd in (p.master_fd, p.slave_fd):
            iflag, oflag, cflag, lflag, *_ = termios.tcgetattr(fd)
            assert not lflag & (termios.ECHO | termios.ICANON | termios.ISIG | termios.IEXTEN)
            assert not oflag & termios.OPOST
            assert not iflag & (termios.ICRNL | termios.IXON | termios.ISTRIP | termios.INLCR)
            assert cflag & termios.CSIZE == termios.CS8
        assert not os.get_blocking(p.master_fd)


def test_pty_link_symlink_made_and_removed(tmp_path):
    link = tmp_path / "radio0"
    with open_transport(f"pty:?link={link}") as p:
        assert os.readlink(link) == p.endpoint
        with open_transport(f"serial:{link}") as s:
            s.write(b"via link")
            assert _read_exactly(p, 8) == b"via link"
    assert not link.exists() and not link.is_symlink()


def test_pty_overflow_with_no_reader_is_bounded_and_counted():
    with open_transport("pty:") as p:
        for _ in range(64):
            p.write(bytes(16384))
        assert p.pending_bytes <= PENDING_LIMIT_BYTES
        assert p.stats.bytes_dropped > 0 and p.stats.notes["buffer_full"] >= 1


def test_serial_far_end_closing_is_counted_not_raised():
    p = open_transport("pty:")
    s = open_transport(f"serial:{p.endpoint}")
    p.close()
    assert s.read(0.05) == b""
    s.write(b"x" * 10)
    s.close()


@pytest.mark.parametrize(
    "url, words",
    [
        ("tcpx:127.0.0.1:5760", "unknown transport scheme 'tcpx'"),
        ("tcp:127.0.0.1:0", "not 0"),
        ("tcp:127.0.0.1:5760?retries=3", "unknown option 'retries'"),
        ("tcp:127.0.0.1:5760?timeout=soon", "timeout='soon'"),
        ("nonsense", "no scheme"),
        ("udpin:127.0.0.1:0?mode=fast", "unknown option 'mode'"),
        ("udpout:127.0.0.1", "expected HOST:PORT"),
        ("udpout:127.0.0.1:http", "not an integer"),
        ("udpout:127.0.0.1:0", "not 0"),
        ("udpin:127.0.0.1:70000", "out of range"),
        ("serial:", "needs a device"),
        ("serial:/dev/null?baud=fast", "baud='fast'"),
        ("serial:/dev/null?rtscts=maybe", "rtscts='maybe'"),
        ("serial:/dev/null?parity=E", "unknown option 'parity'"),
        ("serial:/nonexistent/tty", "cannot open"),
        ("pty:/dev/ptmx", "takes no device"),
        ("pty:?link=", "needs a path"),
        ("pty:?link=a&link=b", "given twice"),
    ],
)
def test_bad_urls_raise_and_restate_grammar(url, words):
    with pytest.raises(TransportError) as info:
        open_transport(url)
    assert words in str(info.value)
    if "cannot open" not in words:
        assert "udpout:HOST:PORT" in str(info.value)


def test_slash_slash_form_is_accepted():
    with open_transport("udpin://127.0.0.1:0") as t:
        assert t.endpoint.startswith("udp:127.0.0.1:")


def _free_tcp_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_tcp_client_fails_plainly_when_nobody_listens():
    port = _free_tcp_port()
    with pytest.raises(TransportError, match="cannot connect"):
        open_transport(f"tcp:127.0.0.1:{port}?timeout=0.3")


def test_tcp_client_waits_for_a_server_that_starts_late():
    """A SITL process listens a moment after it starts: opening retries until it does."""
    import threading

    port = _free_tcp_port()
    opened = {}
    timer = threading.Timer(0.4, lambda: opened.update(s=open_transport(f"tcpin:127.0.0.1:{port}")))
    timer.start()
    with open_transport(f"tcp:127.0.0.1:{port}?timeout=5") as client:
        timer.join()
        server = opened["s"]
        server.read(1.0)
        client.write(b"late")
        assert _read_exactly(server, 4) == b"late"
        server.close()


def test_tcp_client_reconnects_on_a_stable_fileno():
    """The server drops the client and comes back: the client's descriptor (registered once in
    the station's selector) stays the same, is quiet meanwhile, and carries the new connection."""
    server = open_transport("tcpin:127.0.0.1:0")
    client = open_transport(server.endpoint)
    server.read(1.0)
    fd = client.fileno()
    server.close()  # listener and connection gone
    assert client.read(1.0) == b""  # the orderly close is read as end of stream
    assert not client.connected and client.stats.notes["peer_closed"] == 1
    with selectors.DefaultSelector() as sel:
        sel.register(fd, selectors.EVENT_READ)
        assert sel.select(0.1) == []  # parked on the idle pipe: no busy loop
    host, port = client.remote
    server2 = open_transport(f"tcpin:{host}:{port}")
    import link.transports.tcp as tcp

    client._next_attempt = 0.0  # skip the once-a-second pacing
    client.write(b"first")  # starts the reconnect; on loopback it may complete at once
    for _ in range(50):
        server2.read(0.05)
        client.write(b"")
        client._before_write()
        if client.connected and server2.connected:
            break
    assert client.connected and client.fileno() == fd and client.stats.notes["reconnects"] >= 1
    client.write(b"again")
    got = _read_exactly(server2, 5)
    assert got in (b"again", b"firstagain") or _read_exactly(server2, 5) == b"again"
    server2.write(b"back")
    assert _read_exactly(client, 4) == b"back"
    assert tcp.RECONNECT_INTERVAL_S > 0
    client.close()
    server2.close()


def test_tcpin_serves_the_next_peer_after_the_first_leaves():
    with open_transport("tcpin:127.0.0.1:0") as server:
        with open_transport(server.endpoint) as a:
            server.read(1.0)
            a.write(b"a")
            assert _read_exactly(server, 1) == b"a"
        assert server.read(1.0) == b""  # a's close
        assert not server.connected
        with open_transport(server.endpoint) as b:
            server.read(1.0)
            server.write(b"to b")
            assert _read_exactly(b, 4) == b"to b"


def test_tcpin_with_a_vouch_serves_only_the_process_it_names():
    """The bench's SITL links (hil/bench/sitl.py): a loopback port any local process may connect
    to serves only the SITL process the bench started; a third process's connection, here a
    child's that connects first, is closed at once and counted, and the named one is served."""
    import os
    import subprocess
    import sys

    from hil.bench.truth_monitor import owned_by

    with open_transport("tcpin:127.0.0.1:0") as server:
        server.vouch = lambda addr: owned_by(os.getpid(), addr, "tcp")
        host, port = server.endpoint.removeprefix("tcp:").rsplit(":", 1)
        intruder = subprocess.Popen(
            [
                sys.executable,
                "-c",
                "import socket, sys; s = socket.create_connection((sys.argv[1], int(sys.argv[2])));"
                " s.sendall(b'forged'); print(s.recv(10), flush=True)",
                host,
                port,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,  # a reset on its recv: the unread bytes make the close an RST
            text=True,
        )
        try:
            for _ in range(100):
                server.read(0.05)
                if server.stats.notes.get("refused"):
                    break
            out, _ = intruder.communicate(timeout=20)
        finally:
            if intruder.poll() is None:
                intruder.kill()
                intruder.communicate()
        assert server.stats.notes.get("refused") == 1 and not server.connected
        assert out.strip() in ("b''", "")  # closed on it (an EOF or a reset), nothing served
        with open_transport(server.endpoint) as mine:  # this process's socket: served
            server.read(1.0)
            mine.write(b"ours")
            assert _read_exactly(server, 4) == b"ours"
