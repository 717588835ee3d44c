"""The fleet file's one schema (hil/fleet/): the paper scenario parses; a bad file names
the file, the line, the key and the problem; URLs, overrides, the seed and the signing key."""

import copy
import dataclasses
import os
import tomllib

import pytest

from firmware_model.sensors.gps import GpsParams
from firmware_model.vehicle import VehicleParams
from firmware_model.world.wind import WindParams
from gcs.guidance import GuidanceParams
from hil.fleet import FleetError, LinkSettings, apply_overrides, load_fleet, parse_fleet, schema
from link.budget import BudgetConfig
from link.radio.params import PRESETS, RadioParams

KEY_HEX = "00112233445566778899aabbccddeeff" * 2


@pytest.fixture
def paper(repo_root):
    return tomllib.loads((repo_root / "examples" / "paper-ideal.toml").read_text())


@pytest.fixture
def paper_text(repo_root):
    return (repo_root / "examples" / "paper-ideal.toml").read_text()


def write(tmp_path, text, name="fleet.toml"):
    f = tmp_path / name
    f.write_text(text)
    return f


def test_embedded_default_is_the_example(repo_root):
    assert (repo_root / "examples" / "paper-ideal.toml").read_bytes() == (
        repo_root / "hil" / "fleets" / "paper-ideal.toml"
    ).read_bytes()
    cfg = load_fleet()
    assert cfg.name == "paper-ideal"
    assert [ph.pattern.rho_d for ph in cfg.phases] == [5.0, 0.0, 20.0]
    assert [ph.start_s for ph in cfg.phases] == [0.0, 10.0, 20.0]
    assert cfg.duration_s == 30.0 and len(cfg.vehicles) == 3
    p = cfg.phases[0].pattern
    assert (p.mu, tuple(p.T), p.C_r, p.L_r, p.C_h) == (0.0, (1.0, 0.0), 2.0, 2.0, 2.0)
    assert [(v.name, v.sysid) for v in cfg.vehicles] == [("A", 1), ("B", 2), ("C", 3)]
    assert (cfg.loop_rate_hz, cfg.avionics, cfg.wind, cfg.signing_key) == (100.0, "ideal", None, None)


def test_defaults_are_the_cores_own(paper):
    """Keys left out take the core dataclasses' defaults; the schema holds none of its own."""
    data = copy.deepcopy(paper)
    data.pop("guidance")
    data["wind"] = {}
    cfg = parse_fleet(data, "f.toml")
    assert cfg.guidance == GuidanceParams() and cfg.wind == WindParams()
    assert cfg.link.radio == RadioParams() and cfg.link.mode == "direct" and cfg.link.topology == "star"
    budget = BudgetConfig(n_vehicles=len(cfg.vehicles), guidance_rate_hz=cfg.guidance_rate_hz)
    assert cfg.link.budget == budget and cfg.link.position_rate_hz is None
    assert cfg.link.mavlink_version == budget.mavlink_version
    assert cfg.link.vehicle_heartbeat_rate_hz == budget.downlink["HEARTBEAT"]
    data["link"] = {"preset": "sik", "ber": 1e-4}
    radio = parse_fleet(data, "f.toml").link.radio
    assert radio == dataclasses.replace(RadioParams(), **PRESETS["sik"], ber=1e-4)


def test_the_schema_takes_the_vehicle_defaults_and_loop_rate_range_from_the_vehicle_model():
    """hil/fleet/ reads VehicleParams' defaults and loop-rate range from their one home."""
    v = VehicleParams()
    assert (v.loop_rate_hz, v.avionics, v.origin_lla) == (
        schema.DEFAULT_LOOP_RATE_HZ,
        schema.DEFAULT_AVIONICS,
        schema.DEFAULT_ORIGIN_LLA,
    )
    lo, hi = schema.LOOP_RATE_RANGE_HZ
    for rate in (lo, hi):
        VehicleParams(loop_rate_hz=rate)
    for rate in (lo - 0.5, hi + 1.0):
        with pytest.raises(ValueError):
            VehicleParams(loop_rate_hz=rate)


