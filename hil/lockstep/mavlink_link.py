"""The lockstep run through real MAVLink bytes, over a perfect pipe or the MU-2-429 radio model.

Implements the seam of ``simulation.py`` (``install`` / ``deliver_reports`` /
``deliver_commands`` / ``finish``) so the same loop flies through the wire::

    VehicleBatch --VehicleEndpoint (one per vehicle)--> bytes --pipe | RadioNetwork--> bytes
      --GroundEndpoint--> FormationGuidance --GroundEndpoint--> SET_ATTITUDE_TARGET bytes
      --pipe | RadioNetwork--> VehicleEndpoint --> VehicleBatch setpoints

Events on the virtual clock, in this order at equal times (``scheduler.py`` priorities)::

    10  link deliveries     the pipe (``link.ideal.IdealLink``) or the radio
                            (``link.radio.RadioNetwork``), attached with ``Scheduler.attach``:
                            polled at its own ``next_event_s()``, woken after every write
    11  ground endpoint     heartbeat, mode-switch retries, stale checks (its own times)
    15  vehicle endpoints   polled every loop tick, before the guidance and the tick, with the
                            fleet at that time (so a fix made by the previous tick is sent now)
    20  guidance            reports (GroundEndpoint) -> station -> SET_ATTITUDE_TARGET bytes
    30  vehicle loop tick

Both links are a star with the ground radio as hub: what the ground writes reaches every
vehicle (each keeps what is addressed to it) and the vehicles' bytes reach only the ground.

Clocks. Vehicles and station share the virtual clock, so the ground maps ``time_boot_ms`` with
a known offset of 0 (``GroundParams.clock_offset_s``): report ages are exact.

Signing. With a fleet key (``[signing] key_file``) the ground and every vehicle sign what they
send and drop what is not correctly signed (``link/signing.py``), timestamps on the virtual
clock; ``summary["link"]["ground"]["counters"]`` and ``["vehicles"]`` count the verdicts
(``signing_ok``, ``signing_replay``, ...). The run stays deterministic.

Position reports. Over MAVLink the station has only what GLOBAL_POSITION_INT carries: the
vehicles' GPS fixes (``VehicleBatch.latest_fix``; with ideal avionics, exact fixes at the 5 Hz GPS
rate), whatever ``[guidance] position_source`` says. The vehicles send one per fix unless the
``[link]`` table sets a rate (``LinkSettings.position_rate_hz``: in "radio" mode the budget's
default, the guidance rate). Streams at a rate start at chosen phases, like vehicles that
booted at different times (``stream_phases``, the one set of rules in ``link/stream_phases.py``
that the budget's emulator check uses too):

- "slotted" (default): when the position period is the guidance period, a TDMA-like schedule
  after the ground's guidance burst, laid out from the link budget's channel times
  (``hil.compose.report_schedule``, ``link.stream_phases``): each vehicle's report keys up a
  guard gap after the previous one ends, and the last one is out before the next burst, so no
  vehicle keys up under the ground's burst or another's report. Otherwise (no radio, another
  rate, or traffic that does not fit the period) it falls back to "staggered";
- "staggered", "aligned" and "random": to measure what collisions cost.

In the slotted schedule a vehicle's HEARTBEAT goes with its report, in one radio packet and in
its own slot (``EndpointParams.heartbeat_stagger`` False); otherwise the heartbeats keep the
endpoint's own stagger (i / n s).

Equivalence (``tests/hil/test_lockstep_mavlink_link.py``). With ``radio=False`` and ideal avionics the
run matches the DirectLink run with ``position_source = "gps"`` (the same 5 Hz fixes) to the
quantisation of the MAVLink fields (1e-7 deg, 1 mm, 1 cm/s, 1 ms, float32 quaternion and
thrust): the same checks pass and fail; on the paper scenario the end-of-phase radius errors
differ by at most 0.048 m, the minimum separation by 0.011 m, positions by 0.10 m after 30 s
(under 5 mm in the first second; 1 cm/s of velocity moves the commanded heading by ~1e-3 rad
and the cluster phase amplifies it). Against the DirectLink ``truth`` run (exact reports at
every 50 Hz update) the difference is the GPS rate, not MAVLink: both 5 Hz runs still pass the
ring and cluster checks but not the 0.5 m minimum separation (0.375 m direct, 0.386 m MAVLink,
against 0.638 m from truth) nor zero saturation (0.6 % of ticks).

Onboard guidance (``[guidance] where = "onboard"``). Every vehicle evaluates the field itself
(``firmware_model/firmware/onboard.py``, its law the station's field code through
``hil.compose.onboard_guidance``), so the link is no longer a star: over the radio the fleet's
``[link] topology`` is "mesh" (every radio delivers what it hears, with the radio model's
collisions, hidden terminals and range as they are) and over the pipe every write reaches
every other endpoint. Each vehicle's endpoint takes its neighbours' GLOBAL_POSITION_INT and the
ground's formation changes; the ground sends no setpoints (``GroundEndpoint.commands`` checks
the reports for the separation alarm instead) and ``summary["link"]["onboard"]`` has each
vehicle's onboard counters and the ground's formation delivery.

Radio silence (``[[fault]] radio_silence``, a vehicle): what the vehicle's endpoint writes to its
radio in the window is lost (its transmitter is off); it still hears the others.

Outputs (``finish``): ``summary["link"]`` (keys in :meth:`MavlinkLink.finish`) and the file
``telemetry.tlog``: every frame the ground received and sent, stamped with simulated time from
``gcs.tlog.LOCKSTEP_EPOCH_S``.
"""

