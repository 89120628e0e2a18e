"""Who may reach the cell's OPC UA server, and how: endpoint checks, the server's
certificate, the user store (hashed passwords) and the permission rules.

* An endpoint whose host is not a loopback address is refused at start unless a
  SignAndEncrypt policy is configured and at least one user exists
  (:func:`check_endpoint`).
* With security on, the server's own certificate and key are created on first start in
  ``<user data>/opcua/`` (:func:`ensure_certificate`); only the configured
  SignAndEncrypt endpoint is offered.
* Passwords are stored as scrypt hashes with a random salt (:class:`UserStore`, RFC 7914
  parameters N=2^14, r=8, p=1); a password is never written or logged.
* Anonymous sessions are read-only when security is on (:class:`CellRuleset`): browse,
  read and subscribe, no method calls and no writes.
"""

from __future__ import annotations

import contextvars
import hashlib
import hmac
import ipaddress
import json
import os
import secrets
import socket
import tempfile
from pathlib import Path
from urllib.parse import urlparse

from asyncua import ua
from asyncua.crypto.permission_rules import USER_TYPES, PermissionRuleset, User, UserRole

__all__ = ["ServerConfigError", "parse_endpoint", "is_loopback", "check_endpoint",
           "UserStore", "CellUserManager", "CellRuleset", "CALLER", "ensure_certificate",
           "POLICIES"]

#: settings.opcua.security -> the SignAndEncrypt policy type
POLICIES = {
    "Basic256Sha256": ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt,
    "Aes256Sha256RsaPss": ua.SecurityPolicyType.Aes256Sha256RsaPss_SignAndEncrypt,
    "Aes128Sha256RsaOaep": ua.SecurityPolicyType.Aes128Sha256RsaOaep_SignAndEncrypt,
}
_SCRYPT = {"n": 2 ** 14, "r": 8, "p": 1}
#: The user of the request being processed (set by :class:`CellRuleset` in the
#: connection's task, read by the method handlers of the same task).
CALLER: contextvars.ContextVar[str] = contextvars.ContextVar("gripsight_opcua_caller",
                                                              default="")


class ServerConfigError(ValueError):
    """The server cannot start as configured; the message says why and what to change."""


def parse_endpoint(url: str) -> tuple[str, int]:
    """``opc.tcp://HOST:PORT`` -> (host, port); port 0 means any free port."""
    u = urlparse(url)
    try:
        port = u.port
    except ValueError:
        port = None
    if u.scheme != "opc.tcp" or not u.hostname or port is None:
        raise ServerConfigError(f"endpoint must be opc.tcp://HOST:PORT, got {url!r}")
    return u.hostname, port