@pytest.mark.parametrize(
    "edit,key,problem",
    [
        (
            lambda d: d["formation"].update(L_e=-1.0),
            "[formation] L_e",
            "must be within 0..10000 m (the circulation length scale); got -1.0",
        ),
        (lambda d: d["formation"].update(L_r=0.0), "[formation] L_r", "L_r"),
        (
            lambda d: d["formation"].update(C_h=-2.0),
            "[formation] C_h",
            "must be within 0..1000 (the attraction gain)",
        ),
        (lambda d: d["formation"].update(T=[1.0, 0.0, 0.0]), "[formation] T", "list of 2 numbers"),
        (lambda d: d["formation"].update(mu=float("nan")), "[formation] mu", "finite"),
        (lambda d: d["formation"].update(rho=5.0), "[formation] rho", "unknown key"),
        (lambda d: d["formation"].pop("mu"), "[formation]", "missing required keys: mu"),
        (lambda d: d["schedule"][1].update(at_s=5.0), "[[schedule]] #2 at_s", "later than"),
        (lambda d: d["schedule"][1].update(at_s=30.0), "[[schedule]] #2 at_s", "before the end"),
        (lambda d: d["schedule"][0].update(L_e=float("inf")), "[[schedule]] #1 L_e", "finite"),
        (lambda d: d["schedule"][0].update(L_r=-1.0), "[[schedule]] #1 L_r", "must be within 0..10000 m"),
        (lambda d: d["fleet"].pop("duration_s"), "[fleet] duration_s", "required"),
        (lambda d: d["fleet"].update(duration_s="long"), "[fleet] duration_s", "must be a number"),
        (lambda d: d["fleet"].update(seed=-1), "[fleet] seed", "must be within 0..4294967295"),
        (lambda d: d["fleet"]["origin"].update(lat_deg=91.0), "[fleet] origin.lat_deg", "<= 90"),
        (lambda d: d["vehicle"][1].update(name="A"), "[[vehicle]] #2 name", "duplicate"),
        (lambda d: d["vehicle"][1].pop("name"), "[[vehicle]] #2 name", "required"),  # no invented names
        (lambda d: d["vehicle"][1].update(name="B 2"), "[[vehicle]] #2 name", "without spaces"),
        (lambda d: d["vehicle"][1].update(sysid=255), "[[vehicle]] #2 sysid", "1..250"),
        (
            lambda d: d["vehicle"][1].update(sysid=251),
            "[[vehicle]] #2 sysid",
            "1..250",
        ),  # the vehicle endpoint's range
        (lambda d: d["vehicle"][2].update(sysid=1), "[[vehicle]] #3 sysid", "duplicate sysid 1"),
        (lambda d: d["vehicle"][1].update(sysid=True), "[[vehicle]] #2 sysid", "integer"),
        (
            lambda d: d["vehicle"][1].update(position_m=[1.0, "x", 0.0]),
            "[[vehicle]] #2 position_m",
            "finite numbers",
        ),
        (lambda d: d["vehicle"][1].update(loop_rate_hz=50.0), "[[vehicle]] #2 loop_rate_hz", "share"),
        (lambda d: d.update(vehicle=[]), "[[vehicle]]", "at least one"),
        (lambda d: d["vehicles"].update(avionics="perfect"), "[vehicles] avionics", "one of"),
        (lambda d: d["vehicles"].update(loop_rate_hz=5000.0), "[vehicles] loop_rate_hz", "5..2000"),
        (lambda d: d["guidance"].update(rate_hz=-1), "[guidance] rate_hz", "must be within 0..1000 Hz"),
        (
            lambda d: d["guidance"].update(rate_hz=2000.0),
            "[guidance] rate_hz",
            "must be within 0..1000 Hz (the guidance rate); got 2000.0",
        ),
        (lambda d: d["guidance"].update(position_source="radar"), "[guidance] position_source", "one of"),
        (
            lambda d: d["guidance"].update(phi_max_deg=85.0),
            "[guidance] phi_max_deg",
            "phi_max_deg must be < 80",
        ),
        (lambda d: d.update(wind={"intensity": "hurricane"}), "[wind] intensity", "WindParams.intensity"),
        (
            lambda d: d.update(wind={"steady_ned_mps": [1.0, 2.0]}),
            "[wind] steady_ned_mps",
            "list of 3 numbers",
        ),
        (lambda d: d.update(wind={"gust": 3.0}), "[wind] gust", "unknown key"),
        (lambda d: d.update(gps={"common_fraction": -0.1}), "[gps] common_fraction", "within 0..1"),
        (lambda d: d.update(gps={"common_fraction": 1.5}), "[gps] common_fraction", "within 0..1"),
        (lambda d: d.update(gps={"common_fraction": "most"}), "[gps] common_fraction", "must be a number"),
        (
            lambda d: d.update(gps={"common_correlation_time_s": 0.0}),
            "[gps] common_correlation_time_s",
            "> 0",
        ),
        (lambda d: d.update(gps={"accuracy_m": -2.6}), "[gps] accuracy_m", "must be within 0..1000 m"),
        (
            lambda d: d.update(gps={"common_seed": 3}),
            "[gps] common_seed",
            "unknown key",
        ),  # it is [fleet] seed
        (lambda d: d.update(gps={"rate_hz": 10.0}), "[gps] rate_hz", "unknown key"),  # a hardware fact
        (
            lambda d: d.update(link={"ber": 0.7}),
            "[link] ber",
            "must be within 0..0.5 (the bit error rate); got 0.7",
        ),
        (lambda d: d.update(link={"airbps": 4800}), "[link] airbps", "unknown key"),
        (lambda d: d.update(link={"preset": "lora"}), "[link] preset", "one of"),
        (
            lambda d: d.update(link={"mode": "carrier-pigeon"}),
            "[link] mode",
            "one of 'direct', 'mavlink' or 'radio'",
        ),
        (lambda d: d.update(link={"topology": "ring"}), "[link] topology", "one of"),
        (lambda d: d.update(link={"reports": "sometimes"}), "[link] reports", "one of"),
        (
            lambda d: d.update(link={"mode": "radio", "reports": "polled"}),
            "[link] reports",
            '"polled" is for autopilots whose report streams cannot be phased',
        ),
        (
            lambda d: d.update(link={"mavlink_version": 3}),
            "[link] mavlink_version",
            "must be within 1..2 (the MAVLink version); got 3",
        ),
        (
            lambda d: d.update(link={"guidance_rate_hz": 2.0}),
            "[link] guidance_rate_hz",
            "no longer accepted: the budget runs at the one guidance rate, [guidance] rate_hz",
        ),
        (
            lambda d: d.update(link={"uplink": {"SET_ATTITUDE_TARGET": 5.0}}),
            "[link] uplink.SET_ATTITUDE_TARGET",
            'must be "guidance"',
        ),
        (
            lambda d: d.update(link={"downlink": {"NOPE": 1.0}}),
            "[link] downlink",
            "unknown MAVLink message 'NOPE'",
        ),
        (lambda d: d.update(signing={"key": KEY_HEX}), "[signing] key", "inline keys are refused"),
        (lambda d: d.update(fleets={}), "[fleets]", "unknown table"),
        (lambda d: d.update(link=3), "[link]", "must be a table"),
        (lambda d: d.update(vehicle={"name": "A"}), "[[vehicle]]", "array of tables"),
        (
            lambda d: d.update(fault=[{"kind": "jam", "at_s": 1.0, "duration_s": 1.0}]),
            "[[fault]] #1 kind",
            "one of",
        ),
        (
            lambda d: d.update(fault=[{"kind": "gps_dropout", "at_s": 1.0, "duration_s": 1.0}]),
            "[[fault]] #1 vehicle",
            "needs the vehicle",
        ),
        (
            lambda d: d.update(
                fault=[{"kind": "gps_dropout", "vehicle": "Z", "at_s": 1.0, "duration_s": 1.0}]
            ),
            "[[fault]] #1 vehicle",
            "no [[vehicle]] named 'Z'",
        ),
        (
            lambda d: d.update(
                fault=[{"kind": "gps_dropout", "vehicle": "A", "at_s": 30.0, "duration_s": 1.0}]
            ),
            "[[fault]] #1 at_s",
            "before the end of the run (30 s)",
        ),
        (
            lambda d: d.update(
                fault=[{"kind": "gps_dropout", "vehicle": "A", "at_s": 1.0, "duration_s": 0.0}]
            ),
            "[[fault]] #1 duration_s",
            "> 0",
        ),
        (
            lambda d: d.update(
                fault=[{"kind": "gps_dropout", "vehicle": "A", "at_s": -1.0, "duration_s": 1.0}]
            ),
            "[[fault]] #1 at_s",
            "must be within 0..86400 s (when the fault starts); got -1.0",
        ),
        (
            lambda d: d.update(
                fault=[
                    {"kind": "gps_dropout", "vehicle": "A", "at_s": 1.0, "duration_s": 5.0},
                    {"kind": "gps_dropout", "vehicle": "A", "at_s": 3.0, "duration_s": 1.0},
                ]
            ),
            "[[fault]] #2 at_s",
            "overlaps the gps_dropout from 1 s to 6 s",
        ),
        (
            lambda d: d.update(fault=[{"kind": "radio_outage", "at_s": 1.0, "duration_s": 1.0}]),
            "[[fault]] #1 kind",
            "needs the radio",
        ),  # paper-ideal has no radio
        (
            lambda d: d.update(
                fault=[
                    {"kind": "gps_dropout", "vehicle": "A", "at_s": 1.0, "duration_s": 1.0, "radius_m": 3.0}
                ]
            ),
            "[[fault]] #1 radius_m",
            "unknown key",
        ),
    ],
)
def test_bad_values_name_the_key(paper, edit, key, problem):
    data = copy.deepcopy(paper)
    edit(data)
    with pytest.raises(FleetError) as info:
        parse_fleet(data, "bad.toml")
    err = info.value
    assert err.key == key and err.source == "bad.toml" and err.line is None  # no text: no line
    assert problem in err.problem
    assert str(err) == f"bad.toml: {key}: {err.problem}"
    assert "\n" not in str(err)


