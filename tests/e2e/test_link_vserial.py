"""Integrity through virtual serial port pairs (tools/vserial.py), with and without the radio.

Virtual serial ports: with zero bit-error rate a random byte stream through a pty pair arrives
intact and in order, at the configured rate: 1 MB at a fast air rate, 2 kB at 4800 bps by
default and 20 kB at 4800 bps under ``-m soak`` (about 40 s of air time). "At the configured
rate" is checked without a timed assert on this machine's speed: the stream can never arrive
faster than the radio's analytic saturation throughput allows.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import serial

from link.radio import RadioParams, analytic
from link.radio.params import params_from_mapping

pytestmark = pytest.mark.e2e

VSERIAL = Path(__file__).resolve().parents[2] / "tools" / "vserial.py"
FAST = [
    "--air-bps",
    "4000000",
    "--uart-baud",
    "4000000",
    "--param",
    "carrier_sense_s=0.0001",
    "--param",
    "sense_delay_s=0.00005",
    "--param",
    "turnaround_s=0.0001",
    "--param",
    "flush_gap_s=0.0002",
    "--param",
    "backoff_slot_s=0.00001",
]
FAST_PARAMS = {
    "air_bps": 4e6,
    "uart_baud": 4000000,
    "carrier_sense_s": 1e-4,
    "sense_delay_s": 5e-5,
    "turnaround_s": 1e-4,
    "flush_gap_s": 2e-4,
    "backoff_slot_s": 1e-5,
}


def pump(
    n_bytes: int, args: list[str], timeout_s: float, reader_delay_s: float = 0.0
) -> tuple[bool, float, dict]:
    """Write n random bytes into a0, read them from b0; (intact, elapsed_s, final stats)."""
    proc = subprocess.Popen(
        [sys.executable, str(VSERIAL), "--json", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        ep = json.loads(proc.stdout.readline())["endpoints"]
        a = serial.Serial(ep["a0"], 115200, timeout=0, write_timeout=None)
        b = serial.Serial(ep["b0"], 115200, timeout=0.1)
        data = np.random.default_rng(n_bytes).integers(0, 256, n_bytes, dtype=np.uint8).tobytes()

        def writer():  # blocks whenever the radio holds CTS off: backpressure reaches us
            for i in range(0, n_bytes, 4096):
                a.write(data[i : i + 4096])

        t0 = time.monotonic()
        th = threading.Thread(target=writer, daemon=True)
        th.start()
        time.sleep(reader_delay_s)  # a slow reader: the output side backs up meanwhile
        got = bytearray()
        while len(got) < n_bytes and time.monotonic() - t0 < timeout_s:
            got += b.read(65536)
        elapsed = time.monotonic() - t0
        th.join(5)
        a.close()
        b.close()
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=10)
    final = json.loads(out.strip().splitlines()[-1])["final"]
    print(f"{n_bytes} B in {elapsed:.2f} s = {n_bytes / elapsed:.0f} B/s")
    return bytes(got) == data, elapsed, final


def check_radio_run(n_bytes: int, args: list[str], params: RadioParams, timeout_s: float) -> None:
    intact, elapsed, final = pump(n_bytes, ["--radio", *args], timeout_s)
    assert intact
    radios = final["pair0"]["radios"]
    assert radios["a0"]["bytes_sent"] == n_bytes and radios["b0"]["bytes_delivered"] == n_bytes
    assert all(v == 0 for r in radios.values() for v in r["drops"].values())
    # never faster than the radio: all but the first packet need a full cycle each
    floor = (n_bytes - params.packet_max_bytes) / analytic.saturation_throughput_Bps(params)
    assert elapsed >= floor


def test_one_megabyte_at_a_fast_air_rate():
    check_radio_run(1_000_000, FAST, params_from_mapping(FAST_PARAMS), timeout_s=60)


def test_a_few_kilobytes_at_4800_bps():
    check_radio_run(2_000, [], RadioParams(), timeout_s=30)


@pytest.mark.soak
def test_twenty_kilobytes_at_4800_bps():
    check_radio_run(20_000, [], RadioParams(), timeout_s=120)


@pytest.mark.parametrize("reader_delay_s", [0.0, 1.0])
def test_plain_pair_without_radio_is_lossless(reader_delay_s):
    """Regression: a reader slower than the writer once lost bytes at the output buffer."""
    intact, _, final = pump(300_000, [], timeout_s=30, reader_delay_s=reader_delay_s)
    assert intact and final["pair0"]["ideal"] is True


def test_vserial_prints_pairs_and_symlinks(tmp_path):
    r = subprocess.run(
        [sys.executable, str(VSERIAL), "--pairs", "2", "--link-dir", str(tmp_path), "--duration", "0.2"],
        capture_output=True,
        text=True,
        timeout=10,
    )
    assert r.returncode == 0, r.stderr
    names = [line.split()[0] for line in r.stdout.splitlines()[:4]]
    assert names == ["a0", "b0", "a1", "b1"]
    bad = subprocess.run(
        [sys.executable, str(VSERIAL), "--pairs", "0"], capture_output=True, text=True, timeout=10
    )
    assert bad.returncode == 2 and "--pairs 0" in bad.stderr
