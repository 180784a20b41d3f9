"""The service pages: a session login (scrypt hashes, rate-limited), CSRF on every POST, sessions that expire,
and the profile actions on the station's own (emulated) head."""
from __future__ import annotations

import re

import pytest

from scanner.web.auth import Users, hash_password, verify_password
from tests.web.conftest import PASSWORD, USER, csrf_of, login


def test_passwords_are_stored_as_scrypt_hashes_only(served, tmp_path):
    text = open(served.cfg.raw["web"]["credentials"]).read()
    assert PASSWORD not in text and "scrypt$16384$8$1$" in text
    h = hash_password("pw-123456")
    assert verify_password("pw-123456", h) and not verify_password("pw-123457", h)
    assert hash_password("pw-123456") != h  # salted
    assert not Users(tmp_path / "none.toml").check(USER, PASSWORD)


@pytest.mark.parametrize("path", ["/service", "/service/profiles", "/service/logs", "/service/disk",
                                  "/service/calibration"])
def test_a_visitor_without_a_session_is_sent_to_the_login(client, path):
    r = client.get(path, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == f"/login?next={path}"


def test_login_opens_the_service_pages_and_logout_closes_them(served, client):
    r = login(client)
    assert r.status_code == 200 and str(r.url).endswith("/service")  # followed the 303
    assert "Rotary axis" in r.text and "EMU-0001" in r.text and "CAN bus" in r.text
    assert re.search(r"<th>frames</th><td>\d+</td>", r.text)  # the bus counter sees the axis' traffic
    assert client.get("/service/logs").status_code == 200
    assert "logged in" in client.get("/service/logs").text
    disk = client.get("/service/disk").text
    assert re.search(r"\d+\.\d GB of \d+\.\d GB", disk) and "30.0 days" in disk and "up to 20.0 GB" in disk
    assert client.get("/logout").status_code == 405  # no state change on GET
    assert client.get("/service", follow_redirects=False).status_code == 200
    r = client.post("/logout", data={"csrf": csrf_of(client.get("/service").text)}, follow_redirects=False)
    assert r.status_code == 303
    assert client.get("/service", follow_redirects=False).status_code == 303


def test_a_wrong_password_or_user_is_refused_alike(client):
    a, b = login(client, password="wrong"), login(client, user="nobody")
    assert a.status_code == b.status_code == 401 and "User or password wrong" in a.text
    assert client.get("/service", follow_redirects=False).status_code == 303


def test_a_post_without_the_sessions_csrf_token_is_refused(served, client):
    assert client.post("/login", data={"user": USER, "password": PASSWORD}).status_code == 403
    assert login(client).url.path == "/service"
    r = client.post("/service/profiles/validate", data={"path": "families/demo-4f-d12.toml", "csrf": "forged"})
    assert r.status_code == 403


def test_a_session_expires_after_session_min(served, client):
    login(client)
    assert client.get("/service", follow_redirects=False).status_code == 200
    served.clock_skew_s += served.cfg.raw["web"]["session_min"] * 60 + 1
    assert client.get("/service", follow_redirects=False).status_code == 303


def test_failed_logins_are_rate_limited_per_address(served, client):
    for _ in range(served.cfg.raw["web"]["login_attempts_per_min"]):
        assert login(client, password="guess").status_code == 401
    r = login(client)  # even the right password waits now
    assert r.status_code == 429 and int(r.headers["retry-after"]) > 0
    served.clock_skew_s += 61  # a minute later it may try again
    assert login(client).status_code == 200


def test_validate_and_flash_a_profile_into_the_head(served, client):
    login(client)
    page = client.get("/service/profiles")
    assert "families/demo-4f-d12.toml" in page.text
    csrf = csrf_of(page.text)
    r = client.post("/service/profiles/validate", data={"path": "families/demo-4f-d12.toml", "csrf": csrf})
    assert "valid family profile, signed by" in r.text
    r = client.post("/service/profiles/validate", data={"path": "../../etc/passwd", "csrf": csrf})
    assert "is not one of the station&#39;s profiles" in r.text
    r = client.post("/service/profiles/flash", data={"path": "families/demo-4f-d12.toml", "activate": "on",
                                                     "csrf": csrf})
    assert "flashed into family slot" in r.text and "active" in r.text
    size = len(open(served.cfg.path("families/demo-4f-d12.toml"), "rb").read())
    assert re.search(rf"<td>family</td><td>[AB]</td><td>valid</td>\s*<td>{size}</td>", r.text)
