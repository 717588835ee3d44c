"""The tlog writer and reader: flushed per record, and a partial last record reported and dropped.

Regression: after SIGKILL the tlog ended in a partial record, which
``read_tlog`` rejected ("tlog truncated at byte 473134").
"""

from __future__ import annotations

import os

from pymavlink import mavutil

from gcs.tlog import TlogWriter, read_tlog
from link import wire


def _frames(n: int) -> list[bytes]:
    codec = wire.WireCodec(1, wire.VEHICLE_COMPID)
    out = []
    for k in range(n):
        fix = wire.GlobalPosition(0.2 * k, 35.0 + 1e-6 * k, 139.0, 100.0, 100.0, (12.5, 0.1, 0.0), 0.1)
        out.append(codec.pack(fix.encode(codec.mav)))
        out.append(codec.pack(codec.mav.heartbeat_encode(**wire.heartbeat_fields(True, True, False))))
    return out


def test_every_record_is_on_disk_when_write_returns(tmp_path):
    path = tmp_path / "t.tlog"
    w = TlogWriter.open(path, epoch_s=1.7e9)
    for k, frame in enumerate(_frames(20)):
        w.write(0.1 * k, frame)
        assert os.stat(path).st_size == w.bytes  # flushed: a SIGKILL now loses nothing written
    w.close()


def test_a_partial_last_record_is_reported_and_dropped(tmp_path):
    frames = _frames(10)
    path = tmp_path / "t.tlog"
    w = TlogWriter.open(path, epoch_s=1.7e9)
    for k, frame in enumerate(frames):
        w.write(0.1 * k, frame)
    w.close()
    data = path.read_bytes()
    last = 8 + len(frames[-1])
    whole = read_tlog(data)
    assert len(whole) == len(frames) and whole.partial_tail_bytes == 0
    for cut in range(1, last):  # killed anywhere inside the last record
        records = read_tlog(data[:-cut])
        assert len(records) == len(frames) - 1
        assert records.partial_tail_bytes == last - cut
        assert [f for _, f in records] == frames[:-1]
    # pymavlink's own reader (what mavlogdump.py uses) reads the cut log up to the cut record
    cut_path = tmp_path / "cut.tlog"
    cut_path.write_bytes(data[:-5])
    log = mavutil.mavlink_connection(str(cut_path))
    got = 0
    while log.recv_match() is not None:
        got += 1
    log.close()
    assert got == len(frames) - 1
