"""The security envelope: a packet signed by its sender, and the receiver's checks.

    secured = signer.seal(packet, now_ns)                 # ECDSA P-256 over all of it
    verified = verifier.open(secured, now_ns, sender=3)   # Verified, or Rejected(reason)
    decode(verified.packet)

An envelope wraps one packet (header, body and CRC, unchanged) with the signer, the
generation time and a 64-byte signature, as IEEE 1609.2 and ETSI TS 103 097 do for V2X
messages: the full certificate about once a second (and at once when asked, for a
teammate that just joined), an 8-byte digest of it otherwise. docs/wire-format.md,
section 7, specifies the bytes.

The receiver trusts nothing it cannot verify (`Verifier.open`), in an order that spends
the expensive checks last: the envelope's layout, the generation time against a freshness
window, the signer (a certificate must chain to the run's CA, name a vehicle and be
valid now; a digest must name a certificate verified before), the signer against the
packet header's sender and the key it arrived on, the signature, and last a per-signer
replay window on (seq, generation time). A rejection is a `Rejected`, a DecodeError with
one of REASONS, so a receiver counts it by reason and never scores it.

The cryptography is the `cryptography` package's (OpenSSL): nothing here is hand-written
crypto. Time is passed in, in Unix nanoseconds, so every rule is tested under a fake clock.
"""

from __future__ import annotations

import hashlib
import struct
from collections import OrderedDict
from dataclasses import dataclass, field
from datetime import datetime

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.hazmat.primitives.asymmetric.utils import (
    decode_dss_signature,
    encode_dss_signature,
)

from codec.decoder import DecodeError
from codec.principals import vehicle_of_name
from codec.wire import HEADER, HEADER_SIZE

ENVELOPE_MAGIC = b"NOPS"
ENVELOPE_VERSION = 1
SIGNER_DIGEST = 1  # the signer is the 8-byte digest of a certificate sent before
SIGNER_CERTIFICATE = 2  # the signer is the whole certificate (DER)

# magic, version, signer kind, generation time (Unix ns)
PREFIX = struct.Struct("<4sBBQ")
DIGEST_SIZE = 8  # HashedId8: the last 8 bytes of the certificate's SHA-256
CERT_LENGTH = struct.Struct("<H")
PAYLOAD_LENGTH = struct.Struct("<I")
SIGNATURE_SIZE = 64  # r and s of ECDSA P-256, 32 bytes each, big-endian
COORDINATE_SIZE = 32
MAX_CERTIFICATE_SIZE = 2048  # a run's certificates are about 400 bytes

REASONS = (
    "malformed",  # not an envelope, or one whose lengths do not add up
    "unsigned",  # a bare packet where a signed one is required
    "too_old",  # generated longer ago than the freshness window
    "future",  # generated later than now plus the clock tolerance
    "unknown_signer",  # a digest of no certificate this receiver has verified
    "bad_certificate",  # not issued by the run's CA, expired, or naming no vehicle
    "wrong_signer",  # the certificate's vehicle is not the packet's sender
    "bad_signature",  # the signature does not verify with the certificate's key
    "replay",  # this signer's (seq, generation time) was accepted before
)


class Rejected(DecodeError):
    """A packet the receiver must not score; `reason` is one of REASONS."""

    def __init__(self, reason: str, detail: str = ""):
        assert reason in REASONS, reason
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


def envelope_overhead(certificate_size: int | None) -> int:
    """Bytes an envelope adds to a packet: with a certificate of `certificate_size` bytes,
    or with the digest when None."""
    signer = DIGEST_SIZE if certificate_size is None else CERT_LENGTH.size + certificate_size
    return PREFIX.size + signer + PAYLOAD_LENGTH.size + SIGNATURE_SIZE


def certificate_digest(certificate_der: bytes) -> bytes:
    """The 8-byte digest that names a certificate (IEEE 1609.2's HashedId8)."""
    return hashlib.sha256(certificate_der).digest()[-DIGEST_SIZE:]


def _raw_signature(der_signature: bytes) -> bytes:
    r, s = decode_dss_signature(der_signature)
    return r.to_bytes(COORDINATE_SIZE, "big") + s.to_bytes(COORDINATE_SIZE, "big")


def _der_signature(raw: bytes) -> bytes:
    r = int.from_bytes(raw[:COORDINATE_SIZE], "big")
    s = int.from_bytes(raw[COORDINATE_SIZE:], "big")
    return encode_dss_signature(r, s)


# ------------------------------------------------------------------ the sender


