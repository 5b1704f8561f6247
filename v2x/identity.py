"""The run's certificate authority: one P-256 key and X.509 certificate per process.

    store = issue(directory, vehicles=[0, 1, 2], egos=[0])   # once, before the run
    credentials = KeyStore(directory).credentials(vehicle_name(1))

A secured run trusts one CA of its own, made here and kept in one directory:

    ca.pem, ca-key.pem             the CA (its key is only needed to issue more)
    <name>.pem, <name>-key.pem     each principal of codec.principals: router, channel,
                                   vehicle-<v>, ego-<k>; its certificate's common name
                                   is <name>

Zenoh's mutual TLS authenticates every link with these certificates and its access control
matches their common names (v2x.transport); a vehicle also signs its packets with its key
and sends its certificate inside them (codec.envelope), so a leaf certificate carries only
what rustls needs to accept it (362 bytes in DER). Keys are PKCS8 PEM, unencrypted,
readable by their owner only. Every key, certificate and signature is made by the
`cryptography` package.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from codec.principals import CHANNEL, ROUTER, ego_name, vehicle_name, vehicle_of_name

DEFAULT_VALID_S = 7 * 24 * 3600.0  # a week: longer than any run
CLOCK_SKEW_S = 300.0  # certificates are valid from 5 minutes ago: hosts' clocks differ
CA = "ca"  # the CA's files: ca.pem and ca-key.pem
CA_NAME = "v2x-ca"  # short: every leaf certificate repeats it as its issuer


@dataclass(frozen=True)
class Credentials:
    """What one process needs for Zenoh's mutual TLS: the run's CA, its certificate and key."""

    name: str
    ca: Path
    certificate: Path
    private_key: Path


def _certificate_file(directory: Path, name: str) -> Path:
    return directory / f"{name}.pem"


def _key_file(directory: Path, name: str) -> Path:
    return directory / f"{name}-key.pem"


def _ego_of_name(name: str) -> int | None:
    """The ego id a common name certifies ("ego-3" -> 3), or None."""
    prefix, _, number = name.partition("-")
    if prefix != "ego" or not number.isdigit():
        return None
    try:
        return int(number) if ego_name(int(number)) == name else None  # no "ego-01"
    except ValueError:  # beyond 2^32
        return None


def _subject_alternative_names(hosts: Sequence[str]) -> list[x509.GeneralName]:
    """IP literals as IPAddress, anything else as DNSName: what a client checks the
    router's certificate against when it connects to tls/<host>:<port>."""
    names: list[x509.GeneralName] = []
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host.strip("[]"))))
        except ValueError:
            names.append(x509.DNSName(host))
    return names


def _builder(
    subject: str,
    issuer: str,
    key: ec.EllipticCurvePrivateKey,
    valid: tuple[datetime.datetime, datetime.datetime],
) -> x509.CertificateBuilder:
    return (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)]))
        .issuer_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, issuer)]))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(valid[0])
        .not_valid_after(valid[1])
    )


def _key_usage(*, digital_signature: bool = False, key_cert_sign: bool = False) -> x509.KeyUsage:
    return x509.KeyUsage(
        digital_signature=digital_signature,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=key_cert_sign,
        crl_sign=False,
        encipher_only=False,
        decipher_only=False,
    )


def _write(path: Path, data: bytes, private: bool) -> None:
    # A key file is created owner-only, never briefly readable by others; O_EXCL: issue()
    # has removed the old store, so a file that is there now is not ours to replace.
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600 if private else 0o644)
    with os.fdopen(fd, "wb") as file:
        file.write(data)


def _write_pair(
    directory: Path, name: str, key: ec.EllipticCurvePrivateKey, cert: x509.Certificate
) -> None:
    pem_key = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    _write(_key_file(directory, name), pem_key, private=True)
    _write(_certificate_file(directory, name), cert.public_bytes(serialization.Encoding.PEM), False)


def _is_store_file(filename: str) -> bool:
    """ca.pem, ca-key.pem, <principal>.pem or <principal>-key.pem."""
    stem = filename.removesuffix(".pem").removesuffix("-key")
    named = vehicle_of_name(stem) is not None or _ego_of_name(stem) is not None
    return named or stem in (CA, ROUTER, CHANNEL)


