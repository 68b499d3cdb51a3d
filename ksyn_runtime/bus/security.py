"""Authenticated bus: a certificate per role, TLS with mutual authentication, zenoh access control.

`ksyn security init DIR` writes a CA (`DIR/ca.pem`) and, per role, `DIR/<role>.pem` and
`DIR/<role>.key` (mode 0600) whose common name is the role. With `--security DIR` (or
`security: {dir: DIR}` in the cell) a process presents its role's certificate on every link
(`tls/...` endpoints only), checks the peer's against the CA, and a process that listens (the
router others connect to) turns on zenoh's `access_control` with `default_permission: deny` and the
rules of `ACCESS` below, matched by the certificate's common name.

`ACCESS` is the one table of who may do what on `ksyn/<cell>/...` (README shows it, rendered by
`access_table_markdown`, and a test keeps the two equal). Its actions, as seen by the router:

- `put`: publish on the key (zenoh `put`/`delete` arriving from that role);
- `sub`: subscribe and receive samples;
- `query`: send queries and receive their replies;
- `serve`: declare a queryable, receive its queries, send replies;
- `alive`: declare the liveliness token;
- `watch`: query and subscribe to liveliness tokens.

Every role may also learn what is declared (subscribers, queryables) so that its session routes
its own messages; that reveals no data.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ksyn_runtime.errors import UserInputError

#: Roles with a certificate; the common name of each certificate is the role.
ROLES: tuple[str, ...] = ("runner", "hand", "perception", "synergy", "sensor", "arm", "monitor", "operator")

#: Who may do what, keys relative to `ksyn/<cell>/` (any cell). One place; README renders it.
ACCESS: dict[str, dict[str, tuple[str, ...]]] = {
    "runner": {
        "put": ("hand/command", "hand/stop", "arm/stop", "tree", "log"),
        "query": ("hand/goal", "hand/clear_error", "arm/goal", "perception/detect", "synergy/plan"),
        "sub": ("**",),
        "watch": ("*/alive",),
        "alive": ("runner/alive",),
    },
    "hand": {
        "put": ("hand/state", "hand/goal/accepted", "world/objects", "log"),
        "serve": ("hand/goal", "hand/clear_error"),
        "sub": ("hand/command", "hand/stop"),
        "alive": ("hand/alive",),
        "watch": ("runner/alive",),
    },
    "perception": {
        "put": ("perception/detections", "log"),
        "serve": ("perception/detect",),
        "sub": ("sensor/cloud",),
        "alive": ("perception/alive",),
    },
    "synergy": {
        "put": ("synergy/trajectory", "log"),
        "serve": ("synergy/plan",),
        "alive": ("synergy/alive",),
    },
    "sensor": {
        "put": ("sensor/cloud", "world/objects", "log"),
        "alive": ("sensor/alive",),
    },
    "arm": {
        "put": ("arm/state", "arm/goal/accepted", "world/objects", "log"),
        "serve": ("arm/goal",),
        "sub": ("arm/stop",),
        "alive": ("arm/alive",),
        "watch": ("runner/alive",),
    },
    "monitor": {
        "sub": ("**",),
        "watch": ("*/alive",),
    },
    "operator": {
        "put": ("hand/stop", "arm/stop"),
        "query": ("hand/clear_error",),
        "sub": ("**",),
        "watch": ("*/alive",),
    },
}

#: Action -> (zenoh ACL messages, flow) pairs, flows as seen by the router.
ACTION_MESSAGES: dict[str, tuple[tuple[tuple[str, ...], str], ...]] = {
    "put": ((("put", "delete"), "ingress"),),
    "sub": ((("declare_subscriber",), "ingress"), (("put", "delete"), "egress")),
    "query": ((("query",), "ingress"), (("reply",), "egress")),
    "serve": ((("declare_queryable", "reply"), "ingress"), (("query",), "egress")),
    "alive": ((("liveliness_token",), "ingress"),),
    "watch": ((("liveliness_query", "declare_liveliness_subscriber"), "ingress"),
              (("liveliness_token", "reply"), "egress")),
}
ACTIONS: tuple[str, ...] = tuple(ACTION_MESSAGES)

#: Declarations every authenticated role may receive (routing information, no data).
ROUTING_MESSAGES = ("declare_subscriber", "declare_queryable", "declare_liveliness_subscriber")

#: The default role of a command that opens the bus.
DEFAULT_ROLE = {"run": "runner", "clear-error": "operator"}

CA_FILE = "ca.pem"
CA_KEY_FILE = "ca.key"
#: Validity of generated certificates, days.
DEFAULT_DAYS = 825
MAX_DAYS = 3650


@dataclass(frozen=True)
class Security:
    """Where the certificates are and which role this process plays."""

    dir: str
    role: str

    def cert(self) -> str:
        return str(Path(self.dir) / f"{self.role}.pem")

    def key(self) -> str:
        return str(Path(self.dir) / f"{self.role}.key")

    def ca(self) -> str:
        return str(Path(self.dir) / CA_FILE)

    def check(self) -> Security:
        """Refuse a missing directory, role or file with one clear line."""
        if self.role not in ROLES:
            raise UserInputError(f"security: unknown role {self.role!r}; roles are {', '.join(ROLES)}")
        for path in (self.ca(), self.cert(), self.key()):
            if not Path(path).is_file():
                raise UserInputError(f"security: {path} not found (create the certificates with "
                                     f"'ksyn security init {self.dir}')")
        from cryptography import x509
        from cryptography.hazmat.primitives import serialization

        from ksyn_runtime import safeyaml

        hint = f"make them again with 'ksyn security init {self.dir} --force'"
        loaded: list[Any] = []
        for path, what in ((self.ca(), "certificate"), (self.cert(), "certificate"), (self.key(), "private key")):
            data = safeyaml.read_bytes(path, f"security {what}", 1 << 20)
            try:
                if what == "certificate":
                    loaded.append(x509.load_pem_x509_certificate(data))
                else:
                    loaded.append(serialization.load_pem_private_key(data, password=None))
            except (ValueError, TypeError):      # zenoh would only say "no private key found", exit 1
                raise UserInputError(f"security: not a PEM {what} (or a key with a passphrase); {hint}",
                                     path) from None
        self._check_chain(*loaded, hint)
        return self

    def _check_chain(self, ca: Any, cert: Any, key: Any, hint: str) -> None:
        """What zenoh would refuse without a word: the peer only times out, or its ACL drops everything.

        The certificate must be in its validity window, issued by `ca.pem`, name this role (the
        access table matches the common name) and match the private key.
        """
        import datetime

        from cryptography.hazmat.primitives import serialization
        from cryptography.x509.oid import NameOID

        now = datetime.datetime.now(datetime.UTC)
        if cert.not_valid_after_utc < now:
            raise UserInputError(f"security: this certificate expired on {cert.not_valid_after_utc:%Y-%m-%d %H:%M} "
                                 f"UTC; {hint}", self.cert())
        if cert.not_valid_before_utc > now:
            raise UserInputError(f"security: this certificate is not valid before "
                                 f"{cert.not_valid_before_utc:%Y-%m-%d %H:%M} UTC (is the clock right?)", self.cert())
        try:
            cert.verify_directly_issued_by(ca)
        except Exception:       # ValueError, TypeError or InvalidSignature: another CA either way
            raise UserInputError(f"security: this certificate is not signed by {self.ca()} (another CA's?); "
                                 f"every process of a cell needs certificates of one CA; {hint}", self.cert()) from None
        names = [a.value for a in cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)]
        if names != [self.role]:
            raise UserInputError(f"security: this is the certificate of {', '.join(map(repr, names)) or 'no role'}, "
                                 f"not of {self.role!r}: the access control would refuse what this process "
                                 f"does as {self.role!r}", self.cert())
        spki = serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo
        if key.public_key().public_bytes(*spki) != cert.public_key().public_bytes(*spki):
            raise UserInputError(f"security: this private key does not belong to {self.cert()}; {hint}", self.key())


def resolve(flag_dir: str | None, cell_security: dict[str, Any] | None, role: str) -> Security | None:
    """The security of a process: the `--security DIR` flag, else the cell's `security: {dir}`, else None."""
    directory = flag_dir or (cell_security or {}).get("dir")
    if not directory:
        return None
    return Security(dir=str(Path(directory).expanduser().resolve()), role=role).check()