def test_errors_carry_the_line_of_the_key(tmp_path, paper_text):
    lines = paper_text.splitlines()
    cases = [
        ("L_e = 1.0", "L_e = -1.0", "[formation] L_e"),
        ('name = "B"\nsysid = 2', 'name = "B"\nsysid = 300', "[[vehicle]] #2 sysid"),
        ("at_s = 20.0", "at_s = 5.0", "[[schedule]] #2 at_s"),
        ('avionics = "ideal"', 'avionics = "perfect"', "[vehicles] avionics"),
        ("origin = {", "origin = { lat_deg = 95.0 }\n#", "[fleet] origin.lat_deg"),
    ]
    for old, new, key in cases:
        assert old in paper_text
        f = write(tmp_path, paper_text.replace(old, new, 1))
        with pytest.raises(FleetError) as info:
            load_fleet(f)
        err = info.value
        changed = f.read_text().splitlines()
        first_changed = next(i for i, (a, b) in enumerate(zip(lines, changed)) if a != b) + 1
        assert err.key == key and err.line == first_changed, str(err)
        assert str(err).startswith(f"{f}:{err.line}: {key}: ")


def test_a_key_missing_from_its_table_points_at_the_table(tmp_path, paper_text):
    f = write(tmp_path, paper_text.replace('name = "C"\n', ""))
    with pytest.raises(FleetError) as info:
        load_fleet(f)
    header = [n for n, text in enumerate(f.read_text().splitlines(), 1) if text == "[[vehicle]]"][2]
    assert (info.value.key, info.value.line) == ("[[vehicle]] #3 name", header)
    f = write(tmp_path, paper_text + "\n[link]\nmax_utilisation = 2.0\n")
    with pytest.raises(FleetError) as info:
        load_fleet(f)
    assert info.value.line == len(f.read_text().splitlines())  # the table appended last


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(FleetError, match="cannot read") as info:
        load_fleet(tmp_path / "missing.toml")
    assert info.value.line is None and str(info.value).startswith(f"{tmp_path / 'missing.toml'}: ")
    bad = write(tmp_path, "[fleet]\nduration_s = 3\n[formation\n", "bad.toml")
    with pytest.raises(FleetError, match="TOML syntax error") as info:
        load_fleet(bad)
    assert info.value.line == 3 and str(info.value).startswith(f"{bad}:3: TOML syntax error: ")
    empty = write(tmp_path, "", "empty.toml")
    with pytest.raises(FleetError, match=r"\[fleet\]: is required"):
        load_fleet(empty)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe")
    with pytest.raises(FleetError, match="not UTF-8"):
        load_fleet(binary)


