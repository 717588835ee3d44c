"""Signing on the command lines: ``--signing-key FILE`` of
``firmware-model`` and ``gcs``, the fleet file's ``[signing] key_file``, a key file that group
or others can read refused with one line and exit 2; and a real ``firmware-model`` process with
a key over UDP that answers only correctly signed commands."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
import tomllib

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from hil.cli import firmware_model as fm_cli
from hil.cli import gcs as gcs_cli
from hil.fleet import FleetError, parse_fleet
from link import wire
from link.signing import LinkSigning, unix_timestamp_source
from link.wire import mavlink
from tests.e2e.procs import read_lines
from tests.fleet_toml import dump_fleet

KEY_HEX = bytes(range(32)).hex()


def key_file(tmp_path, mode: int = 0o600, name: str = "fleet.key"):
    path = tmp_path / name
    path.write_text(KEY_HEX + "\n")
    path.chmod(mode)
    return path


def paper(repo_root, **tables) -> dict:
    data = tomllib.loads((repo_root / "examples" / "paper-ideal.toml").read_text())
    for name, values in tables.items():
        data.setdefault(name, {}).update(values)
    return data


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604])
def test_both_programs_refuse_a_key_file_others_can_read_with_one_line_and_exit_2(tmp_path, capsys, mode):
    path = key_file(tmp_path, mode)
    assert fm_cli.main(["--sysid", "3", "--signing-key", str(path)]) == 2
    assert gcs_cli.main(["--lockstep", "--signing-key", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and all(str(path) in line and f"{mode:#o}" in line for line in err)
    assert err[0].startswith("firmware-model: error: argument --signing-key:")
    assert err[1].startswith("gcs: error: argument --signing-key:")
    assert KEY_HEX[:16] not in "".join(err)
    assert not (tmp_path / "out").exists()  # nothing started, nothing written


def test_bad_key_files_and_mavlink1_are_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "short.key"
    bad.write_text("abcd\n")
    bad.chmod(0o600)
    good = key_file(tmp_path)
    assert fm_cli.main(["--signing-key", str(bad)]) == 2
    assert fm_cli.main(["--signing-key", str(tmp_path / "missing.key")]) == 2
    assert fm_cli.main(["--signing-key", str(good), "--mavlink", "1"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 3
    assert "expected 64 hex characters" in err[0] and "does not exist" in err[1] and "MAVLink 2" in err[2]


def test_a_fleet_key_turns_on_the_budgets_signing_and_needs_mavlink2(repo_root, tmp_path):
    key_file(tmp_path)
    cfg = parse_fleet(paper(repo_root, signing={"key_file": "fleet.key"}), str(tmp_path / "f.toml"))
    assert cfg.signing_key == bytes(range(32)) and cfg.signing_key_file == tmp_path / "fleet.key"
    assert cfg.link.budget.signing is True
    with pytest.raises(FleetError, match=r"\[signing\] key_file: signing needs MAVLink 2"):
        parse_fleet(
            paper(repo_root, signing={"key_file": "fleet.key"}, link={"mavlink_version": 1}),
            str(tmp_path / "f.toml"),
        )
    with pytest.raises(FleetError, match=r"\[link\] signing: false contradicts"):
        parse_fleet(
            paper(repo_root, signing={"key_file": "fleet.key"}, link={"signing": False}),
            str(tmp_path / "f.toml"),
        )


def test_gcs_lockstep_with_a_signing_key_signs_every_frame(repo_root, tmp_path, capsys):
    data = paper(repo_root, link={"mode": "mavlink"})
    data["fleet"]["duration_s"] = 4.0
    data["schedule"] = []
    fleet = tmp_path / "pipe.toml"
    fleet.write_text(dump_fleet(data))
    path = key_file(tmp_path, name="cli.key")
    out = tmp_path / "out"
    assert (
        gcs_cli.main(
            [
                "--fleet",
                str(fleet),
                "--lockstep",
                "--signing-key",
                str(path),
                "--out",
                str(out),
                "--no-figures",
                "--quiet",
            ]
        )
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    ground = summary["link"]["ground"]["counters"]
    assert ground["signing_ok"] > 0 and ground["signing_unsigned"] == ground["signing_bad_signature"] == 0
    for v in summary["link"]["vehicles"].values():
        assert v["signing_ok"] > 0 and v["mode"] == "GUIDED"
    assert not (tmp_path / "cli.key.gcs-timestamp").exists()  # lockstep: the virtual clock, nothing kept


@pytest.mark.e2e
def test_a_firmware_model_process_with_a_key_answers_only_signed_commands(tmp_path):
    """Real process, real UDP: its frames verify under pymavlink; an unsigned, a badly signed and
    a replayed DO_SET_MODE are refused and counted; the signed one is acknowledged."""
    path = key_file(tmp_path)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    port = sock.getsockname()[1]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli.firmware_model",
            "--sysid",
            "7",
            "--connect",
            f"udpout:127.0.0.1:{port}",
            "--signing-key",
            str(path),
            "--duration",
            "60",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        read_lines(proc, 1, 120.0)
        ref = mavlink2.MAVLink(None, 255, 190)
        ref.robust_parsing = True
        ref.signing.secret_key = bytes(range(32))
        ref.signing.allow_unsigned_callback = lambda mav, msgid: False
        station = wire.WireCodec(
            255, 190, signing=LinkSigning(bytes(range(32)), unix_timestamp_source(time.time))
        )
        plain = wire.WireCodec(255, 190)

        def mode_cmd(codec, custom):
            return codec.pack(
                codec.mav.command_long_encode(
                    7,
                    1,
                    mavlink.MAV_CMD_DO_SET_MODE,
                    0,
                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    custom,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )

        def heard(seconds):
            msgs, end = [], time.monotonic() + seconds
            while time.monotonic() < end:
                try:
                    data, addr = sock.recvfrom(65536)
                except TimeoutError:
                    continue
                msgs += ref.parse_buffer(data) or []
            return msgs, addr

        first, addr = heard(1.5)
        assert first and all(m.get_type() != "BAD_DATA" for m in first)
        assert ref.signing.goodsig_count == len(first) and ref.signing.badsig_count == 0
        old = mode_cmd(station, wire.CUSTOM_MODE_RTL)  # captured, never delivered until later
        sock.sendto(mode_cmd(plain, wire.CUSTOM_MODE_GUIDED), addr)
        forged = wire.WireCodec(
            255, 190, signing=LinkSigning(bytes(range(1, 33)), unix_timestamp_source(time.time))
        )
        sock.sendto(mode_cmd(forged, wire.CUSTOM_MODE_GUIDED), addr)
        sock.sendto(mode_cmd(station, wire.CUSTOM_MODE_GUIDED), addr)
        sock.sendto(old, addr)  # older than the command just accepted: a replay
        got, _ = heard(1.5)
        acks = [m for m in got if m.get_type() == "COMMAND_ACK"]
        assert [(a.command, a.result) for a in acks] == [
            (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_ACCEPTED)
        ]
        beats = [m for m in got if m.get_type() == "HEARTBEAT"]
        assert beats and beats[-1].custom_mode == wire.CUSTOM_MODE_GUIDED
    finally:
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=30)
        sock.close()
    assert proc.returncode == 0, err
    line = next(ln for ln in err.splitlines() if ln.startswith("firmware-model: summary "))
    counters = json.loads(line[len("firmware-model: summary ") :])["counters"][0]
    assert (counters["signing_unsigned"], counters["signing_bad_signature"], counters["signing_replay"]) == (
        1,
        1,
        1,
    )


def test_link_emu_budget_of_a_signed_fleet_counts_the_signature_and_says_what_rate_fits(
    repo_root, tmp_path, capsys
):
    """What signing costs the budget: the MU-2 fleet at 1 Hz, signed, is 92 % of the channel;
    the budget prints the largest rate within the 80 % design limit (0.671 Hz)."""
    from hil.cli import link_emu

    key_file(tmp_path)
    fleet = tmp_path / "radio-signed.toml"
    fleet.write_text(
        (repo_root / "examples" / "paper-radio.toml").read_text() + '\n[signing]\nkey_file = "fleet.key"\n'
    )
    assert link_emu.main(["budget", "--fleet", str(fleet), "--json"]) == 0
    signed = json.loads(capsys.readouterr().out)
    assert (
        link_emu.main(["budget", "--fleet", str(repo_root / "examples" / "paper-radio.toml"), "--json"]) == 0
    )
    plain = json.loads(capsys.readouterr().out)
    assert signed["inputs"]["signing"] is True and plain["inputs"]["signing"] is False
    assert signed["utilisation"] == pytest.approx(0.920, abs=5e-4)
    assert plain["utilisation"] == pytest.approx(0.703, abs=5e-4)
    assert signed["max_rate_design_hz"] == pytest.approx(0.671, abs=5e-4)
    assert plain["max_rate_design_hz"] >= 1.0  # unsigned, 1 Hz fits the design limit
    assert link_emu.main(["budget", "--fleet", str(fleet)]) == 0
    text = capsys.readouterr().out
    assert "MAVLink 2 signed" in text and "at the design limit 80%:   0.671 Hz" in text