# -- certificates ---------------------------------------------------------------------------------
def _name(common_name: str):
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "ksyn cell"),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, data)
    finally:
        os.close(fd)
    os.chmod(path, 0o600)


def _key_pem(key: Any) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _subject_alt_names(hosts: tuple[str, ...]) -> Any:
    from cryptography import x509

    names: list[Any] = [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            if not host or len(host) > 253 or not all(c.isalnum() or c in "-." for c in host):
                raise UserInputError(f"security init: --host {host!r} is neither an IP address nor a host name") from None
            names.append(x509.DNSName(host))
    return x509.SubjectAlternativeName(names)


def init_dir(directory: str | Path, roles: tuple[str, ...] = ROLES, days: int = DEFAULT_DAYS,
             force: bool = False, hosts: tuple[str, ...] = ()) -> list[Path]:
    """Create a CA and one certificate per role in `directory`; returns the files written.

    Keys are ECDSA P-256; each role's certificate has common name = role and the subject
    alternative names 127.0.0.1 and localhost (the only hosts ksyn links on unless allowed) plus
    `hosts` (for `--allow-remote` cells), and is valid for client and server authentication. An existing CA is kept (new roles join the same
    cell) unless `force`; existing role files are refused unless `force`.
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID

    bad = [r for r in roles if r not in ROLES]
    if bad:
        raise UserInputError(f"security init: unknown role {bad[0]!r}; roles are {', '.join(ROLES)}")
    if not roles:
        raise UserInputError("security init: --roles names no role")
    if not 1 <= days <= MAX_DAYS:
        raise UserInputError(f"security init: --days must be in [1, {MAX_DAYS}], got {days}")
    out = Path(directory)
    if out.exists() and not out.is_dir():
        raise UserInputError(f"security init: {out} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)
    existing = [r for r in roles if (out / f"{r}.pem").exists() or (out / f"{r}.key").exists()]
    if existing and not force:
        raise UserInputError(f"security init: {out / (existing[0] + '.pem')} exists (use --force to replace)")
    now = datetime.datetime.now(datetime.UTC)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=days)
    written: list[Path] = []
    ca_pem, ca_key_path = out / CA_FILE, out / CA_KEY_FILE
    if ca_pem.exists() and ca_key_path.exists() and not force:
        ca_cert = x509.load_pem_x509_certificate(ca_pem.read_bytes())
        ca_key = serialization.load_pem_private_key(ca_key_path.read_bytes(), password=None)
    else:
        ca_key = ec.generate_private_key(ec.SECP256R1())
        ca_subject = _name("ksyn cell CA")
        ca_cert = (x509.CertificateBuilder().subject_name(ca_subject).issuer_name(ca_subject)
                   .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
                   .not_valid_before(start).not_valid_after(end)
                   .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                   .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                                content_commitment=False, key_encipherment=False,
                                                data_encipherment=False, key_agreement=False,
                                                encipher_only=False, decipher_only=False), critical=True)
                   .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
                   .sign(ca_key, hashes.SHA256()))
        _write_private(ca_key_path, _key_pem(ca_key))
        ca_pem.write_bytes(ca_cert.public_bytes(serialization.Encoding.PEM))
        written += [ca_pem, ca_key_path]
    if len(hosts) > 32:
        raise UserInputError(f"security init: at most 32 --host names, got {len(hosts)}")
    sans = _subject_alt_names(tuple(hosts))
    for role in roles:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder().subject_name(_name(role)).issuer_name(ca_cert.subject)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(start).not_valid_after(min(end, ca_cert.not_valid_after_utc))
                .add_extension(sans, critical=False)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False, crl_sign=False,
                                             content_commitment=False, key_encipherment=False,
                                             data_encipherment=False, key_agreement=False,
                                             encipher_only=False, decipher_only=False), critical=True)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                      ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
                .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        _write_private(out / f"{role}.key", _key_pem(key))
        (out / f"{role}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        written += [out / f"{role}.pem", out / f"{role}.key"]
    return written


# -- zenoh configuration ---------------------------------------------------------------------------
def _abs_keys(patterns: tuple[str, ...]) -> list[str]:
    return [f"ksyn/*/{p}" if p != "**" else "ksyn/**" for p in patterns]


def access_control(access: dict[str, dict[str, tuple[str, ...]]] | None = None) -> dict[str, Any]:
    """The zenoh `access_control` section for `access` (default `ACCESS`): deny unless a rule allows."""
    access = ACCESS if access is None else access
    rules: list[dict[str, Any]] = [{"id": "routing", "messages": list(ROUTING_MESSAGES), "flows": ["egress"],
                                    "permission": "allow", "key_exprs": ["ksyn/**"]}]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for role, actions in access.items():
        ids = ["routing"]
        for action, patterns in actions.items():
            for n, (messages, flow) in enumerate(ACTION_MESSAGES[action]):
                rid = f"{role}-{action}-{n}"
                rules.append({"id": rid, "messages": list(messages), "flows": [flow], "permission": "allow",
                              "key_exprs": _abs_keys(patterns)})
                ids.append(rid)
        subjects.append({"id": f"cn-{role}", "cert_common_names": [role]})
        policies.append({"id": f"policy-{role}", "rules": ids, "subjects": [f"cn-{role}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def tls_settings(sec: Security) -> dict[str, Any]:
    """`transport/link/tls` settings: this role's certificate both ways, the CA, mutual authentication."""
    return {"root_ca_certificate": sec.ca(), "listen_certificate": sec.cert(), "listen_private_key": sec.key(),
            "connect_certificate": sec.cert(), "connect_private_key": sec.key(), "enable_mtls": True,
            "verify_name_on_connect": True}


def access_table_markdown(access: dict[str, dict[str, tuple[str, ...]]] | None = None) -> str:
    """`ACCESS` as a Markdown table (role, then one column per action; keys under `ksyn/<cell>/`)."""
    access = ACCESS if access is None else access
    lines = ["| role | " + " | ".join(ACTIONS) + " |", "|---" * (len(ACTIONS) + 1) + "|"]
    for role, actions in access.items():
        cells = [", ".join(f"`{p}`" for p in actions.get(a, ())) or "-" for a in ACTIONS]
        lines.append(f"| {role} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# -- command-line flags of every command that opens the bus -----------------------------------------
def add_bus_arguments(parser: Any) -> None:
    """`--security DIR` and `--allow-remote`, the same on every command that opens the bus."""
    parser.add_argument("--security", metavar="DIR",
                        help="certificates of 'ksyn security init DIR': every link TLS with mutual "
                             "authentication, access control by role (default: the cell's security.dir)")
    parser.add_argument("--allow-remote", action="store_true",
                        help="allow endpoints other than loopback (needs --security)")


def apply_bus_flags(cell: Any, security: str | None = None, allow_remote: bool = False) -> Any:
    """Put `--security DIR`/`--allow-remote` into a loaded `CellConfig` (they win over the cell file)."""
    if security:
        cell.security = {"dir": str(Path(security).expanduser().resolve())}
    if allow_remote:
        cell.zenoh["allow_remote_hosts"] = True
    return cell


def cell_security(cell: Any, role: str) -> Security | None:
    """The `Security` of a process playing `role` on `cell` (None: plain, loopback-only links)."""
    return resolve(None, getattr(cell, "security", None), role)