from __future__ import annotations

import numpy as np

from firmware_model.firmware.endpoint import VehicleEndpoint
from gcs.ground_endpoint import GroundEndpoint, GroundParams
from gcs.tlog import LOCKSTEP_EPOCH_S, TlogWriter
from hil.compose import (
    endpoint_params,
    link_signing,
    onboard_guidance,
    report_schedule,
    station_config,
    vehicle_signing,
)
from hil.summary import jsonable
from link.ideal import IdealLink
from link.loop import achieved_rate_hz, quantiles_s
from link.radio.network import RadioNetwork
from link.scheduler import PRIORITY_DELIVERY, Scheduler
from link.signing import TICKS_PER_S
from link.stream_phases import STREAM_PHASES

PRIORITY_GROUND = PRIORITY_DELIVERY + 1
PRIORITY_VEHICLE_IO = PRIORITY_DELIVERY + 5
GCS_RADIO = "gcs"
_LINK_SEED_KEY = 0x4C494E4B  # "LINK": the link's own random stream, independent of the fleet's


class MavlinkLink:
    """The lockstep link through MAVLink frames.

    Parameters
    ----------
    config : hil.fleet.FleetConfig
        Its ``[link]`` table gives the MAVLink version, the radio parameters and topology
        and the vehicles' position rate (``hil.fleet.LinkSettings``).
    radio : bool
        False: a perfect pipe (zero latency, lossless). True: the MU-2-429 radio model.
    stream_phases : "slotted" | "staggered" | "aligned" | "random"
        When the vehicles' rate-driven position streams start (see the module docstring).
    ground_changes : dict, optional
        ``gcs.ground_endpoint.GroundParams`` fields to change (e.g. ``radio_backoff=False``, to
        measure what the back-off buys).
    """

    def __init__(
        self, config, radio: bool, stream_phases: str = "slotted", ground_changes: dict | None = None
    ) -> None:
        if stream_phases not in STREAM_PHASES:
            raise ValueError(f"stream_phases must be one of {STREAM_PHASES}; got {stream_phases!r}")
        self.config = config
        self.settings = config.link  # hil.fleet.LinkSettings, checked when the fleet was loaded
        self.radio = bool(radio)
        self.stream_phases = stream_phases
        self.ground_changes = dict(ground_changes or {})
        self.rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(_LINK_SEED_KEY,)))
        self.installed = False

    # -- the seam ------------------------------------------------------------------------------
    def install(self, sched: Scheduler, fleet, station) -> None:
        """Build the endpoints and the link, and put them on the scheduler's clock."""
        cfg, s = self.config, self.settings
        self.sched, self.fleet, self.station = sched, fleet, station
        n = fleet.n
        self.names = [v.name for v in cfg.vehicles]
        self.tlog = TlogWriter(epoch_s=LOCKSTEP_EPOCH_S)
        station_cfg = station_config(cfg)
        self.schedule = report_schedule(cfg, self.radio, self.stream_phases, self.rng)
        # signing (the fleet's key): every endpoint signs on the virtual clock, in 10 us units
        # from the run's start (the 2010 tlog epoch is before signing's 2015 one)
        self.signing = link_signing(cfg, lambda: int(round(sched.now_s * TICKS_PER_S)))
        self.ground = GroundEndpoint.from_config(
            station_cfg,
            GroundParams.for_link(
                station_cfg.link, clock_offset_s=0.0, slotted=self.schedule.slotted, **self.ground_changes
            ),
            now_s=0.0,
            tlog=self.tlog,
            signing=self.signing,
        )
        self.phases_s = list(self.schedule.phases_s)
        eparams = endpoint_params(cfg, self.schedule)
        clock = self.signing.timestamp_source if self.signing is not None else None
        self.onboard = onboard_guidance(cfg)
        self.endpoints = [
            VehicleEndpoint(
                fleet,
                i,
                v.sysid,
                s.mavlink_version,
                eparams,
                now_s=self.phases_s[i],
                signing=None if clock is None else vehicle_signing(cfg, i, clock),
                **({} if self.onboard is None else self.onboard.kwargs()),  # one law per vehicle
            )
            for i, v in enumerate(cfg.vehicles)
        ]
        self.silences = {i: cfg.fault_windows("radio_silence", name) for i, name in enumerate(self.names)}
        self.silenced_bytes = [0] * n
        self.by_name = dict(zip(self.names, self.endpoints))
        radio_names = [GCS_RADIO] + self.names
        if self.radio:
            hub = GCS_RADIO if s.topology == "star" else None
            if self.onboard is not None:
                hub = None  # the fleet file's mesh: each vehicle hears the others
            self.net = RadioNetwork(
                radio_names, s.radio, rng=self.rng, hub=hub, outages=cfg.fault_windows("radio_outage")
            )
            if s.radio.link_budget:
                self.net.set_position(GCS_RADIO, (0.0, 0.0, 0.0))  # the ground station at the origin
        else:
            self.net = IdealLink(radio_names, hub=GCS_RADIO if self.onboard is None else None)
        self._wake_net = sched.attach(self.net, self._on_net_output, priority=PRIORITY_DELIVERY)
        self._wake_ground = sched.attach(self.ground, self._on_ground_output, priority=PRIORITY_GROUND)
        end = round(cfg.duration_s / fleet.dt_s) * fleet.dt_s
        sched.every(fleet.dt_s, self._poll_vehicles, priority=PRIORITY_VEHICLE_IO, until_s=end)
        self._wake_ground()
        # measurements
        self.setpoint_times: list[list[float]] = [[] for _ in range(n)]
        self.report_age_at_use: list[np.ndarray] = []
        self.guidance_times: list[float] = []
        self.installed = True

    def deliver_reports(self, station, fleet, now_s: float) -> None:
        self.ground.feed_station(station)
        # slotted: what the ground held since the last update goes in this update's burst
        self._held = self.ground.take_held()
        if not station.ready:
            self._write(GCS_RADIO, b"".join(self._held[k] for k in sorted(self._held)), now_s)
            self._held = {}

    def deliver_commands(self, fleet, step, now_s: float) -> None:
        self.guidance_times.append(now_s)
        self.report_age_at_use.append(now_s - self.station.report_time)
        frames = self.ground.commands(step, now_s)
        held, self._held = self._held, {}
        self._write(
            GCS_RADIO,
            b"".join(held[k] for k in sorted(held))
            + b"".join(frames.get(v.sysid, b"") for v in self.config.vehicles),
            now_s,
        )
        if self.radio and self.settings.radio.link_budget:
            for name, pos in zip(self.names, fleet.truth.pos_ned_m):
                self.net.set_position(name, tuple(float(x) for x in pos))

    # -- the plumbing ------------------------------------------------------------------------------
    def _write(self, radio_id: str, data: bytes, now_s: float) -> None:
        if data:
            self.net.receive(radio_id, data, now_s)
            self._wake_net()

    def _silent(self, i: int, now_s: float) -> bool:
        return any(a <= now_s < b for a, b in self.silences[i])

    def _poll_vehicles(self, now_s: float) -> None:
        wrote = False
        for i, (name, ep) in enumerate(zip(self.names, self.endpoints)):
            out = ep.poll(now_s)
            if out and self.silences[i] and self._silent(i, now_s):
                self.silenced_bytes[i] += len(out)  # [[fault]] radio_silence: its transmitter off
                continue
            if out:
                self.net.receive(name, out, now_s)
                wrote = True
        if wrote:
            self._wake_net()

    def _on_ground_output(self, now_s: float, out: dict) -> None:
        # one shared medium: the ground radio's bytes reach every vehicle (broadcast first)
        self._write(GCS_RADIO, b"".join(out[k] for k in sorted(out)), now_s)

    def _on_net_output(self, now_s: float, out) -> None:
        for radio_id, data in out:
            if radio_id == GCS_RADIO:
                self.ground.receive(data, now_s)
                self._wake_ground()
                continue
            i = self.names.index(radio_id)
            ep = self.endpoints[i]
            before = ep.counters["setpoints_applied"]
            ep.receive(data, now_s)
            if ep.counters["setpoints_applied"] > before:
                self.setpoint_times[i].append(now_s)

    # -- results -------------------------------------------------------------------------------
    def finish(self) -> tuple[dict, dict[str, bytes]]:
        """Extra summary fields and files of the run.

        ``summary["link"]``:

        - ``mode`` ("mavlink" | "radio"), ``mavlink_version``, ``position_rate_hz`` (null: one
          GLOBAL_POSITION_INT per GPS fix), ``stream_phases_s``;
        - ``guidance_rate_hz`` (the station's), ``guidance_updates``;
        - ``setpoint_rate_hz``: per vehicle, the SET_ATTITUDE_TARGET rate the vehicle actually
          applied (count - 1 over first-to-last), ``setpoints_applied``, ``max_setpoint_gap_s``;
        - ``report_age_at_use_s``: per vehicle and ``all``, the age of the report the station
          used at each guidance update (count, p50, p95, max, mean);
        - ``frames``: ground ``rx`` / ``tx`` frames per message type;
        - ``ground``: the GroundEndpoint's summary (link states, mode switch, counters);
        - ``vehicles``: each VehicleEndpoint's counters (failsafes, refused setpoints, parser);
        - ``radio``: ``RadioNetwork.stats()`` (per radio: bytes offered/sent/delivered,
          air utilisation, drops by cause, latency per message type; channel utilisation and
          collisions) or the pipe's byte counts;
        - ``telemetry_tlog_records``.
        """
        if not self.installed:
            raise RuntimeError("MavlinkLink.finish() before install()")
        now = self.sched.now_s
        self.net.poll(now)
        ages = np.array(self.report_age_at_use) if self.report_age_at_use else np.zeros((0, len(self.names)))
        per_vehicle = {}
        for i, name in enumerate(self.names):
            t = np.array(self.setpoint_times[i])
            rate = achieved_rate_hz(t)
            per_vehicle[name] = {
                "setpoints_applied": int(t.size),
                "setpoint_rate_hz": rate,
                "first_setpoint_s": float(t[0]) if t.size else None,
                "max_setpoint_gap_s": float(np.max(np.diff(t))) if t.size > 1 else None,
                "report_age_at_use_s": quantiles_s(ages[:, i]) if ages.size else {"count": 0},
            }
        s = self.settings
        link = {
            "mode": "radio" if self.radio else "mavlink",
            "mavlink_version": s.mavlink_version,
            "guidance_rate_hz": self.config.guidance_rate_hz,
            "guidance_updates": len(self.guidance_times),
            "achieved_guidance_rate_hz": achieved_rate_hz(self.guidance_times),
            "position_rate_hz": s.position_rate_hz,
            "stream_phases": self.stream_phases if s.position_rate_hz else None,
            "stream_phases_s": self.phases_s,
            "per_vehicle": per_vehicle,
            "report_age_at_use_s": {"all": quantiles_s(ages.ravel()) if ages.size else {"count": 0}},
            "frames": {
                "rx": self.ground.summary(now)["rx_frames_by_type"],
                "tx": dict(sorted(self.ground.tx_types.items())),
            },
            "ground": self.ground.summary(now),
            "vehicles": {
                name: dict(ep.counters, mode=ep.mode.state.name)
                for name, ep in zip(self.names, self.endpoints)
            },
            "radio": jsonable(self.net.stats()),
            "telemetry_tlog_records": self.tlog.records,
        }
        if self.onboard is not None:
            link["onboard"] = {
                "vehicles": {name: ep.onboard.summary() for name, ep in zip(self.names, self.endpoints)},
                "formation": self.ground.commander.summary(),
            }
        if any(self.silences.values()):
            link["silenced_bytes"] = dict(zip(self.names, self.silenced_bytes))
        return {"link": jsonable(link)}, {"telemetry.tlog": self.tlog.getvalue()}
