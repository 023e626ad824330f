"""A small certificate authority for Zenoh TLS and mutual TLS: one CA, one certificate per identity.

``python -m deploy.certs --out DIR --names robot-go2,runner-go2,operator [--san 192.168.1.20] [--days N]``
writes ``DIR/ca.pem`` and ``DIR/ca.key``, and per name ``DIR/<name>.pem`` + ``DIR/<name>.key`` (keys mode
0600, ECDSA P-256). Each certificate's subject common name is the identity that the access-control rules
in ``deploy/zenoh/*.json5`` match (``cert_common_names``); its subject alternative names are localhost,
127.0.0.1 and any ``--san`` given, so a peer can connect by those names with name verification on. Existing
files are never overwritten (one line, exit 2) unless ``--force``, and every name is checked before the first
file is written; an existing CA is reused to issue more.

Calling loop (tests and a first setup)::

    ca = CertAuthority.create(out_dir)                   # or CertAuthority.load(out_dir)
    for name in ("robot-go2", "runner-go2", "operator"):
        ca.issue(name)                                   # out_dir/<name>.pem, out_dir/<name>.key
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from common.files import atomic_write
from deploy.cli import CliError, Parser, positive, run

CA_CERT, CA_KEY = "ca.pem", "ca.key"
_NAME = re.compile(r"^[a-z0-9][a-z0-9.-]{0,62}$")


def _subject(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _san(extra: Sequence[str]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
    for item in extra:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(item)))
        except ValueError:
            names.append(x509.DNSName(item))
    return x509.SubjectAlternativeName(names)


@dataclass
class CertAuthority:
    """A CA key and certificate kept in ``root`` (``ca.pem``, ``ca.key``), issuing identity certificates there."""

    root: Path
    key: ec.EllipticCurvePrivateKey
    cert: x509.Certificate
    days: int = 365

    @classmethod
    def create(cls, root: str | Path, name: str = "penalty-league-ca", days: int = 365, *,
               hint: str = "") -> CertAuthority:
        """A new CA in ``root``; :class:`CliError` if ``ca.pem`` or ``ca.key`` is there (nothing replaces a CA).
        ``hint``: what the calling CLI's user can do about that, added to the refusal."""
        out = Path(root)
        for f in (CA_CERT, CA_KEY):
            if (out / f).exists():
                raise CliError(_refusal(out / f, hint))
        key = ec.generate_private_key(ec.SECP256R1())
        now = datetime.datetime.now(datetime.UTC)
        cert = (x509.CertificateBuilder().subject_name(_subject(name)).issuer_name(_subject(name))
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=days))
                .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                             content_commitment=False, key_encipherment=False, data_encipherment=False,
                                             key_agreement=False, encipher_only=False, decipher_only=False),
                               critical=True)
                .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
                .sign(key, hashes.SHA256()))
        atomic_write(out / CA_KEY, _pem_key(key), mode=0o600)
        atomic_write(out / CA_CERT, cert.public_bytes(serialization.Encoding.PEM))
        return cls(root=out, key=key, cert=cert, days=days)

    @classmethod
    def load(cls, root: str | Path, days: int = 365) -> CertAuthority:
        out = Path(root)
        try:
            key = serialization.load_pem_private_key((out / CA_KEY).read_bytes(), password=None)
            cert = x509.load_pem_x509_certificate((out / CA_CERT).read_bytes())
        except (OSError, ValueError, TypeError) as exc:
            raise CliError(f"cannot load the CA in {out} ({exc})") from None
        if not isinstance(key, ec.EllipticCurvePrivateKey):
            raise CliError(f"{out / CA_KEY} is not an EC key")
        return cls(root=out, key=key, cert=cert, days=days)

    def issue(self, name: str, san: Sequence[str] = (), *, force: bool = False,
              hint: str = "") -> tuple[Path, Path]:
        """Certificate and key for identity ``name``; returns (cert path, key path). ``hint``: as for
        :func:`check_identity`."""
        cert_path, key_path = check_identity(self.root, name, force=force, hint=hint)
        key = ec.generate_private_key(ec.SECP256R1())
        now = datetime.datetime.now(datetime.UTC)
        cert = (x509.CertificateBuilder().subject_name(_subject(name)).issuer_name(self.cert.subject)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - datetime.timedelta(minutes=5))
                .not_valid_after(now + datetime.timedelta(days=self.days))
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(_san(san), critical=False)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                      ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
                .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(self.key.public_key()),
                               critical=False)
                .sign(self.key, hashes.SHA256()))
        atomic_write(key_path, _pem_key(key), mode=0o600)
        atomic_write(cert_path, cert.public_bytes(serialization.Encoding.PEM))
        return cert_path, key_path


def check_identity(root: Path, name: str, *, force: bool = False, hint: str = "") -> tuple[Path, Path]:
    """(cert path, key path) of identity ``name`` in ``root``; :class:`CliError` for a bad name, or for files
    that exist unless ``force``. ``hint``: what the calling CLI's user can do about existing files (only the
    caller knows its flags), added to the refusal."""
    if not _NAME.match(name):
        raise CliError(f"identity name {name!r} must be lower-case letters, digits, '.' and '-'")
    cert_path, key_path = root / f"{name}.pem", root / f"{name}.key"
    for p in (cert_path, key_path):
        if p.exists() and not force:
            raise CliError(_refusal(p, hint))
    return cert_path, key_path


def _refusal(path: Path, hint: str) -> str:
    return f"refusing to overwrite existing {path}" + (f" ({hint})" if hint else "")


#: deploy.certs' --force replaces identity files, never the CA (an existing one is reused).
_FORCE_HINT = "use --force to replace it"
_CA_KEY_HINT = f"a CA key without its {CA_CERT}: put {CA_CERT} back to issue with this CA, or move {CA_KEY} away for a new CA"


def _parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m deploy.certs", description="Make a CA and identity certificates for Zenoh mTLS.")
    p.add_argument("--out", required=True, help="certificate folder (ca.pem, ca.key, <name>.pem, <name>.key)")
    p.add_argument("--names", required=True, help="comma-separated identities, e.g. robot-go2,runner-go2,operator")
    p.add_argument("--san", action="append", default=[], help="extra DNS name or IP for every certificate")
    p.add_argument("--days", type=positive(int), default=365, help="validity (default 365 days)")
    p.add_argument("--force", action="store_true", help="replace existing identity files")
    return p


def _main(args: argparse.Namespace) -> int:
    out = Path(args.out)
    names = [n.strip() for n in args.names.split(",") if n.strip()]
    if not names:
        raise CliError("--names lists no identity")
    for name in names:          # every refusal before the first file: no CA or certificate of a refused call
        check_identity(out, name, force=args.force, hint=_FORCE_HINT)
    if (out / CA_CERT).exists():
        ca = CertAuthority.load(out, args.days)
    else:                       # refused only for a ca.key left without its ca.pem, which --force does not replace
        ca = CertAuthority.create(out, days=args.days, hint=_CA_KEY_HINT)
    for name in names:
        cert, key = ca.issue(name, args.san, force=args.force, hint=_FORCE_HINT)
        print(f"issued {cert} and {key} (CN={name})")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run(lambda: _main(_parser().parse_args(argv)))


if __name__ == "__main__":
    sys.exit(main())
