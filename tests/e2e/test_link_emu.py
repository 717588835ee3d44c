"""link-emu end to end: real processes exchanging MAVLink through it over UDP and over ptys.

The radio model's contract through link-emu: every delivered frame passes its CRC and the losses match
the configured bit-error rate within statistical bounds; real-time delivery never earlier than
the analytic model (its lateness is printed, not asserted); overload is counted (UDP) or held off by RTS/CTS (pty) with bounded
queues; endpoints are printed as ``NAME ENDPOINT`` lines or JSON; SIGINT/SIGTERM exit cleanly
with final stats.
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from link.radio import RadioParams, analytic

pytestmark = pytest.mark.e2e

LINK_EMU = Path(sys.executable).with_name("link-emu")

# A MAVLink peer process: python -c PEER URL SYSID KIND N PERIOD_S START_DELAY_S LISTEN_S;
# it prints "ready" once attached and starts when it reads a line on stdin.
# Opens URL (a link.transports URL), sends N frames of KIND (gpi | sat) every PERIOD_S wall
# seconds after START_DELAY_S, keeps reading until LISTEN_S after its last send, and prints
# one JSON line: frames sent, good frames received by type (time_boot_ms = sequence), bad CRCs.
PEER = """
import json
import sys
import time

from pymavlink.dialects.v20 import common as mavlink2

from link.transports import open_transport


def main() -> None:
    url, sysid, kind, n, period, delay, listen = sys.argv[1:8]
    sysid, n, period, delay, listen = int(sysid), int(n), float(period), float(delay), float(listen)
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    received: dict[str, list[int]] = {}
    bad = 0
    nbytes = 0
    with open_transport(url) as t:
        if url.startswith("udpout:"):
            t.sock.send(b"")  # an empty datagram: link-emu learns our address, the radio sees nothing
        print("ready", flush=True)
        sys.stdin.readline()  # both peers start together, once both are attached
        next_send = time.monotonic() + delay
        sent = 0
        end = next_send + n * period + listen
        while time.monotonic() < end:
            now = time.monotonic()
            if sent < n and now >= next_send:
                next_send = now + period  # never catch up: one frame per radio packet
                if kind == "gpi":
                    msg = mav.global_position_int_encode(sent, 350000000, 1390000000, 1000, 1000, 100, 2, 3, 9000)
                else:
                    msg = mav.set_attitude_target_encode(sent, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)
                t.write(msg.pack(mav))
                sent += 1
                continue
            wait = (next_send - now) if sent < n else 0.05
            data = t.read(max(0.0, min(wait, 0.05)))
            nbytes += len(data)
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    bad += 1
                else:
                    received.setdefault(m.get_type(), []).append(m.time_boot_ms if hasattr(m, "time_boot_ms") else -1)
    print(json.dumps({"sent": sent, "received": received, "bad": bad, "bytes": nbytes}))


