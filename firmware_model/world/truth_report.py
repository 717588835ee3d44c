"""The truth side channel: where each emulated vehicle really is, for the bench's safety monitor.

An emulated vehicle knows its true position (``firmware_model/world/truth.py``); a real one does not,
and neither does a ground station, which has only the GPS (GLOBAL_POSITION_INT). The bench
(``hil/bench``) still wants the true minimum separation between emulated vehicles, as the
lockstep run reports it (``true_min_separation_m``), so ``firmware-model --truth URL`` sends it
on a channel of its own: never the radio, whose budget it would spend (4800 bps, two thirds of it
already used by the formation's own traffic at 1 Hz).

One LOCAL_POSITION_NED per vehicle (its sysid, compid 1), ``time_boot_ms`` the vehicle clock,
x/y/z the true NED position from the fleet origin (m), vx/vy/vz the true velocity (m/s); and a
NAMED_VALUE_FLOAT "sp_lat" when a new setpoint was applied: the time from its ``time_boot_ms``
to its use (the setpoint's latency, when the sender's clock is the vehicle's, as on the bench). The
frames are MAVLink 2, so any MAVLink tool can read the channel; the station's reader is
``hil/bench/truth_monitor.py``. Sans-IO: :meth:`TruthReport.frames` returns bytes.
"""

from __future__ import annotations

from link import wire


def truth_compid(network: int) -> int:
    """The component id of a vehicle's truth frames: 1 + its MAVLink network's index (the
    station's networks each have their own sysids; the one side channel tells them apart by this)."""
    return wire.VEHICLE_COMPID + int(network)


class TruthReport:
    """Encodes every vehicle's true state as LOCAL_POSITION_NED frames (from its sysid and
    :func:`truth_compid` of its network: ``networks`` one per vehicle, default all 0)."""

    def __init__(self, sysids: list[int], networks: list[int] | None = None) -> None:
        nets = [0] * len(sysids) if networks is None else list(networks)
        self.codecs = [wire.WireCodec(sid, truth_compid(k), 2) for sid, k in zip(sysids, nets)]
        self._applied = [0] * len(sysids)

    def frames(self, fleet, endpoints=()) -> bytes:
        boot = wire.boot_ms(fleet.time_s)
        pos, vel = fleet.truth.pos_ned_m, fleet.truth.vel_ned_mps
        out = bytearray()
        for i, c in enumerate(self.codecs):
            msg = c.mav.local_position_ned_encode(
                boot,
                float(pos[i, 0]),
                float(pos[i, 1]),
                float(pos[i, 2]),
                float(vel[i, 0]),
                float(vel[i, 1]),
                float(vel[i, 2]),
            )
            out += c.pack(msg)
        for i, ep in enumerate(endpoints):
            applied = ep.counters["setpoints_applied"]
            if applied != self._applied[i] and ep.last_setpoint_latency_s is not None:
                self._applied[i] = applied
                msg = self.codecs[i].mav.named_value_float_encode(
                    boot, b"sp_lat", float(ep.last_setpoint_latency_s)
                )
                out += self.codecs[i].pack(msg)
        return bytes(out)
