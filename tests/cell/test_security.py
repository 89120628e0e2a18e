"""The OPC UA server's security: an unprotected non-loopback endpoint is refused at start;
a secured one (SignAndEncrypt, Basic256Sha256, a user with a hashed password) lets an
anonymous session read but not call, refuses a wrong password and serves the right one."""

from __future__ import annotations

import io
import json
import math
from urllib.parse import urlparse

import pytest
from asyncua import Client, ua
from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

from app.cli import main
from tests.cell.conftest import CLIENT_KW, cell_node, run, start_serve, wait_operational

USER, PASSWORD = "line1", "correct horse 42"


def test_a_non_loopback_endpoint_without_security_is_refused_with_the_reason(capsys):
    assert main(["serve", "--sim", "--endpoint", "opc.tcp://0.0.0.0:4840"]) == 2
    err = capsys.readouterr().err
    assert "0.0.0.0 is not a loopback address and security is off" in err
    assert "Basic256Sha256" in err
    # security without any user is refused too: nobody could call a method
    assert main(["serve", "--sim", "--endpoint", "opc.tcp://0.0.0.0:4840",
                 "--security", "Basic256Sha256"]) == 2
    assert "no user is configured" in capsys.readouterr().err


def test_passwords_are_stored_hashed(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("GRIPSIGHT_DATA_DIR", str(tmp_path))
    monkeypatch.setattr("sys.stdin", io.StringIO(PASSWORD + "\n"))
    assert main(["serve", "--add-user", USER]) == 0
    stored = (tmp_path / "opcua" / "users.json").read_text()
    assert PASSWORD not in stored and json.loads(stored)["users"][USER]["hash"]
    monkeypatch.setattr("sys.stdin", io.StringIO("short\n"))
    assert main(["serve", "--add-user", "other"]) == 2
    assert "at least 8 characters" in capsys.readouterr().err


async def _client(url, certs, *, user=None, password=None) -> Client:
    from asyncua.crypto.cert_gen import setup_self_signed_certificate
    from cryptography.x509.oid import ExtendedKeyUsageOID

    c = Client(url, **CLIENT_KW)
    c.application_uri = "urn:gripsight:test-line-controller"
    key, cert = certs / "client_key.pem", certs / "client_cert.der"
    await setup_self_signed_certificate(key, cert, c.application_uri, "localhost",
                                        [ExtendedKeyUsageOID.CLIENT_AUTH], {})
    await c.set_security(SecurityPolicyBasic256Sha256, str(cert), str(key),
                         mode=ua.MessageSecurityMode.SignAndEncrypt)
    if user:
        c.set_user(user)
        c.set_password(password)
    return c


def test_secured_server_reads_for_anonymous_refuses_wrong_passwords_serves_users(
        tmp_path, pick_assets, monkeypatch):
    monkeypatch.setenv("GRIPSIGHT_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setattr("sys.stdin", io.StringIO(PASSWORD + "\n"))
    assert main(["serve", "--add-user", USER]) == 0
    cell = start_serve(tmp_path, pick_assets, "--endpoint", "opc.tcp://0.0.0.0:0",
                       "--security", "Basic256Sha256")
    try:
        assert cell.ready["security"] == "Basic256Sha256"
        assert (tmp_path / "data" / "opcua" / "server_cert.der").is_file()  # made on start
        url = f"opc.tcp://127.0.0.1:{urlparse(cell.endpoint).port}"

        async def go():
            plain = Client(url, **CLIENT_KW)       # no SignAndEncrypt: no endpoint for it
            with pytest.raises(Exception):  # noqa: B017 (asyncua raises several kinds)
                async with plain:
                    pass
            async with await _client(url, tmp_path) as anon:
                idx, root = await cell_node(anon)
                await wait_operational(root, idx)              # anonymous may read
                flange = cell.sim.truth()["flange"]
                with pytest.raises(ua.uaerrors.BadUserAccessDenied):
                    await root.call_method(f"{idx}:Pick", "yellow_clip", 420.0, 230.0, 0.0)
            with pytest.raises(ua.UaStatusCodeError):
                async with await _client(url, tmp_path, user=USER, password="wrong password"):
                    pass
            async with await _client(url, tmp_path, user=USER, password=PASSWORD) as ok:
                idx, root = await cell_node(ok)
                found, *_ = await root.call_method(f"{idx}:Identify", "yellow_clip")
                assert found
                with pytest.raises(ua.uaerrors.BadInvalidArgument):  # the call gets through
                    await root.call_method(f"{idx}:Pick", "yellow_clip", math.inf, 0.0, 0.0)
            return flange
        flange = run(go())
        assert cell.sim.truth()["flange"] == flange   # nothing moved
        assert "session of 'line1' refused" in cell.log()
    finally:
        cell.terminate()
