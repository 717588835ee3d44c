"""The fleet file: the paper scenario parses; bad files name the file, key and problem."""

import copy
import tomllib

import pytest

from hil.fleet_file import FleetError, load_fleet, parse_fleet


@pytest.fixture
def paper(repo_root):
    return tomllib.loads((repo_root / "examples" / "paper-ideal.toml").read_text())


def test_embedded_default_is_the_example(repo_root):
    assert (repo_root / "examples" / "paper-ideal.toml").read_bytes() == (repo_root / "hil" / "fleets" / "paper-ideal.toml").read_bytes()
    cfg = load_fleet()
    assert cfg.name == "paper-ideal"
    assert [ph.pattern.rho_d for ph in cfg.phases] == [5.0, 0.0, 20.0]
    assert [ph.start_s for ph in cfg.phases] == [0.0, 10.0, 20.0]
    assert cfg.duration_s == 30.0 and len(cfg.vehicles) == 3
    p = cfg.phases[0].pattern
    assert (p.mu, tuple(p.T), p.C_r, p.L_r, p.C_h) == (0.0, (1.0, 0.0), 2.0, 2.0, 2.0)


@pytest.mark.parametrize(
    "edit,key,problem",
    [
        (lambda d: d["formation"].update(L_e=-1.0), "[formation] L_e", "L_e"),
        (lambda d: d["formation"].update(L_r=0.0), "[formation] L_r", "L_r"),
        (lambda d: d["formation"].update(C_h=-2.0), "[formation] C_h", "C_h"),
        (lambda d: d["formation"].update(T=[1.0, 0.0, 0.0]), "[formation] T", "length 2"),
        (lambda d: d["formation"].update(mu=float("nan")), "[formation] mu", "finite"),
        (lambda d: d["formation"].update(rho=5.0), "[formation] rho", "unknown key"),
        (lambda d: d["schedule"][1].update(at_s=5.0), "[[schedule]] #2 at_s", "later than"),
        (lambda d: d["schedule"][0].update(L_e=float("inf")), "[[schedule]] #1 L_e", "finite"),
        (lambda d: d["fleet"].pop("duration_s"), "[fleet] duration_s", "required"),
        (lambda d: d["vehicle"][1].update(name="A"), "[[vehicle]] #2 name", "duplicate"),
        (lambda d: d["vehicle"][1].update(sysid=255), "[[vehicle]] #2 sysid", "1..250"),
        (lambda d: d["vehicle"][1].update(sysid=251), "[[vehicle]] #2 sysid", "1..250"),  # the vehicle endpoint's range
        (lambda d: d["vehicles"].update(avionics="perfect"), "[vehicles] avionics", "one of"),
        (lambda d: d["guidance"].update(rate_hz=-1), "[guidance] rate_hz", "> 0"),
        (lambda d: d.update(fleets={}), "[fleets]", "unknown table"),
    ],
)
def test_bad_values_name_the_key(paper, edit, key, problem):
    data = copy.deepcopy(paper)
    edit(data)
    with pytest.raises(FleetError) as info:
        parse_fleet(data, "bad.toml")
    assert info.value.key == key
    assert problem in str(info.value)
    assert str(info.value).startswith(f"bad.toml: {key}: ")
    assert "\n" not in str(info.value)


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(FleetError, match="cannot read"):
        load_fleet(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[fleet\nduration_s = 3\n")
    with pytest.raises(FleetError, match="TOML syntax error"):
        load_fleet(bad)