def test_gcs_url_and_firmware_url(paper):
    data = copy.deepcopy(paper)
    data["vehicle"][0].update(gcs_url="udpout:10.0.0.7:14550")
    data["vehicle"][1].update(firmware_url="udpin:127.0.0.1:14602")
    cfg = parse_fleet(data, "f.toml")
    a, b, c = cfg.vehicles
    assert (a.gcs_url, a.firmware_url) == ("udpout:10.0.0.7:14550", None)
    assert (b.gcs_url, b.firmware_url) == (None, "udpin:127.0.0.1:14602")
    assert (c.gcs_url, c.firmware_url) == (None, None)
    data["vehicle"][2].update(gcs_url="tcpx:1.2.3.4:5")
    with pytest.raises(FleetError, match=r"\[\[vehicle\]\] #3 gcs_url: unknown transport scheme 'tcpx'"):
        parse_fleet(data, "f.toml")


def test_the_old_connect_key_is_refused_naming_the_new_keys(tmp_path, paper_text):
    f = write(tmp_path, paper_text.replace('name = "B"\n', 'name = "B"\nconnect = "udpin:127.0.0.1:0"\n'))
    with pytest.raises(FleetError) as info:
        load_fleet(f)
    err = info.value
    assert err.key == "[[vehicle]] #2 connect" and "gcs_url" in err.problem and "firmware_url" in err.problem
    assert f.read_text().splitlines()[err.line - 1].startswith("connect = ")


