"""Every program rejects what any program rejects: the three read one fleet schema.

A malformed fleet file given to ``gcs``, ``firmware-model --fleet`` or ``link-emu --fleet`` (and
``link-emu budget --fleet``) is refused with exit code 2 and the same one line,
``PROG: FILE:LINE: KEY: PROBLEM``, before anything starts: no endpoint printed, no output
folder made, no transport opened. (a) runs each program's ``main(argv)`` in-process over many
variants; (b) runs the real console scripts on one mutated file.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import link.transports
from hil.cli import firmware_model, gcs, link_emu
from hil.fleet import FleetError, load_fleet

ROOT = Path(__file__).resolve().parents[2]
PAPER = (ROOT / "examples" / "paper-ideal.toml").read_text()
KEY_HEX = "ab" * 32


def _swap(old: str, new: str) -> str:
    assert PAPER.count(old) >= 1, old
    return PAPER.replace(old, new, 1)


# name -> fleet file text; each is refused by the schema
VARIANTS = {
    "bad type": _swap("duration_s = 30.0", 'duration_s = "long"'),
    "nan": _swap("mu = 0.0", "mu = nan"),
    "unknown key": _swap("rho_d = 5.0", "rho_d = 5.0\nrho = 5.0"),
    "unknown table": PAPER + "\n[fleets]\nname = 'x'\n",
    "sysid out of range": _swap("sysid = 2", "sysid = 251"),
    "sysid zero": _swap("sysid = 1", "sysid = 0"),
    "sysid not an integer": _swap("sysid = 2", "sysid = 2.5"),
    "duplicate names": _swap('name = "B"', 'name = "A"'),
    "duplicate sysids": _swap("sysid = 3", "sysid = 1"),
    "missing name": _swap('name = "C"\n', ""),
    "name with a space": _swap('name = "C"', 'name = "C 1"'),
    "no vehicles": PAPER.split("[[vehicle]]")[0],
    "vehicle as a table": PAPER.split("[[vehicle]]")[0] + '[vehicle]\nname = "A"\n',
    "old connect key": _swap('name = "B"\n', 'name = "B"\nconnect = "udpin:127.0.0.1:0"\n'),
    "bad gcs_url": _swap('name = "B"\n', 'name = "B"\ngcs_url = "tcpx:127.0.0.1:5760"\n'),
    "bad firmware_url": _swap('name = "B"\n', 'name = "B"\nfirmware_url = "udpin:127.0.0.1:port"\n'),
    "bad link key": PAPER + "\n[link]\nairbps = 4800\n",
    "bad link value": PAPER + "\n[link]\nber = 0.7\n",
    "bad link mode": PAPER + '\n[link]\nmode = "carrier-pigeon"\n',
    "second rate key": PAPER + "\n[link]\nguidance_rate_hz = 1.0\n",
    "bad budget message": PAPER + "\n[link]\ndownlink = { NOPE = 1.0 }\n",
    "bad wind": PAPER + '\n[wind]\nintensity = "hurricane"\n',
    "bad wind vector": PAPER + "\n[wind]\nsteady_ned_mps = [1.0, 2.0]\n",
    "schedule out of order": _swap("at_s = 20.0", "at_s = 5.0"),
    "schedule past the end": _swap("at_s = 20.0", "at_s = 45.0"),
    "bad pattern": _swap("L_e = 1.0", "L_e = -1.0"),
    "bad guidance": _swap('position_source = "truth"', 'position_source = "truth"\nphi_max_deg = 85.0'),
    "bad avionics": _swap('avionics = "ideal"', 'avionics = "perfect"'),
    "loop rate out of range": _swap("loop_rate_hz = 100.0", "loop_rate_hz = 5000.0"),
    "vehicles differ": _swap('name = "C"\n', 'name = "C"\nloop_rate_hz = 50.0\n'),
    "inline signing key": PAPER + f'\n[signing]\nkey = "{KEY_HEX}"\n',
    "missing signing key file": PAPER + '\n[signing]\nkey_file = "missing.key"\n',
    "TOML syntax": _swap("[guidance]", "[guidance"),
    "empty file": "",
}


@pytest.fixture
def no_transports(monkeypatch):
    """Fail the test if any program opens a transport (a socket or a pty)."""
    opened = []

    def refuse(url):
        opened.append(url)
        raise AssertionError(f"a transport was opened: {url}")

    monkeypatch.setattr(link.transports, "open_transport", refuse)
    monkeypatch.setattr(link_emu, "open_transport", refuse)
    return opened


def _programs(f: Path, out: Path) -> dict[str, tuple]:
    """Each program's main and argv; every run names an output folder or a transport."""
    return {
        "gcs lockstep": ("gcs", gcs.main, ["--fleet", str(f), "--lockstep", "--out", str(out / "lockstep")]),
        "gcs real time": (
            "gcs",
            gcs.main,
            ["fly", "--fleet", str(f), "--listen", "udpin:127.0.0.1:0", "--out", str(out / "realtime")],
        ),
        "firmware-model": (
            "firmware-model",
            firmware_model.main,
            ["--fleet", str(f), "--connect", "udpin:127.0.0.1:0"],
        ),
        "link-emu": ("link-emu", link_emu.main, ["--fleet", str(f), "--port-base", "0"]),
        "link-emu budget": ("link-emu", link_emu.main, ["budget", "--fleet", str(f)]),
    }


def test_there_are_enough_variants():
    assert len(VARIANTS) >= 18


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_every_program_rejects_the_variant_alike(tmp_path, capsys, no_transports, variant):
    f = tmp_path / "fleet.toml"
    f.write_text(VARIANTS[variant])
    with pytest.raises(FleetError) as info:
        load_fleet(f)
    expected = str(info.value)
    assert "\n" not in expected and expected.startswith(f"{f}")
    out = tmp_path / "out"
    for label, (prog, main, argv) in _programs(f, out).items():
        code = main(argv)
        captured = capsys.readouterr()
        assert code == 2, (label, captured.err)
        assert captured.out == "", label  # no endpoint printed
        assert captured.err == f"{prog}: {expected}\n", (label, captured.err)
        assert not out.exists(), label  # no output folder
    assert no_transports == []


def test_a_mutated_file_through_the_console_scripts(tmp_path):
    """One bad value through the three installed programs: the same file, line, key, problem."""
    f = tmp_path / "mutated.toml"
    f.write_text(_swap("sysid = 3", "sysid = 300"))
    line = f.read_text().splitlines().index("sysid = 300") + 1
    bin_dir = Path(sys.executable).parent
    out = tmp_path / "out"
    runs = {
        "gcs": [str(bin_dir / "gcs"), "--fleet", str(f), "--lockstep", "--out", str(out)],
        "firmware-model": [str(bin_dir / "firmware-model"), "--fleet", str(f), "--connect", "pty:"],
        "link-emu": [str(bin_dir / "link-emu"), "--fleet", str(f), "--transport", "pty"],
    }
    messages = {}
    for prog, cmd in runs.items():
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (prog, r.stderr)
        assert r.stdout == "", prog
        (err,) = r.stderr.splitlines()
        assert err.startswith(f"{prog}: "), err
        messages[prog] = err.removeprefix(f"{prog}: ")
    assert not out.exists()
    first = messages["gcs"]
    assert first.startswith(f"{f}:{line}: [[vehicle]] #3 sysid: must be within 1..250"), first
    assert set(messages.values()) == {first}