def issue(
    directory: str | Path,
    vehicles: Iterable[int],
    egos: Iterable[int],
    hosts: Sequence[str] = ("127.0.0.1",),
    valid_s: float = DEFAULT_VALID_S,
    overwrite: bool = False,
) -> KeyStore:
    """Make a CA in `directory` and a certificate for the router (valid for `hosts`), the
    channel, every vehicle and every ego. An existing store is only replaced, with all of
    its certificates, when `overwrite` is true."""
    directory = Path(directory)
    names = [ROUTER, CHANNEL, *map(vehicle_name, vehicles), *map(ego_name, egos)]
    names = list(dict.fromkeys(names))  # each once, in order
    if not hosts:
        raise ValueError("the router's certificate needs at least one host")
    directory.mkdir(parents=True, exist_ok=True)
    existing = sorted(p for p in directory.glob("*.pem") if _is_store_file(p.name))
    if existing and not overwrite:
        raise ValueError(
            f"{existing[0]} exists: {directory} already holds a key store "
            "(overwrite=True replaces it)"
        )
    for path in existing:  # certificates of the old CA would no longer chain
        path.unlink()

    now = datetime.datetime.now(datetime.timezone.utc)
    valid = (
        now - datetime.timedelta(seconds=CLOCK_SKEW_S),
        now + datetime.timedelta(seconds=valid_s),
    )
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_cert = (
        _builder(CA_NAME, CA_NAME, ca_key, valid)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_key_usage(key_cert_sign=True), critical=True)
        .sign(ca_key, hashes.SHA256())
    )
    _write_pair(directory, CA, ca_key, ca_cert)
    for name in names:
        key = ec.generate_private_key(ec.SECP256R1())
        builder = (
            _builder(name, CA_NAME, key, valid)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(_key_usage(digital_signature=True), critical=True)
            # rustls (webpki) checks the purpose of both ends' certificates in mutual TLS.
            .add_extension(
                x509.ExtendedKeyUsage(
                    [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
                ),
                critical=False,
            )
        )
        if name == ROUTER:
            # Only the router listens, so only its certificate needs the names that
            # clients connect to; the others keep their certificates small.
            builder = builder.add_extension(
                x509.SubjectAlternativeName(_subject_alternative_names(hosts)), critical=False
            )
        _write_pair(directory, name, key, builder.sign(ca_key, hashes.SHA256()))
    return KeyStore(directory)


class KeyStore:
    """A directory written by issue(); every error reading it is a one-line ValueError."""

    def __init__(self, directory: str | Path):
        self.directory = Path(directory)
        self.ca_path = _certificate_file(self.directory, CA)
        if not self.ca_path.is_file():
            raise ValueError(f"no CA certificate {self.ca_path} (issue one with v2x keys)")

    def credentials(self, name: str) -> Credentials:
        """`name`'s files, both read here: Zenoh would report a corrupt certificate as
        "peer sent no certificates"."""
        certificate, private_key = self._files(name)
        self._read_certificate(certificate)
        self._read_private_key(private_key)
        return Credentials(name, self.ca_path, certificate, private_key)

    def ca_certificate(self) -> x509.Certificate:
        return self._read_certificate(self.ca_path)

    def load_certificate(self, name: str) -> x509.Certificate:
        return self._read_certificate(self._files(name)[0])

    def certificate_der(self, name: str) -> bytes:
        return self.load_certificate(name).public_bytes(serialization.Encoding.DER)

    def load_private_key(self, name: str) -> ec.EllipticCurvePrivateKey:
        return self._read_private_key(self._files(name)[1])

    def vehicles(self) -> list[int]:
        """The vehicles this store has certificates for, from its file names."""
        found = (vehicle_of_name(p.stem) for p in self.directory.glob("vehicle-*.pem"))
        return sorted(v for v in found if v is not None)

    def egos(self) -> list[int]:
        found = (_ego_of_name(p.stem) for p in self.directory.glob("ego-*.pem"))
        return sorted(k for k in found if k is not None)

    def _files(self, name: str) -> tuple[Path, Path]:
        """`name`'s certificate and private key, which must both be there."""
        certificate = _certificate_file(self.directory, name)
        private_key = _key_file(self.directory, name)
        for kind, path in (("certificate", certificate), ("private key", private_key)):
            if not path.is_file():
                raise ValueError(
                    f"no {kind} for {name} in {self.directory} (issue it with v2x keys)"
                )
        return certificate, private_key

    @staticmethod
    def _read_certificate(path: Path) -> x509.Certificate:
        try:
            return x509.load_pem_x509_certificate(path.read_bytes())
        except ValueError:
            raise ValueError(f"{path} is not a PEM certificate") from None

    @staticmethod
    def _read_private_key(path: Path) -> ec.EllipticCurvePrivateKey:
        try:
            key = serialization.load_pem_private_key(path.read_bytes(), password=None)
        except (ValueError, TypeError):  # TypeError: it wants a password
            raise ValueError(f"{path} is not an unencrypted PEM private key") from None
        if not isinstance(key, ec.EllipticCurvePrivateKey):
            raise ValueError(f"{path} is not an elliptic-curve key")
        return key
