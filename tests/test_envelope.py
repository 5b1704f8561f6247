"""The security envelope (codec.envelope): signing, and every check of the receiver."""

from __future__ import annotations

import datetime

import numpy as np
import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from helpers import deterministic
from hypothesis import given
from hypothesis import strategies as st
from test_codec import random_graph

import codec
from codec.envelope import (
    REASONS,
    Rejected,
    Signer,
    Verifier,
    VerifierConfig,
    envelope_overhead,
)
from codec.principals import vehicle_name

NOW = 1_800_000_000 * 10**9  # a fixed Unix time, in ns
SECOND = 10**9


def _certificate(name, key, issuer_name, issuer_key, days=1.0, start=None):
    start = start or datetime.datetime.fromtimestamp(NOW / 1e9, datetime.timezone.utc)
    start -= datetime.timedelta(minutes=5)
    return (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(x509.NameOID.COMMON_NAME, name)]))
        .issuer_name(x509.Name([x509.NameAttribute(x509.NameOID.COMMON_NAME, issuer_name)]))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(start + datetime.timedelta(days=days))
        .sign(issuer_key, hashes.SHA256())
    )


class CA:
    """A throwaway certificate authority (the emulator's own is v2x.identity)."""

    def __init__(self, name="test-ca"):
        self.name = name
        self.key = ec.generate_private_key(ec.SECP256R1())
        self.certificate = _certificate(name, self.key, name, self.key)

    def signer(self, vehicle: int, **kwargs) -> Signer:
        key = ec.generate_private_key(ec.SECP256R1())
        certificate = _certificate(vehicle_name(vehicle), key, self.name, self.key, **kwargs)
        return Signer(key, certificate.public_bytes(serialization.Encoding.DER))


@pytest.fixture(scope="module")
def ca() -> CA:
    return CA()


def packet(sender: int, seq: int, budget: int | None = None) -> bytes:
    graph = random_graph(np.random.default_rng(seq), 12, 384)
    return codec.encode(graph, budget=budget, sender_id=sender, seq=seq, timestamp_ns=seq)