main()
"""


def start_emu(*args: str) -> tuple[subprocess.Popen, dict]:
    proc = subprocess.Popen(
        [str(LINK_EMU), "--json", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    line = proc.stdout.readline()
    if not line:
        proc.kill()  # it has exited already, or hangs: either way reaped, pipes closed
        _, err = proc.communicate()
        raise AssertionError(f"link-emu printed no endpoints: {err}")
    return proc, json.loads(line)["endpoints"]


def stop_emu(proc: subprocess.Popen, sig=signal.SIGTERM) -> dict:
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()  # reaped, pipes closed, and the test still fails
        proc.communicate()
        raise
    assert proc.returncode == 0, err
    lines = [json.loads(l) for l in out.splitlines() if l.strip()]
    assert "final" in lines[-1], out
    return lines[-1]["final"]


def attach_url(transport: str, endpoint: str) -> str:
    return (
        f"udpout:{endpoint.removeprefix('udp:')}" if transport == "udp" else f"serial:{endpoint}?baud=19200"
    )


def peer(
    url: str, sysid: int, kind: str, n: int, period: float, delay: float, listen: float
) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    p = subprocess.Popen(
        [sys.executable, "-c", PEER, url, str(sysid), kind, str(n), str(period), str(delay), str(listen)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert p.stdout.readline().strip() == "ready", p.stderr.read()
    return p


def go(*peers: subprocess.Popen) -> None:
    for p in peers:
        p.stdin.write("go\n")
        p.stdin.flush()


def peer_result(p: subprocess.Popen) -> dict:
    out, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.parametrize("transport, sig", [("udp", signal.SIGTERM), ("pty", signal.SIGINT)])
def test_two_processes_exchange_mavlink_with_the_configured_losses(transport, sig):
    """gcs streams SET_ATTITUDE_TARGET, vehicle A streams GLOBAL_POSITION_INT, alternating
    in time so CSMA keeps them apart; the radio's BER drops whole packets, nothing corrupt,
    and the bit-error losses follow the analytic packet error rate."""
    ber, n, speedup, period = 1e-3, 100, 20.0, 0.03
    proc, ep = start_emu(
        "--transport",
        transport,
        "--port-base",
        "0",
        "--vehicles",
        "1",
        "--ber",
        str(ber),
        "--seed",
        "7",
        "--speedup",
        str(speedup),
    )
    try:
        a = peer(attach_url(transport, ep["A"]), 1, "gpi", n, period, 0.3, 0.6)
        g = peer(attach_url(transport, ep["gcs"]), 255, "sat", n, period, 0.3 + period / 2, 0.6 - period / 2)
        go(a, g)
        ra, rg = peer_result(a), peer_result(g)
    finally:
        final = stop_emu(proc, sig)
    assert ra["sent"] == rg["sent"] == n
    assert ra["bad"] == 0 and rg["bad"] == 0  # every delivered frame passes its CRC
    p = RadioParams(ber=ber)
    got_gpi = rg["received"].get("GLOBAL_POSITION_INT", [])
    got_sat = ra["received"].get("SET_ATTITUDE_TARGET", [])
    assert got_gpi == sorted(got_gpi) and got_sat == sorted(got_sat)  # in order, no duplicates
    radios = final["radios"]
    for got, frame_len, rx in ((got_gpi, 40, "gcs"), (got_sat, 51, "A")):
        drops = radios[rx]["drops"]
        # every missing frame is a counted loss (one frame per packet)
        assert n - len(got) == drops["bit_errors"] + drops["collision"] + drops["half_duplex"]
        # timing hiccups of a loaded machine may overlap the two streams now and then
        other = drops["collision"] + drops["half_duplex"]
        assert other <= 0.1 * n
        q = analytic.packet_success_prob(frame_len, ber, p)
        n_eff = n - other
        sigma = math.sqrt(n_eff * q * (1 - q))
        assert abs(len(got) - n_eff * q) <= 4.5 * sigma, (len(got), n_eff * q)


def test_real_time_delivery_is_never_earlier_than_the_model_and_its_error_is_printed():
    """The relay delivers each frame intact, no earlier than the model's latency (causality: a
    loaded machine can only make it later). How much later is a figure, not a test: it is
    printed (``pytest -s -k real_time_delivery``; 0.9-4.8 ms at p95 on a quiet machine), since a
    wall-clock bound fails on a loaded one (the suite asserts nothing on wall-clock time)."""
    proc, ep = start_emu("--transport", "pty", "--vehicles", "1")
    import serial

    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = mav.set_attitude_target_encode(0, 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.5).pack(mav)
    expected = analytic.isolated_frame_latency_s(len(frame), RadioParams())
    errors = []
    try:
        g = serial.Serial(ep["gcs"], 19200, timeout=0)
        a = serial.Serial(ep["A"], 19200, timeout=0)
        for _ in range(20):
            t0 = time.monotonic()
            g.write(frame)
            got = b""
            while len(got) < len(frame) and time.monotonic() - t0 < 2.0:
                select.select([a.fileno()], [], [], 0.5)
                got += a.read(4096)
            errors.append(time.monotonic() - t0 - expected)
            assert got == frame
            time.sleep(0.02)  # the link is idle again: the sender's turnaround ended long ago
        g.close()
        a.close()
    finally:
        final = stop_emu(proc)
    model = final["radios"]["A"]["latency"]["SET_ATTITUDE_TARGET"]
    assert model["count"] == 20 and model["max_s"] == pytest.approx(expected, abs=1e-6)
    relay = final["relay"]  # the relay's own health (link/loop.py statistics): consistent figures
    assert relay["lag_s"]["count"] >= 20 and relay["lag_s"]["max_s"] == relay["max_lag_s"]
    assert 0 <= relay["late_events"] <= relay["lag_s"]["count"] and relay["turns"] >= relay["lag_s"]["count"]
    p95 = float(np.percentile(np.abs(errors), 95))
    print(f"real-time latency error: p50 {np.median(np.abs(errors)) * 1e3:.2f} ms, p95 {p95 * 1e3:.2f} ms")
    assert min(errors) >= -0.001  # never before the model's latency (1 ms: the pty and clock granularity)


def test_overload_udp_is_counted_and_pty_is_held_off_by_rtscts():
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = mav.set_attitude_target_encode(0, 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.5).pack(mav)
    from link.transports import open_transport

    # UDP cannot push back: the host-side queue fills and the excess is counted
    proc, ep = start_emu("--transport", "udp", "--port-base", "0", "--vehicles", "1")
    try:
        with open_transport("udpout:" + ep["gcs"].removeprefix("udp:")) as g:
            for _ in range(300):  # paced, so the kernel's socket buffer does not drop any
                g.write(frame * 4)
                time.sleep(0.002)
            time.sleep(1.5)  # the modem buffer fills (CTS drops) about 0.8 s in
    finally:
        final = stop_emu(proc)
    r = final["radios"]["gcs"]
    p = RadioParams()
    assert r["drops"]["host_overflow"] > 0 and r["cts_deasserts"] > 0
    assert r["queue_bytes"] <= p.host_queue_bytes + p.modem_buffer_bytes
    assert r["bytes_offered"] == 300 * 4 * len(frame)
    # a pty writer is blocked instead: nothing is dropped
    proc, ep = start_emu("--transport", "pty", "--vehicles", "1")
    blocked = 0
    try:
        fd = os.open(ep["gcs"], os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        import tty

        tty.setraw(fd)
        written = 0
        deadline = time.monotonic() + 1.2
        while time.monotonic() < deadline:
            try:
                written += os.write(fd, frame * 4)
            except BlockingIOError:
                blocked += 1
                time.sleep(0.01)
        os.close(fd)
    finally:
        final = stop_emu(proc)
    r = final["radios"]["gcs"]
    assert blocked > 0 and r["cts_deasserts"] > 0
    assert r["drops"]["host_overflow"] == 0 and r["drops"]["overflow"] == 0
    assert r["queue_bytes"] <= p.host_queue_bytes + p.modem_buffer_bytes


def test_text_endpoint_lines_udp_ports_and_pty_symlinks(tmp_path):
    base = 47350
    # the with blocks close the pipes and reap the process on every path, a timeout included
    with subprocess.Popen(
        [str(LINK_EMU), "--port-base", str(base), "--vehicles", "2", "--duration", "0.3"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    ) as proc:
        try:
            out, err = proc.communicate(timeout=10)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 0, err
    lines = out.splitlines()
    assert lines[:3] == [
        f"gcs udp:127.0.0.1:{base}",
        f"A udp:127.0.0.1:{base + 11}",
        f"B udp:127.0.0.1:{base + 12}",
    ]
    assert lines[-1].startswith("final t=")
    with subprocess.Popen(
        [str(LINK_EMU), "--transport", "pty", "--names", "X,Y", "--link-dir", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    ) as proc:
        try:
            rows = [proc.stdout.readline().split() for _ in range(3)]
            assert [r[0] for r in rows] == ["gcs", "X", "Y"]
            for name, dev in rows:
                assert dev.startswith("/dev/pts/") and os.readlink(tmp_path / name) == dev
        finally:
            proc.send_signal(signal.SIGINT)
            try:
                out, _ = proc.communicate(timeout=10)
            finally:
                if proc.poll() is None:
                    proc.kill()
    assert proc.returncode == 0 and "final" in out
    assert not (tmp_path / "X").exists()


def test_fleet_file_names_and_link_table(tmp_path, repo_root):
    fleet = tmp_path / "fleet.toml"
    fleet.write_text(
        (repo_root / "hil" / "fleets" / "paper-ideal.toml").read_text().replace('"C"', '"Charlie"')
        + "\n[link]\nair_bps = 9600\nchannel = 12\n"
    )
    proc, ep = start_emu("--fleet", str(fleet), "--port-base", "0", "--duration", "0.3")
    out, _ = proc.communicate(timeout=10)
    assert list(ep) == ["gcs", "A", "B", "Charlie"]
    assert json.loads(out.splitlines()[-1])["final"]["radios"]["A"]["bytes_offered"] == 0


def test_an_empty_fleet_file_is_an_error_not_vehicles_a_b_c(tmp_path):
    fleet = tmp_path / "empty.toml"
    fleet.write_text("")
    r = subprocess.run(
        [str(LINK_EMU), "--fleet", str(fleet), "--port-base", "0"], capture_output=True, text=True, timeout=10
    )
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip() == f"link-emu: {fleet}: [fleet]: is required"


def test_help_explains_every_option():
    out = subprocess.run([str(LINK_EMU), "run", "--help"], capture_output=True, text=True, check=True).stdout
    for opt in (
        "--transport",
        "--vehicles",
        "--names",
        "--fleet",
        "--port-base",
        "--link-dir",
        "--endpoint",
        "--ideal",
        "--mesh",
        "--seed",
        "--speedup",
        "--preset",
        "--air-bps",
        "--uart-baud",
        "--ber",
        "--fec",
        "--channel",
        "--no-rtscts",
        "--flush-gap-ms",
        "--link-budget",
        "--param",
        "--json",
        "--stats",
        "--duration",
        "simulated",
        "udpout:HOST:PORT",
        "pty:",
    ):
        assert opt in out, opt
    out = subprocess.run(
        [str(LINK_EMU), "budget", "--help"], capture_output=True, text=True, check=True
    ).stdout
    for opt in ("--fleet", "--vehicles", "--rate", "--mavlink", "--signing", "--simulate", "--json"):
        assert opt in out
    out = subprocess.run([str(LINK_EMU), "--help"], capture_output=True, text=True, check=True).stdout
    assert "run" in out and "budget" in out and "udpin:HOST:PORT" in out


@pytest.mark.parametrize(
    "args, words",
    [
        (["--vehicles", "0"], "argument --vehicles: must be an integer within 1..200; got '0'"),
        (["--param", "nope=1"], "unknown radio parameter 'nope'"),
        (["--endpoint", "Z=pty:"], "argument --endpoint: Z=pty:: NAME must be one of gcs, A, B, C"),
        (["--endpoint", "A=tcpx:1.2.3.4:5"], "unknown transport scheme 'tcpx'"),
        (["--channel", "40"], "argument --channel: must be an integer within 0..39"),
        (["--fleet", "/nonexistent.toml"], "link-emu: /nonexistent.toml: cannot read"),
        (
            ["--duration", "nan"],
            "argument --duration: must be a finite number within 0.001..86400; got 'nan'",
        ),
        (
            ["--duration", "inf"],
            "argument --duration: must be a finite number within 0.001..86400; got 'inf'",
        ),
        (["--duration", "-1"], "argument --duration: must be a finite number within 0.001..86400; got '-1'"),
        (["--speedup", "0"], "argument --speedup: must be a finite number within 0.1..32"),
        (["--speedup", "1e9"], "argument --speedup: must be a finite number within 0.1..32; got '1e9'"),
        (["--ber", "nan"], "argument --ber: must be a finite number"),
        (["--air-bps", "inf"], "argument --air-bps: must be a finite number within 50..1000000000"),
        (["--stats", "-1"], "argument --stats: must be a finite number within 0..3600"),
        (["--seed", "x"], "argument --seed: must be an integer within 0..4294967295"),
        (["--seed", "4294967296"], "argument --seed: must be an integer within 0..4294967295"),
        (["--param", "carrier_sense_s=nan"], "RadioParams.carrier_sense_s must be a finite number"),
        (["run", "--port-base", "70000"], "argument --port-base: must be an integer within 0..65535"),
        (["--bogus"], "link-emu: error: unrecognized arguments: --bogus"),
        (["--ideal", "--air-log", "/tmp/x.csv"], "argument --air-log: --ideal has no air to log"),
        (["--air-log", "/nonexistent/dir/air.csv"], "argument --air-log: No such file or directory"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(args, words):
    r = subprocess.run(
        [str(LINK_EMU), "--port-base", "0", *args] if args[0] != "run" else [str(LINK_EMU), *args],
        capture_output=True,
        text=True,
        timeout=10,
    )
    assert r.returncode == 2 and r.stdout == ""  # no endpoint printed
    assert words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_duration_is_simulated_seconds(tmp_path):
    """--duration 3 at --speedup 10: 3 model seconds, in 0.3 s of wall time."""
    r = subprocess.run(
        [str(LINK_EMU), "--port-base", "0", "--json", "--speedup", "10", "--duration", "3"],
        capture_output=True,
        text=True,
        timeout=20,
    )
    assert r.returncode == 0, r.stderr
    final = json.loads(r.stdout.splitlines()[-1])["final"]
    assert 3.0 <= final["time_s"] < 3.0 + 10 * 0.5  # model seconds; a loaded machine may overshoot a turn


def test_periodic_stats_and_ideal_mode():
    proc = subprocess.Popen(
        [str(LINK_EMU), "--ideal", "--port-base", "0", "--json", "--stats", "0.2", "--duration", "0.7"],
        stdout=subprocess.PIPE,
        text=True,
    )
    out, _ = proc.communicate(timeout=10)
    lines = [json.loads(l) for l in out.splitlines()]
    assert "endpoints" in lines[0] and "final" in lines[-1]
    assert sum("stats" in l for l in lines) >= 2 and lines[-1]["final"]["ideal"] is True
