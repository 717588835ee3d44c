"""A GPS dropout (``VehicleParams.gps_dropouts``, the fleet's ``[[fault]] gps_dropout``): the
vehicle's fix is held through the window and released after it, the other vehicles' fixes go
on, and a rate-driven GLOBAL_POSITION_INT stream sends nothing while no new fix comes."""

from __future__ import annotations

import numpy as np

from firmware_model.firmware.endpoint import EndpointParams, VehicleEndpoint
from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams
from link import wire


def _batch(dropouts):
    ics = [InitialCondition((0.0, 0.0, -100.0), 0.0), InitialCondition((0.0, 20.0, -100.0), 0.0)]
    return VehicleBatch(ics, VehicleParams(gps_dropouts=dropouts), np.random.default_rng(0))


def test_the_fix_is_held_in_the_window_and_the_others_go_on():
    b = _batch(((1, 1.0, 2.0),))
    seen = []
    while b.time_s < 3.0:
        b.tick()
        seen.append((b.time_s, b.latest_fix(0).time_s, b.latest_fix(1).time_s, b.in_gps_dropout(1)))
    seen = np.array(seen)
    inside = (seen[:, 0] >= 1.0) & (seen[:, 0] < 2.0)
    held = seen[inside, 2]
    assert np.all(held == held[0]) and held[0] < 1.0  # the last fix before the window
    assert np.all(seen[inside, 3] == 1) and not np.any(seen[~inside, 3])
    assert np.ptp(seen[inside, 1]) > 0.7  # vehicle 0's fixes go on (5 Hz)
    after = seen[:, 0] >= 2.25
    assert np.all(seen[after, 2] > 2.0)  # released: fixes again


def test_a_rate_stream_sends_no_position_in_the_dropout():
    b = _batch(((0, 1.0, 2.5),))
    ep = VehicleEndpoint(b, 0, 1, 2, EndpointParams(position_rate_hz=1.0), now_s=0.0)
    codec = wire.WireCodec(0, 0)
    fixes = []
    while b.time_s < 5.0:
        b.tick()
        for m in codec.parse(ep.poll(b.time_s)):
            if m.get_type() == "GLOBAL_POSITION_INT":
                fixes.append((round(b.time_s, 2), m.time_boot_ms / 1000.0))
    sent_at = [t for t, _ in fixes]
    assert not any(1.0 < t < 2.5 for t in sent_at), fixes
    assert any(t >= 2.5 for t in sent_at) and any(t <= 1.0 for t in sent_at)
    assert len({boot for _, boot in fixes}) == len(fixes)  # never the same fix twice