class Signer:
    """One vehicle's signing key and certificate, and when to send the certificate.

    The certificate goes in the first envelope, then every `certificate_period_s`, and in
    the next envelope after `send_certificate()` (a new teammate has not seen it yet)."""

    def __init__(
        self,
        private_key: ec.EllipticCurvePrivateKey,
        certificate_der: bytes,
        certificate_period_s: float = 1.0,
    ):
        if not isinstance(private_key.curve, ec.SECP256R1):
            raise ValueError(f"the signing key must be P-256, not {private_key.curve.name}")
        certificate = x509.load_der_x509_certificate(certificate_der)
        if certificate.public_key() != private_key.public_key():
            raise ValueError("the certificate does not certify this signing key")
        self.private_key = private_key
        self.certificate_der = certificate_der
        self.digest = certificate_digest(certificate_der)
        self.period_ns = round(certificate_period_s * 1e9)
        self.last_certificate_ns: int | None = None  # None: never sent
        self.asked = False

    def send_certificate(self) -> None:
        """Put the full certificate in the next envelope."""
        self.asked = True

    def certificate_due(self, now_ns: int) -> bool:
        last = self.last_certificate_ns
        return self.asked or last is None or now_ns - last >= self.period_ns

    def overhead(self, now_ns: int) -> int:
        """Bytes the envelope sealed at `now_ns` will add: take them off the budget."""
        due = self.certificate_due(now_ns)
        return envelope_overhead(len(self.certificate_der) if due else None)

    def seal(self, packet: bytes, now_ns: int) -> bytes:
        """The packet in a signed envelope generated at `now_ns` (Unix ns)."""
        if self.certificate_due(now_ns):
            kind = SIGNER_CERTIFICATE
            signer = CERT_LENGTH.pack(len(self.certificate_der)) + self.certificate_der
            self.last_certificate_ns, self.asked = now_ns, False
        else:
            kind, signer = SIGNER_DIGEST, self.digest
        signed = b"".join(
            (
                PREFIX.pack(ENVELOPE_MAGIC, ENVELOPE_VERSION, kind, now_ns),
                signer,
                PAYLOAD_LENGTH.pack(len(packet)),
                packet,
            )
        )
        signature = self.private_key.sign(signed, ec.ECDSA(hashes.SHA256()))
        return signed + _raw_signature(signature)


# ------------------------------------------------------------------ the receiver


@dataclass(frozen=True)
class VerifierConfig:
    max_age_s: float = 2.0  # freshness window: older envelopes are rejected ("too_old")
    # tolerated lead of a sender's clock over the receiver's ("future" beyond it); hosts
    # kept by NTP agree within milliseconds
    max_ahead_s: float = 0.2
    max_certificates: int = 4096  # verified certificates remembered (oldest forgotten)


@dataclass
class Verified:
    """An envelope that passed every check."""

    packet: bytes  # the packet inside: decode() it
    vehicle: int  # the signer, as its certificate names it
    seq: int
    generation_ns: int
    had_certificate: bool


@dataclass
class _Certified:
    vehicle: int
    public_key: ec.EllipticCurvePublicKey
    not_after_ns: int


@dataclass
class _ReplayWindow:
    """The (seq, generation time) pairs one signer had accepted within the freshness
    window; anything older is rejected as too old before it gets here."""

    seen: dict[tuple[int, int], None] = field(default_factory=dict)  # in accepting order

    def accept(self, key: tuple[int, int], oldest_ns: int) -> bool:
        if key in self.seen:
            return False
        self.seen[key] = None
        # Prune from the oldest accepted; a late packet may sit behind newer ones, so this
        # only ever keeps a little more than the window.
        while self.seen:
            first = next(iter(self.seen))
            if first[1] >= oldest_ns:
                break
            del self.seen[first]
        return True


def _unix_ns(moment: datetime) -> int:
    return round(moment.timestamp() * 1e9)  # the *_utc properties are timezone-aware


