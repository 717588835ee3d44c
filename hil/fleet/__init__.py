"""The fleet file: one TOML document that says what to fly and how; its one typed schema.

Every program reads a fleet file through :func:`load_fleet` (``gcs``, ``firmware-model --fleet``,
``link-emu --fleet``, ``link-emu budget --fleet``), so every program accepts and refuses the same
files with the same one-line message. Unknown keys are errors everywhere, to catch typos.
Defaults not listed here are the cores' own (the dataclass named beside each table).

Tables and keys::

    [fleet]        name (default: the file's stem), description, duration_s (required, > 0,
                   simulated seconds), seed (integer >= 0, default 0),
                   origin = {lat_deg, lon_deg, alt_m} (WGS-84, default 35, 139, 0)
    [formation]    the pattern at t = 0: every gcs.potential.Pattern keyword (C_h, C_e, L_e, C_r,
                   L_r, mu, rho_d, T, euler_deg, speed_mps are required; course_deg, plane_hold,
                   C_p, repulsion_cutoff_m, cutoff_tol_mps, all_pairs_max_n are optional), plus
                   centre_m = [n, e, d], the formation centre's NED position at t = 0
                   (default [0, 0, -100])
    [[schedule]]   at_s (required; strictly increasing, before duration_s) and any Pattern
                   keyword: the pattern changes to the previous one with these keys at at_s
    [guidance]     rate_hz (0 < rate <= 1000, default 50), position_source ("truth" | "gps",
                   default "truth"), and every gcs.guidance.GuidanceParams field (U_min_mps,
                   U_max_mps, pitch_max_deg, phi_max_deg, k_psi_per_s, trim_pitch_deg, lead_s)
    [vehicles]     defaults for every [[vehicle]]: loop_rate_hz (5..2000 Hz, default 100) and
                   avionics ("ideal" | "fixed-servo" | "emulated", default "ideal": truth + float
                   servo, truth + fixed-point servo, or the SH7145F avionics), and
                   command_profile ("paper" | "ardupilot", default "paper": what the vehicle
                   makes of SET_ATTITUDE_TARGET; link.wire, "Command profiles")
    [[network]]    optional, one per MAVLink network of the station (at most 64): name
                   (required; no spaces; unique) and listen (a udpin: URL, the station's one
                   server socket for the network's vehicles without a gcs_url; default --listen's,
                   or on the bench a socket of its own). Each network is a sysid space of its own:
                   the station keys a vehicle by (network, sysid). None named: one network, as
                   before. Several refuse [link] mode "radio", [guidance] where "onboard",
                   signing and ArduPlane SITL (not done yet for several networks)
    [[vehicle]]    one per vehicle, at least one: name (required; no spaces; unique),
                   network (a [[network]] name, default the first),
                   sysid (1..250, link.wire.SYSID_MIN..SYSID_MAX; unique within its network;
                   default its place in its network + 1),
                   position_m = [n, e, d] (offset from centre_m at t = 0, default [0, 0, 0]),
                   heading_deg (default [formation] course_deg), loop_rate_hz, avionics (all
                   vehicles share them), command_profile (per vehicle: a fleet may mix a real
                   ArduPlane, "ardupilot", with emulated SH7145Fs, "paper"; default [vehicles]
                   command_profile), and two transport URLs (link.transports.URL_GRAMMAR):
                   gcs_url       the URL the ground station opens to reach this vehicle; a vehicle
                                 with one is external (real): a bench does not spawn it
                   firmware_url  the URL an emulated firmware-model opens for this vehicle
                   (the old ``connect`` key, which meant either, is refused); and
                   signing_key_file: the vehicle's own signing key (as [signing] key_file)
    [wind]         optional, every firmware_model.world.wind.WindParams field: steady_ned_mps =
                   [n, e, d], intensity ("none" | "light" | "moderate" | "severe", Dryden),
                   altitude_m, w20_mps, recompute_tol, min_airspeed_mps; no table is still air
                   (the paper)
    [gps]          optional, the EB-85A error model's firmware_model.sensors.gps.GpsParams fields
                   (GPS_KEYS): accuracy_m, accuracy_is_cep, vertical_factor, common_fraction
                   (0..1: the variance fraction of the error every receiver of the fleet shares;
                   0 = fully independent errors), own_correlation_time_s,
                   common_correlation_time_s; defaults are GpsParams'. The common part is seeded
                   by [fleet] seed (hil.compose). The module's rate, latency and NMEA formats
                   are hardware facts, not keys
    [link]         mode ("direct" | "mavlink" | "radio", default "direct": how gcs --lockstep
                   links station and vehicles), preset (a link.radio.params.PRESETS name: "mu2",
                   "sik", "9600"; the radio to start from, default RadioParams()), topology
                   ("star" | "mesh", default "star"), every link.radio.params.RadioParams field
                   (air_bps, uart_baud, ber, fec, channel, ...), and the budget keys of
                   link.budget.BudgetConfig: mavlink_version, signing, mavlink_extensions,
                   max_utilisation, uplink, downlink, ground (tables of MESSAGE = rate_hz or
                   "guidance"; uplink SET_ATTITUDE_TARGET must be "guidance": one per guidance
                   update). The budget's guidance rate is [guidance] rate_hz, the one rate key
                   (the old [link] guidance_rate_hz is refused, saying so)
    [signing]      key_file: a file holding the 32-byte MAVLink 2 signing key as 64 hex digits on
                   one line; a relative path is relative to the fleet file; read by
                   link.signing.load_key_file, as --signing-key FILE: refused if missing,
                   malformed or accessible by group or others (chmod 600). Keys are never inline.
                   One key for the whole fleet (station and every vehicle); it turns signing on
                   everywhere (link/signing.py), needs [link] mavlink_version 2 and sets the
                   budget's signing (+13 B per frame; [link] signing = false is refused).
                   Per-vehicle keys ([[vehicle]] signing_key_file): each vehicle's stream is
                   signed with its own key (a vehicle without one: the fleet key, which is
                   then required), so one lost key commands one vehicle only; the station's
                   HEARTBEAT goes to one vehicle per beat, in turn (gcs/ground_endpoint.py)

    [[fault]]      scripted faults, in fleet time: kind "radio_outage" (every frame on the
                   air lost, both ways, from at_s for duration_s: ``link/outage.py``,
                   in lockstep and in link-emu) or "gps_dropout" (vehicle: a [[vehicle]] name;
                   its GPS gives no new fix from at_s for duration_s: ``firmware_model/vehicle.py``);
                   at_s >= 0 and before duration_s, duration_s > 0; windows of one kind (and
                   vehicle) must not overlap

Derived: ``LinkSettings.budget``, the link budget (``link.budget.BudgetConfig``) of the
fleet's vehicles, radio, [link] keys and guidance rate, built once here and used as it is by
the preflight, the slotted report schedule and ``link-emu budget --fleet``. The vehicles'
GLOBAL_POSITION_INT rate (``LinkSettings.position_rate_hz``) is [link] downlink
GLOBAL_POSITION_INT when given, in "radio" mode the budget's default (the guidance rate), else
None (one per GPS fix); the heartbeat rates are downlink / ground HEARTBEAT.

Errors: :class:`FleetError` (a ValueError) carries ``source`` (the file), ``key``
(``[[vehicle]] #2 sysid``, ``[link] ber``), ``line`` (an int, or None when unknown) and
``problem``; ``str()`` is ``FILE:LINE: KEY: PROBLEM``, the one line every CLI prints before
exiting with code 2. Only the first error is reported. Lines come from tomllib for syntax
errors, and from a scan of the document text for the rest (best effort).

Modules: ``schema`` (pass 1: the shape and type of every key, pydantic), ``build`` (pass 2: the
cores' dataclasses check the values, each refusal naming its field, which is the key; then the
rules across tables), ``config`` (the result), ``errors`` (the one-line error, key names,
lines), ``overrides`` (dotted keys), ``load`` (reading a file).

API: :func:`load_fleet` (a file, or the embedded default ``hil/fleets/paper-ideal.toml``;
``seed`` and dotted ``overrides`` applied before validation), :func:`parse_fleet` (a parsed
document) and :func:`apply_overrides`.
"""

from gcs.config import Phase
from hil.fleet.config import FaultSpec, FleetConfig, LinkSettings, VehicleSpec
from hil.fleet.errors import FleetError
from hil.fleet.load import load_fleet, parse_fleet
from hil.fleet.overrides import apply_overrides
from hil.fleet.schema import DEFAULT_FLEET, DEFAULT_ORIGIN_LLA, check_transport_url

__all__ = [
    "FleetError",
    "FleetConfig",
    "VehicleSpec",
    "FaultSpec",
    "LinkSettings",
    "Phase",
    "load_fleet",
    "parse_fleet",
    "apply_overrides",
    "check_transport_url",
    "DEFAULT_FLEET",
    "DEFAULT_ORIGIN_LLA",
]