def test_link_settings_defaults_and_rates(paper):
    def link(table, rate=50.0):
        data = copy.deepcopy(paper)
        data["guidance"]["rate_hz"] = rate
        data["link"] = table
        return parse_fleet(data, "f.toml").link

    s = link({})
    assert isinstance(s, LinkSettings) and s.mode == "direct" and s.position_rate_hz is None
    s = link({"mode": "radio", "max_utilisation": 0.7}, rate=1.0)
    assert s.position_rate_hz == 1.0 and s.radio.air_bps == 4800.0 and s.topology == "star"
    assert s.budget == BudgetConfig(n_vehicles=3, guidance_rate_hz=1.0, max_utilisation=0.7)  # built once
    s = link(
        {"mode": "mavlink", "downlink": {"GLOBAL_POSITION_INT": 2.0, "HEARTBEAT": 0.5}, "mavlink_version": 1},
        rate=10.0,
    )
    assert (s.position_rate_hz, s.vehicle_heartbeat_rate_hz, s.mavlink_version) == (2.0, 0.5, 1)
    s = link({"mode": "radio", "downlink": {"GLOBAL_POSITION_INT": "guidance"}}, rate=2.0)
    assert s.position_rate_hz == 2.0
    s = link({"ber": 0.0})  # no mode: direct, the radio keys still checked and kept
    assert s.mode == "direct" and s.radio.ber == 0.0


def test_overrides_apply_before_validation(repo_root):
    cfg = load_fleet(
        overrides={
            "guidance.rate_hz": 2.0,
            "link.ber": 1e-3,
            "formation.C_h": 1.0,
            "vehicle.0.sysid": 5,
            "schedule.1.rho_d": 15.0,
            "fleet.origin.alt_m": 12.0,
        }
    )
    assert cfg.guidance_rate_hz == 2.0 and cfg.link.radio.ber == 1e-3
    assert cfg.phases[0].pattern.C_h == 1.0 and cfg.phases[2].pattern.rho_d == 15.0
    assert cfg.vehicles[0].sysid == 5 and cfg.origin_lla[2] == 12.0
    assert cfg.raw["guidance"]["rate_hz"] == 2.0
    untouched = load_fleet()
    assert untouched.guidance_rate_hz == 50.0 and untouched.link.radio.ber == 0.0
    data = tomllib.loads((repo_root / "examples" / "paper-ideal.toml").read_text())
    assert apply_overrides(data, {"wind.intensity": "moderate"})["wind"] == {"intensity": "moderate"}
    assert "wind" not in data  # a new dict


@pytest.mark.parametrize(
    "path,needle",
    [
        ("guidance.rate", "unknown key 'rate'"),
        ("fleets.name", "unknown table 'fleets'"),
        ("vehicle.7.sysid", "index 0..2"),
        ("vehicle.sysid", "index 0..2"),
        ("fleet.origin.height", "unknown key 'height'"),
        ("link.ber.x", "no sub-key 'x'"),
    ],
)
def test_an_unknown_override_path_is_named(path, needle):
    with pytest.raises(FleetError) as info:
        load_fleet(overrides={path: 1.0})
    assert info.value.key == f"override {path}" and needle in info.value.problem


def test_an_overridden_value_is_checked_and_has_no_line(repo_root):
    with pytest.raises(FleetError) as info:
        load_fleet(repo_root / "examples" / "paper-ideal.toml", overrides={"vehicle.1.sysid": 300})
    assert (
        info.value.key == "[[vehicle]] #2 sysid" and info.value.line is None
    )  # the file's line would mislead


def test_seed_override(repo_root):
    assert load_fleet().seed == 1
    assert load_fleet(seed=7).seed == 7
    assert load_fleet(repo_root / "examples" / "paper.toml", seed=0).seed == 0
    with pytest.raises(FleetError, match=r"\[fleet\] seed: must be within 0\.\.4294967295"):
        load_fleet(seed=-1)


@pytest.fixture
def with_key(tmp_path, paper_text):
    def make(content: str, mode: int, key_file: str = "keys/fleet.key"):
        path = tmp_path / "keys" / "fleet.key"
        path.parent.mkdir(exist_ok=True)
        path.write_text(content)
        os.chmod(path, mode)
        return write(tmp_path, paper_text + f'\n[signing]\nkey_file = "{key_file}"\n')

    return make


def test_signing_key_file_relative_to_the_fleet_file_mode_600(with_key, tmp_path, monkeypatch):
    f = with_key(KEY_HEX + "\n", 0o600)
    monkeypatch.chdir("/")  # relative to the fleet file, not to the working directory
    cfg = load_fleet(f)
    assert cfg.signing_key == bytes.fromhex(KEY_HEX) and len(cfg.signing_key) == 32
    assert KEY_HEX not in repr(cfg.raw)  # the key itself is never in the document
    f = with_key(KEY_HEX, 0o400, key_file=str(tmp_path / "keys" / "fleet.key"))  # absolute path, no newline
    assert load_fleet(f).signing_key == bytes.fromhex(KEY_HEX)


