"""``scanhead profile`` / ``firmware`` sub-commands against the emulated head."""
import argparse
import shutil

import pytest

from firmware_host import cli
from firmware_host.dfu import build_image
from firmware_host.head import HeadLink
from firmware_host.profiles.signing import split_signed
from scanner.paths import profiles_dir

FAMILY = profiles_dir() / "families" / "endmill-2f-d20.toml"
KEY = profiles_dir() / "keys" / "TEST-KEY-NOT-SECRET.pem"


def run(*argv):
    parser = argparse.ArgumentParser(prog="scanhead")
    cli.add_commands(parser.add_subparsers(dest="command"))
    args = parser.parse_args([str(a) for a in argv])
    return args.func(args)


@pytest.fixture
def families(tmp_path):
    folder = tmp_path / "families"
    folder.mkdir()
    return folder


def test_validate_ok_and_bad(families, capsys):
    assert run("profile", "validate", FAMILY, profiles_dir() / "heads" / "EMU-0001.toml") == 0
    assert "ok (family, signed by" in capsys.readouterr().out
    unsigned = families / "u.toml"
    unsigned.write_bytes(split_signed(FAMILY.read_bytes())[0])
    assert run("profile", "validate", unsigned) == 1
    assert "not signed" in capsys.readouterr().err
    broken = families / "b.toml"
    broken.write_text("[family]\nname = 1\n")
    assert run("profile", "validate", broken) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"{broken}: family.name: must be a string, got 1"]


def test_sign_then_validate(families):
    path = families / "x.toml"
    path.write_bytes(split_signed(FAMILY.read_bytes())[0])
    assert run("profile", "sign", path, "--key", KEY) == 0
    assert run("profile", "validate", path) == 0


def test_sign_refuses_a_broken_profile(families, capsys):
    path = families / "x.toml"
    path.write_text("[family]\nname = 'x'\n")
    assert run("profile", "sign", path, "--key", KEY) == 1
    assert "scan: missing" in capsys.readouterr().err
    assert b"scanhead-signature" not in path.read_bytes()


def test_flash_list_pull_activate(emu, tmp_path, capsys):
    port = emu.start()
    other = tmp_path / "families"
    other.mkdir()
    shutil.copy(profiles_dir() / "families" / "endmill-4f-d12.toml", other / "d12.toml")
    assert run("profile", "flash", FAMILY, "--port", port) == 0
    assert "family slot A" in capsys.readouterr().out
    assert run("profile", "flash", other / "d12.toml", "--port", port) == 0
    assert run("profile", "list", "--port", port) == 0
    out = capsys.readouterr().out
    assert "* family  B  valid" in out and "  family  A  valid" in out and "head    A  empty" in out
    assert run("profile", "activate", "family", "A", "--port", port) == 0
    pulled = tmp_path / "pulled.toml"
    assert run("profile", "pull", "family", "--port", port, "--out", pulled) == 0
    assert pulled.read_bytes() == FAMILY.read_bytes()
    assert run("profile", "activate", "head", "B", "--port", port) == 1
    assert "head refused PROFILE_ACTIVATE: SLOT" in capsys.readouterr().err
    assert not emu.laser_on


def test_no_head_is_one_line(tmp_path, capsys):
    assert run("profile", "list", "--port", tmp_path / "no-such-tty") == 1
    err = capsys.readouterr().err
    assert err.startswith("scanhead: cannot open") and err.count("\n") == 1


def test_firmware_update_over_the_head_usb(emu, monkeypatch, tmp_path, test_key, capsys):
    port = emu.start()
    monkeypatch.setattr(cli, "PyUsbTransport", lambda vendor, products: emu.usb)  # the USB seam
    image = tmp_path / "fw.bin"
    image.write_bytes(build_image(b"\x01" * 5000, "scanhead-r2", (7, 0, 1), test_key))
    assert run("firmware", "update", image, "--port", port) == 0
    assert "firmware 7.0.1 installed on scanhead-r2" in capsys.readouterr().out
    with HeadLink(port) as head:
        assert head.identity.firmware_version == (7, 0, 1)
    image.write_bytes(build_image(b"\x01" * 5000, "scanhead-r9", (7, 0, 2), test_key))
    assert run("firmware", "update", image, "--port", port) == 1
    assert "image is for hardware 'scanhead-r9'" in capsys.readouterr().err