def is_loopback(host: str) -> bool:
    """True when every address ``host`` names is a loopback address."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None)
    except OSError:
        return False
    addrs = {i[4][0] for i in infos}
    return bool(addrs) and all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in addrs)


def check_endpoint(url: str, security: str, users: UserStore) -> tuple[str, int]:
    """Refuse (:class:`ServerConfigError`) an endpoint the configuration does not protect."""
    host, port = parse_endpoint(url)
    if security != "none" and security not in POLICIES:
        raise ServerConfigError(f"opcua.security must be 'none' or one of {sorted(POLICIES)}, "
                                f"got {security!r}")
    if not is_loopback(host):
        if security == "none":
            raise ServerConfigError(
                f"refusing to serve on {url}: {host} is not a loopback address and security is "
                "off; a non-loopback endpoint needs opcua.security set to a SignAndEncrypt "
                f"policy ({', '.join(POLICIES)}) and a user (gripsight serve --add-user NAME)")
        if not users.names():
            raise ServerConfigError(
                f"refusing to serve on {url}: {host} is not a loopback address and no user is "
                f"configured in {users.path}; add one with gripsight serve --add-user NAME")
    elif security != "none" and not users.names():
        raise ServerConfigError(f"opcua.security is {security!r} but no user is configured in "
                                f"{users.path}; add one with gripsight serve --add-user NAME")
    return host, port


class UserStore:
    """Users and their scrypt password hashes in a JSON file (written atomically, 0600)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def _load(self) -> dict:
        try:
            doc = json.loads(self.path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as exc:
            raise ServerConfigError(f"user store {self.path} is unreadable: {exc}") from exc
        users = doc.get("users") if isinstance(doc, dict) else None
        if not isinstance(users, dict):
            raise ServerConfigError(f"user store {self.path} has no 'users' object")
        return users

    def names(self) -> list[str]:
        return sorted(self._load())

    def set_password(self, name: str, password: str) -> None:
        if not name or not name.isprintable() or name != name.strip():
            raise ServerConfigError(f"a user name must be printable text without surrounding "
                                    f"spaces, got {name!r}")
        if len(password) < 8:
            raise ServerConfigError("a password must be at least 8 characters")
        users = self._load()
        salt = secrets.token_bytes(16)
        users[name] = {"salt": salt.hex(), **_SCRYPT,
                       "hash": self._hash(password, salt, _SCRYPT).hex()}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=".users-")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump({"users": users}, f, indent=1)
        os.chmod(tmp, 0o600)
        os.replace(tmp, self.path)

    @staticmethod
    def _hash(password: str, salt: bytes, p: dict) -> bytes:
        return hashlib.scrypt(password.encode("utf-8"), salt=salt, n=int(p["n"]), r=int(p["r"]),
                              p=int(p["p"]), maxmem=64 * 1024 * 1024, dklen=32)

    def verify(self, name: str | None, password: str | None) -> bool:
        entry = self._load().get(name or "")
        if entry is None or password is None:
            return False
        try:
            want = bytes.fromhex(entry["hash"])
            got = self._hash(password, bytes.fromhex(entry["salt"]), entry)
        except (KeyError, ValueError, TypeError):
            return False
        return hmac.compare_digest(want, got)


class CellUserManager:
    """asyncua's user manager: a known user with the right password, or anonymous.

    Without security, every session may call the methods (the endpoint is loopback).
    With it, a user must give a name and password from :class:`UserStore`; anonymous
    sessions, if allowed, become read-only (:class:`CellRuleset`). ``None`` refuses the
    session (the client sees BadUserAccessDenied).
    """

    def __init__(self, users: UserStore, *, secured: bool, allow_anonymous: bool,
                 on_refused=None) -> None:
        self.users, self.secured, self.allow_anonymous = users, secured, allow_anonymous
        self._on_refused = on_refused or (lambda name: None)

    def get_user(self, iserver, username=None, password=None, certificate=None):
        if username:
            if self.users.verify(username, password):
                return User(role=UserRole.User, name=username)
            self._on_refused(username)
            return None
        if not self.allow_anonymous:
            self._on_refused("anonymous")
            return None
        return User(role=UserRole.Anonymous if self.secured else UserRole.User,
                    name="anonymous")


_READ_ONLY = {ua.NodeId(t) for t in USER_TYPES} - {ua.NodeId(t) for t in (
    ua.ObjectIds.CallRequest_Encoding_DefaultBinary,
    ua.ObjectIds.WriteRequest_Encoding_DefaultBinary)}
_USER = {ua.NodeId(t) for t in USER_TYPES}


class CellRuleset(PermissionRuleset):
    """Users may do what asyncua's users may (no address-space changes); anonymous
    sessions of a secured server only browse, read and subscribe. Records the caller of
    each request in :data:`CALLER` for the method handlers."""

    def check_validity(self, user, action_type_id, body):
        CALLER.set(getattr(user, "name", None) or "anonymous")
        allowed = _READ_ONLY if user.role == UserRole.Anonymous else _USER
        return action_type_id in allowed


async def ensure_certificate(folder: Path, *, app_uri: str, host: str) -> tuple[Path, Path]:
    """The server's certificate (DER) and private key (PEM, 0600) in ``folder``, made on
    first start (self-signed, one year; remade when expired or for another host)."""
    from asyncua.crypto.cert_gen import setup_self_signed_certificate
    from cryptography.x509.oid import ExtendedKeyUsageOID

    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    key, cert = folder / "server_key.pem", folder / "server_cert.der"
    await setup_self_signed_certificate(key, cert, app_uri, host,
                                        [ExtendedKeyUsageOID.SERVER_AUTH],
                                        {"organizationName": "Gripsight"})
    os.chmod(key, 0o600)
    return cert, key