@pytest.mark.parametrize(
    "content,mode,needle",
    [
        (KEY_HEX + "\n", 0o644, "mode 0o644 lets group or others read or write it"),
        (KEY_HEX + "\n", 0o640, "lets group or others read or write it; it must be 0o600 or stricter"),
        (KEY_HEX[:-2] + "zz\n", 0o600, "not all hex digits; expected 64 hex characters"),
        (KEY_HEX[:-2] + "\n", 0o600, "holds 62 characters; expected 64 hex characters"),
        (KEY_HEX + "\n" + KEY_HEX + "\n", 0o600, "more than one line; expected 64 hex characters"),
    ],
)
def test_signing_key_file_refused(with_key, content, mode, needle):
    f = with_key(content, mode)
    with pytest.raises(FleetError) as info:
        load_fleet(f)
    assert info.value.key == "[signing] key_file" and needle in info.value.problem
    assert f.read_text().splitlines()[info.value.line - 1].startswith("key_file = ")


def test_a_missing_signing_key_file_is_refused(tmp_path, paper_text):
    f = write(tmp_path, paper_text + '\n[signing]\nkey_file = "nope.key"\n')
    with pytest.raises(
        FleetError, match=r"\[signing\] key_file: signing key file .*nope.key: does not exist"
    ):
        load_fleet(f)


# -- [gps] ---------------------------------------------------------------------------------------
def test_gps_table_defaults_are_gps_params_and_the_keys_are_its_fields(paper):
    assert parse_fleet(copy.deepcopy(paper), "f.toml").gps == GpsParams()  # no table: the core's
    names = {f.name for f in dataclasses.fields(GpsParams)}
    assert set(schema.GPS_KEYS) <= names and "common_fraction" in schema.GPS_KEYS
    assert schema.KNOWN[("gps",)] == schema.GPS_KEYS


@pytest.mark.parametrize(
    "table",
    [
        {"common_fraction": 0},
        {"common_fraction": 1.0},
        {
            "common_fraction": 0.5,
            "common_correlation_time_s": 600.0,
            "own_correlation_time_s": 20.0,
            "accuracy_m": 3.0,
        },
    ],
)
def test_gps_table_values_reach_gps_params(paper, table):
    data = copy.deepcopy(paper)
    data["gps"] = table
    assert parse_fleet(data, "f.toml").gps == GpsParams(**table)


def test_gps_table_reaches_the_vehicles_with_the_fleet_seed(repo_root):
    """hil.compose: the vehicles' GPS is the [gps] table, its common part seeded by the fleet
    seed (also when --seed overrides it); the published relative error is the own part."""
    from hil.compose import vehicle_facts, vehicle_params

    path = repo_root / "examples" / "paper.toml"
    for seed, overrides in ((None, {"gps.common_fraction": 0.25}), (7, {})):
        cfg = load_fleet(path, seed=seed, overrides=overrides)
        gps = vehicle_params(cfg).gps
        assert gps == dataclasses.replace(cfg.gps, common_seed=cfg.seed)
        assert gps.common_seed == (1 if seed is None else seed)  # paper.toml: [fleet] seed = 1
        facts = vehicle_facts(cfg)[0]
        assert facts.gps_accuracy_m == cfg.gps.accuracy_m
        assert facts.gps_relative_m == pytest.approx(
            cfg.gps.accuracy_m * (1.0 - cfg.gps.common_fraction) ** 0.5
        )