class Verifier:
    """Opens envelopes signed by certificates of one CA, for one receiver."""

    def __init__(self, ca_certificate: x509.Certificate, config: VerifierConfig | None = None):
        self.ca = ca_certificate
        self.config = config or VerifierConfig()
        self.certificates: OrderedDict[bytes, _Certified] = OrderedDict()  # by digest
        self.windows: dict[int, _ReplayWindow] = {}
        self.verified = 0

    def open(self, data: bytes, now_ns: int, sender: int | None = None) -> Verified:
        """The verified packet inside `data`, or Rejected. `sender` is the vehicle the
        transport says it came from (its key), checked against the signer too."""
        kind, generation_ns, signer, payload, signed_length = _parse(data)
        age_ns = now_ns - generation_ns
        if age_ns > self.config.max_age_s * 1e9:
            raise Rejected("too_old", f"generated {age_ns / 1e9:.3f} s ago")
        if -age_ns > self.config.max_ahead_s * 1e9:
            raise Rejected("future", f"generated {-age_ns / 1e9:.3f} s ahead")
        if kind == SIGNER_CERTIFICATE:
            certified = self._certificate(signer, now_ns)
        else:
            certified = self.certificates.get(signer)
            if certified is None:
                raise Rejected("unknown_signer", f"digest {signer.hex()}")
            if now_ns > certified.not_after_ns:
                raise Rejected("bad_certificate", "expired")
        _, _, _, sender_id, seq, *_ = HEADER.unpack_from(payload)
        if certified.vehicle != sender_id or (sender is not None and sender != sender_id):
            raise Rejected(
                "wrong_signer",
                f"certificate of vehicle {certified.vehicle}, header sender {sender_id}"
                + ("" if sender is None else f", key of vehicle {sender}"),
            )
        try:
            certified.public_key.verify(
                _der_signature(data[signed_length:]),
                data[:signed_length],
                ec.ECDSA(hashes.SHA256()),
            )
        except InvalidSignature:
            raise Rejected("bad_signature") from None
        window = self.windows.setdefault(certified.vehicle, _ReplayWindow())
        oldest_ns = now_ns - round(self.config.max_age_s * 1e9)
        if not window.accept((seq, generation_ns), oldest_ns):
            raise Rejected("replay", f"vehicle {certified.vehicle} seq {seq}")
        self.verified += 1
        return Verified(payload, certified.vehicle, seq, generation_ns, kind == SIGNER_CERTIFICATE)

    def _certificate(self, der: bytes, now_ns: int) -> _Certified:
        """A certificate from an envelope, verified once and then known by its digest."""
        digest = certificate_digest(der)
        known = self.certificates.get(digest)
        if known is not None:
            if now_ns > known.not_after_ns:
                raise Rejected("bad_certificate", "expired")
            return known
        try:
            certificate = x509.load_der_x509_certificate(der)
            certificate.verify_directly_issued_by(self.ca)
        # Bytes from a stranger: whatever cryptography raises on them (ValueError,
        # InvalidSignature, InvalidVersion, UnsupportedAlgorithm...) is a bad certificate.
        except Exception as error:  # noqa: BLE001
            raise Rejected("bad_certificate", f"not issued by the run's CA ({error})") from None
        not_before = _unix_ns(certificate.not_valid_before_utc)
        not_after = _unix_ns(certificate.not_valid_after_utc)
        if not not_before <= now_ns <= not_after:
            raise Rejected("bad_certificate", "outside its validity period")
        names = certificate.subject.get_attributes_for_oid(x509.NameOID.COMMON_NAME)
        vehicle = vehicle_of_name(str(names[0].value)) if len(names) == 1 else None
        key = certificate.public_key()
        if vehicle is None or not isinstance(key, ec.EllipticCurvePublicKey):
            raise Rejected("bad_certificate", "it certifies no vehicle's P-256 key")
        if not isinstance(key.curve, ec.SECP256R1):
            raise Rejected("bad_certificate", f"a {key.curve.name} key, not P-256")
        certified = _Certified(vehicle, key, not_after)
        self.certificates[digest] = certified
        while len(self.certificates) > self.config.max_certificates:
            self.certificates.popitem(last=False)
        return certified


def is_envelope(data: bytes) -> bool:
    return data[: len(ENVELOPE_MAGIC)] == ENVELOPE_MAGIC


def _parse(data: bytes) -> tuple[int, int, bytes, bytes, int]:
    """(signer kind, generation ns, digest or certificate DER, packet, signed length)."""
    if not is_envelope(data):
        if data[:4] == b"NOPG":
            raise Rejected("unsigned", "a bare packet")
        raise Rejected("malformed", "not an envelope")
    if len(data) < PREFIX.size:
        raise Rejected("malformed", "truncated")
    _, version, kind, generation_ns = PREFIX.unpack_from(data)
    if version != ENVELOPE_VERSION:
        raise Rejected("malformed", f"unknown envelope version {version}")
    at = PREFIX.size
    if kind == SIGNER_DIGEST:
        signer_length = DIGEST_SIZE
    elif kind == SIGNER_CERTIFICATE:
        if len(data) < at + CERT_LENGTH.size:
            raise Rejected("malformed", "truncated")
        (signer_length,) = CERT_LENGTH.unpack_from(data, at)
        at += CERT_LENGTH.size
        if not 0 < signer_length <= MAX_CERTIFICATE_SIZE:
            raise Rejected("malformed", f"certificate of {signer_length} bytes")
    else:
        raise Rejected("malformed", f"unknown signer kind {kind}")
    signer = data[at : at + signer_length]
    at += signer_length
    if len(data) < at + PAYLOAD_LENGTH.size:
        raise Rejected("malformed", "truncated")
    (payload_length,) = PAYLOAD_LENGTH.unpack_from(data, at)
    at += PAYLOAD_LENGTH.size
    if len(data) != at + payload_length + SIGNATURE_SIZE:
        raise Rejected("malformed", "lengths do not add up to the envelope's size")
    if payload_length < HEADER_SIZE:
        raise Rejected("malformed", "the packet inside is shorter than a header")
    return kind, generation_ns, bytes(signer), data[at : at + payload_length], at + payload_length