def test_a_sealed_packet_opens_to_the_same_packet(ca):
    signer, verifier = ca.signer(3), Verifier(ca.certificate)
    inner = packet(3, 1)
    verified = verifier.open(signer.seal(inner, NOW), NOW + SECOND // 10, sender=3)
    assert (verified.packet, verified.vehicle, verified.seq) == (inner, 3, 1)
    assert verified.had_certificate
    assert codec.decode(verified.packet).sender_id == 3


def test_the_certificate_goes_first_then_every_period_and_when_asked(ca):
    signer = ca.signer(1)
    inner = packet(1, 0)
    sizes = []
    for k, t in enumerate([0, 0.1, 0.5, 1.0, 1.1]):
        expected = signer.overhead(NOW + round(t * SECOND))
        sealed = signer.seal(packet(1, k), NOW + round(t * SECOND))
        assert len(sealed) == len(inner) + expected
        sizes.append(expected)
    with_certificate = envelope_overhead(len(signer.certificate_der))
    digest_only = envelope_overhead(None)
    assert sizes == [with_certificate, digest_only, digest_only, with_certificate, digest_only]
    signer.send_certificate()  # a teammate joined
    assert signer.overhead(NOW + round(1.2 * SECOND)) == with_certificate


def test_a_digest_is_trusted_only_after_its_certificate(ca):
    signer, verifier = ca.signer(2), Verifier(ca.certificate)
    first = signer.seal(packet(2, 0), NOW)
    second = signer.seal(packet(2, 1), NOW + 1)
    with pytest.raises(Rejected) as rejected:
        verifier.open(second, NOW + 2)
    assert rejected.value.reason == "unknown_signer"
    verifier.open(first, NOW + 2)
    assert not verifier.open(second, NOW + 3).had_certificate


def test_every_tampered_byte_is_rejected(ca):
    signer = ca.signer(4)
    sealed = signer.seal(packet(4, 7), NOW)
    reasons = set()
    for position in range(0, len(sealed), 3):
        verifier = Verifier(ca.certificate)
        tampered = bytearray(sealed)
        tampered[position] ^= 0x01
        with pytest.raises(Rejected) as rejected:
            verifier.open(bytes(tampered), NOW)
        reasons.add(rejected.value.reason)
    assert "bad_signature" in reasons and reasons <= set(REASONS)


@pytest.mark.parametrize(
    "age_s, reason", [(2.5, "too_old"), (-0.5, "future"), (1.9, None), (-0.1, None)]
)
def test_the_freshness_window(ca, age_s, reason):
    signer = ca.signer(5)
    verifier = Verifier(ca.certificate, VerifierConfig(max_age_s=2.0, max_ahead_s=0.2))
    sealed = signer.seal(packet(5, 0), NOW)
    now = NOW + round(age_s * SECOND)
    if reason is None:
        assert verifier.open(sealed, now).vehicle == 5
    else:
        with pytest.raises(Rejected) as rejected:
            verifier.open(sealed, now)
        assert rejected.value.reason == reason


def test_a_duplicate_is_rejected_and_a_new_or_late_seq_accepted(ca):
    signer, verifier = ca.signer(6), Verifier(ca.certificate)
    sealed = [signer.seal(packet(6, seq), NOW + seq * SECOND // 10) for seq in range(4)]
    for envelope in (sealed[0], sealed[1], sealed[3]):
        verifier.open(envelope, NOW + SECOND // 2)
    for envelope in (sealed[0], sealed[3]):
        with pytest.raises(Rejected) as rejected:
            verifier.open(envelope, NOW + SECOND // 2)
        assert rejected.value.reason == "replay"
    assert verifier.open(sealed[2], NOW + SECOND // 2).seq == 2  # late, but new
    assert verifier.verified == 4


def test_a_replay_after_the_window_is_too_old_and_the_window_stays_small(ca):
    signer, verifier = ca.signer(6), Verifier(ca.certificate)
    first = signer.seal(packet(6, 0), NOW)
    verifier.open(first, NOW)
    for k in range(1, 60):  # 6 s of packets at 10 Hz
        t = NOW + k * SECOND // 10
        verifier.open(signer.seal(packet(6, k % 5), t), t)
    assert len(verifier.windows[6].seen) <= 22  # 2 s at 10 Hz, and the newest
    with pytest.raises(Rejected) as rejected:
        verifier.open(first, NOW + 6 * SECOND)
    assert rejected.value.reason == "too_old"


def test_a_certificate_for_vehicle_2_cannot_sign_as_vehicle_3(ca):
    signer = ca.signer(2)
    with pytest.raises(Rejected) as rejected:
        Verifier(ca.certificate).open(signer.seal(packet(3, 0), NOW), NOW)
    assert rejected.value.reason == "wrong_signer"
    signer.send_certificate()
    with pytest.raises(Rejected) as rejected:  # vehicle 2's packet on vehicle 3's key
        Verifier(ca.certificate).open(signer.seal(packet(2, 1), NOW), NOW, sender=3)
    assert rejected.value.reason == "wrong_signer"


def test_certificates_of_another_ca_or_out_of_date_are_refused(ca):
    stranger = CA("test-ca")  # the same name, another key
    expired = ca.signer(1, start=datetime.datetime(2020, 1, 1, tzinfo=datetime.timezone.utc))
    for signer in (stranger.signer(1), expired):
        with pytest.raises(Rejected) as rejected:
            Verifier(ca.certificate).open(signer.seal(packet(1, 0), NOW), NOW)
        assert rejected.value.reason == "bad_certificate"


def test_bare_packets_and_garbage_are_named(ca):
    verifier = Verifier(ca.certificate)
    for data, reason in [(packet(1, 0), "unsigned"), (b"", "malformed"), (b"NOPS", "malformed")]:
        with pytest.raises(Rejected) as rejected:
            verifier.open(data, NOW)
        assert rejected.value.reason == reason


def test_the_budget_holds_with_the_envelope(ca):
    signer = ca.signer(7)
    for k, budget in enumerate([700, 1200, 4000, 15600]):
        t = NOW + k * SECOND // 2  # certificate every other packet
        inner = packet(7, k, budget=budget - signer.overhead(t))
        assert len(signer.seal(inner, t)) <= budget


@pytest.fixture(scope="module")
def sealed(ca) -> bytes:
    """One envelope for every example: signatures are randomized, a fresh one per example
    would change the length the strategies draw from."""
    return ca.signer(8).seal(packet(8, 0), NOW)


@deterministic(300)
@given(st.data())
def test_mutated_signed_packets_only_ever_raise_decode_errors(ca, sealed, data):
    sealed = bytearray(sealed)
    for _ in range(data.draw(st.integers(1, 4))):
        position = data.draw(st.integers(0, len(sealed) - 1))
        sealed[position] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(sealed)))
    mutated = bytes(sealed[:cut] if data.draw(st.booleans()) else sealed)
    try:
        verified = Verifier(ca.certificate).open(mutated, NOW)
        codec.decode(verified.packet)
    except codec.DecodeError:
        pass