def test_command_profile_per_vehicle_with_a_fleet_default(tmp_path, paper_text, repo_root):
    """[vehicles] command_profile is every vehicle's default, [[vehicle]] command_profile its own;
    both reach the station's StationVehicle and the vehicles' VehicleParams (hil.compose)."""
    from hil.compose import station_config, vehicle_params

    default = load_fleet(repo_root / "examples" / "paper-ideal.toml")
    assert [v.command_profile for v in default.vehicles] == ["paper"] * 3
    text = paper_text.replace('avionics = "ideal"', 'avionics = "ideal"\ncommand_profile = "ardupilot"', 1)
    text = text.replace('name = "B"\n', 'name = "B"\ncommand_profile = "paper"\n', 1)
    fleet = load_fleet(write(tmp_path, text))
    assert [v.command_profile for v in fleet.vehicles] == ["ardupilot", "paper", "ardupilot"]
    assert [v.command_profile for v in station_config(fleet).vehicles] == ["ardupilot", "paper", "ardupilot"]
    assert vehicle_params(fleet).command_profiles == ("ardupilot", "paper", "ardupilot")
    example = load_fleet(repo_root / "examples" / "paper-ideal-ardupilot.toml")
    assert {v.command_profile for v in example.vehicles} == {"ardupilot"}
    # a bad value: one line, the key and its line
    lines = paper_text.splitlines()
    bad = paper_text.replace('name = "C"\n', 'name = "C"\ncommand_profile = "px4"\n', 1)
    f = write(tmp_path, bad)
    with pytest.raises(FleetError) as info:
        load_fleet(f)
    err = info.value
    first_changed = next(i for i, (a, b) in enumerate(zip(lines, bad.splitlines())) if a != b) + 1
    assert err.key == "[[vehicle]] #3 command_profile" and err.line == first_changed
    assert (
        str(err)
        == f"{f}:{first_changed}: [[vehicle]] #3 command_profile: must be one of 'paper', 'ardupilot' or 'ardupilot-course'; got 'px4'"
    )
    # and as a dotted override, for a run without editing the file
    over = load_fleet(
        repo_root / "examples" / "paper-ideal.toml", overrides={"vehicles.command_profile": "ardupilot"}
    )
    assert {v.command_profile for v in over.vehicles} == {"ardupilot"}


def test_faults_of_one_vehicle_may_not_overlap_but_different_vehicles_may(paper):
    data = copy.deepcopy(paper)
    data["fault"] = [
        {"kind": "gps_dropout", "vehicle": "A", "at_s": 1.0, "duration_s": 5.0},
        {"kind": "gps_dropout", "vehicle": "B", "at_s": 3.0, "duration_s": 1.0},
        {"kind": "gps_dropout", "vehicle": "A", "at_s": 6.0, "duration_s": 1.0},
    ]
    config = parse_fleet(data, "ok.toml")
    assert config.fault_windows("gps_dropout", "A") == ((1.0, 6.0), (6.0, 7.0))
    assert config.fault_windows("gps_dropout", "B") == ((3.0, 4.0),)
    assert config.fault_windows("radio_outage") == ()


def _vehicle_keys(tmp_path, paper_text, names=("A", "B", "C"), mode=0o600, extra=""):
    text = paper_text
    for i, name in enumerate(names):
        path = tmp_path / f"{name}.key"
        path.write_text(bytes(range(i, i + 32)).hex() + "\n")
        os.chmod(path, mode)
        text = text.replace(f'name = "{name}"\n', f'name = "{name}"\nsigning_key_file = "{name}.key"\n', 1)
    return write(tmp_path, text + extra)


def test_per_vehicle_keys_are_each_vehicles_and_sign_the_budget(tmp_path, paper_text):
    cfg = load_fleet(_vehicle_keys(tmp_path, paper_text))
    assert cfg.per_vehicle_keys and cfg.signing_key is None
    assert [cfg.vehicle_key(i) for i in range(3)] == [bytes(range(i, i + 32)) for i in range(3)]
    assert cfg.link.budget.signing is True
    assert cfg.link.ground_heartbeat_rate_hz == 1.0  # one per beat, to each vehicle in turn
    assert "signing_key=" not in repr(cfg.vehicles[0])  # never shown


def test_a_vehicle_without_its_own_key_needs_the_fleet_key(tmp_path, paper_text):
    with pytest.raises(FleetError) as info:
        load_fleet(_vehicle_keys(tmp_path, paper_text, names=("A", "B")))
    assert (
        info.value.key == "[[vehicle]] #3 signing_key_file"
        and "every vehicle needs one" in info.value.problem
    )
    (tmp_path / "fleet.key").write_text(KEY_HEX + "\n")
    os.chmod(tmp_path / "fleet.key", 0o600)
    cfg = load_fleet(
        _vehicle_keys(tmp_path, paper_text, names=("A", "B"), extra='\n[signing]\nkey_file = "fleet.key"\n')
    )
    assert cfg.vehicle_key(2) == bytes.fromhex(KEY_HEX) and cfg.per_vehicle_keys


def test_a_readable_vehicle_key_is_refused_naming_the_vehicle(tmp_path, paper_text):
    with pytest.raises(FleetError) as info:
        load_fleet(_vehicle_keys(tmp_path, paper_text, mode=0o644))
    assert info.value.key == "[[vehicle]] #1 signing_key_file" and "chmod 600" in info.value.problem


def _numeric(annotation) -> bool:
    text = str(annotation)
    return "float" in text or "int" in text or "dict" in text


@pytest.mark.parametrize(
    "model",
    [
        schema.FleetTable,
        schema.Origin,
        schema.Formation,
        schema.Schedule,
        schema.Guidance,
        schema.Vehicle,
        schema.Wind,
        schema.Gps,
        schema.Link,
        schema.Fault,
    ],
)
def test_every_numeric_key_states_its_range(model, repo_root):
    """Every number a fleet file holds has a range, in its description and in the guide."""
    guide = (repo_root / "docs" / "guide" / "fleet-file.md").read_text()
    for key, field in model.model_fields.items():
        if not _numeric(field.annotation) or key in ("sysid", "loop_rate_hz", "lat_deg", "lon_deg"):
            continue  # sysid, loop rate, latitude and longitude have their own checks
        text = str(field.annotation) + str(field.description or "")
        assert ".." in text, (model.__name__, key)
        assert f"| `{key}` |" in guide, key


@pytest.mark.parametrize(
    "edit, key, problem",
    [
        (lambda d: d["formation"].update(speed_mps=340.0), "[formation] speed_mps", "0..100 m/s"),
        (lambda d: d["formation"].update(rho_d=1e7), "[formation] rho_d", "0..10000 m"),
        (lambda d: d["fleet"].update(duration_s=1e9), "[fleet] duration_s", "0..86400 s"),
        (lambda d: d["fleet"].update(seed=2**40), "[fleet] seed", "0..4294967295"),
        (lambda d: d["vehicle"][0].update(position_m=[0.0, 1e6, 0.0]), "[[vehicle]] #1 position_m", "each"),
        (lambda d: d.update(wind={"steady_ned_mps": [80.0, 0.0, 0.0]}), "[wind] steady_ned_mps", "-50..50"),
        (lambda d: d.update(link={"uart_baud": 10**9}), "[link] uart_baud", "0..4000000 baud"),
        (
            lambda d: d.update(link={"downlink": {"GLOBAL_POSITION_INT": 1e9}}),
            "[link] downlink",
            "downlink.GLOBAL_POSITION_INT: must be within 0..1000 Hz",
        ),
    ],
)
def test_out_of_range_values_are_refused_naming_the_range(paper, edit, key, problem):
    data = copy.deepcopy(paper)
    edit(data)
    with pytest.raises(FleetError) as info:
        parse_fleet(data, "bad.toml")
    assert info.value.key == key and problem in info.value.problem, str(info.value)


def test_every_example_fleet_is_within_the_ranges(repo_root):
    for path in sorted((repo_root / "examples").glob("*.toml")):
        load_fleet(path)


def test_tcp_urls_are_checked_like_udp(paper):
    """An ArduPilot SITL's TCP port is a valid gcs_url; a bad option or address is a fleet error."""
    data = copy.deepcopy(paper)
    data["vehicle"][0].update(gcs_url="tcp:127.0.0.1:5760?timeout=5")
    assert parse_fleet(data, "f.toml").vehicles[0].gcs_url == "tcp:127.0.0.1:5760?timeout=5"
    data["vehicle"][0].update(gcs_url="tcp:127.0.0.1:5760?retries=2")
    with pytest.raises(FleetError, match=r"gcs_url: unknown option 'retries'"):
        parse_fleet(data, "f.toml")
    data["vehicle"][0].update(gcs_url="tcp:127.0.0.1")
    with pytest.raises(FleetError, match=r"gcs_url: expected HOST:PORT"):
        parse_fleet(data, "f.toml")


@pytest.mark.parametrize(
    ("side", "rate", "words"),
    [
        ("downlink", 1.0, "[link] downlink.HEARTBEAT"),  # 1 s against a 2 s guidance period
        ("ground", 0.3, "[link] ground.HEARTBEAT"),
    ],
)
def test_polled_heartbeats_must_keep_to_whole_guidance_periods(repo_root, tmp_path, side, rate, words):
    """Under reports = "polled" the heartbeats go in the slots (gcs/report_polls.py): a period
    that is not a whole number of guidance periods would drift through every slot."""
    doc = tomllib.loads((repo_root / "examples" / "arduplane-sitl-radio.toml").read_text())
    doc["link"][side]["HEARTBEAT"] = rate
    with pytest.raises(FleetError) as info:
        parse_fleet(doc, source=str(tmp_path / "f.toml"))
    assert words in str(info.value) and "whole number of guidance periods (2 s)" in str(info.value)
    doc["link"][side]["HEARTBEAT"] = 0.25  # every other period: fine
    assert parse_fleet(doc, source=str(tmp_path / "f.toml")).link.reports == "polled"
