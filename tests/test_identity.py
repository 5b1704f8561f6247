"""The run's certificate authority (v2x.identity) on real files."""

from __future__ import annotations

import datetime
import ipaddress
import stat

import pytest
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from codec.principals import CHANNEL, ROUTER, ego_name, vehicle_name
from v2x.identity import CLOCK_SKEW_S, KeyStore, issue

NAMES = [ROUTER, CHANNEL, vehicle_name(0), vehicle_name(7), ego_name(0), ego_name(2)]


@pytest.fixture
def store(tmp_path) -> KeyStore:
    return issue(tmp_path / "keys", vehicles=[0, 7], egos=[0, 2], hosts=("127.0.0.1", "rsu.lan"))


def common_name(cert: x509.Certificate) -> str:
    return cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value


def test_every_certificate_chains_to_the_ca_and_names_its_principal(store):
    ca = store.ca_certificate()
    ca.verify_directly_issued_by(ca)  # self-signed
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert ca.extensions.get_extension_for_class(x509.KeyUsage).value.key_cert_sign
    for name in NAMES:
        cert = store.load_certificate(name)
        cert.verify_directly_issued_by(ca)
        assert common_name(cert) == name
        assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        usages = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(usages)
        key = store.load_private_key(name)
        assert isinstance(key.curve, ec.SECP256R1)
        assert key.public_key() == cert.public_key()  # the key is the certificate's


def test_the_router_is_certified_for_its_hosts_and_the_others_stay_small(store):
    names = store.load_certificate(ROUTER).extensions.get_extension_for_class(
        x509.SubjectAlternativeName
    )
    assert names.value.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("127.0.0.1")]
    assert names.value.get_values_for_type(x509.DNSName) == ["rsu.lan"]
    # A vehicle's certificate travels inside its packets (codec.envelope).
    assert len(store.certificate_der(vehicle_name(7))) < 400


def test_certificates_are_valid_from_a_little_in_the_past(tmp_path):
    store = issue(tmp_path, vehicles=[1], egos=[], valid_s=3600)
    cert = store.load_certificate(vehicle_name(1))
    now = datetime.datetime.now(datetime.timezone.utc)
    assert cert.not_valid_before_utc <= now - datetime.timedelta(seconds=CLOCK_SKEW_S - 5)
    assert abs(cert.not_valid_after_utc - now - datetime.timedelta(hours=1)).total_seconds() < 5


def test_keys_are_readable_by_their_owner_only(store):
    for name in NAMES:
        mode = stat.S_IMODE(store.credentials(name).private_key.stat().st_mode)
        assert mode == 0o600, name
    assert stat.S_IMODE((store.directory / "ca-key.pem").stat().st_mode) == 0o600


def test_a_store_reopens(store):
    reopened = KeyStore(store.directory)
    assert reopened.vehicles() == [0, 7]
    assert reopened.egos() == [0, 2]
    credentials = reopened.credentials(vehicle_name(7))
    assert credentials.name == "vehicle-7"
    assert credentials.ca == store.directory / "ca.pem"
    assert credentials.certificate.is_file() and credentials.private_key.is_file()
    assert reopened.certificate_der(ROUTER) == store.certificate_der(ROUTER)


def test_what_is_missing_is_one_line_naming_it(store, tmp_path):
    with pytest.raises(ValueError, match=r"^no certificate for vehicle-9 in .*v2x keys\)$"):
        store.credentials(vehicle_name(9))
    (store.directory / "ego-2-key.pem").unlink()
    with pytest.raises(ValueError, match="no private key for ego-2"):
        store.credentials(ego_name(2))
    with pytest.raises(ValueError, match="no CA certificate"):
        KeyStore(tmp_path / "nowhere")


def test_a_corrupt_file_is_one_line_naming_it(store):
    certificate = store.credentials(vehicle_name(0)).certificate
    certificate.write_text("-----BEGIN CERTIFICATE-----\nnot base64\n")
    with pytest.raises(ValueError) as error:
        store.load_certificate(vehicle_name(0))
    assert str(error.value) == f"{certificate} is not a PEM certificate"
    key = store.credentials(CHANNEL).private_key
    key.write_bytes(b"\x00garbage")
    with pytest.raises(ValueError) as error:
        store.load_private_key(CHANNEL)
    assert str(error.value) == f"{key} is not an unencrypted PEM private key"
    # credentials() reads both files, so Zenoh is never handed a corrupt one.
    with pytest.raises(ValueError, match="is not a PEM certificate"):
        store.credentials(vehicle_name(0))


def test_an_existing_store_is_replaced_only_when_asked(store):
    old_ca = store.ca_certificate()
    with pytest.raises(ValueError, match=r"ca-key\.pem exists"):
        issue(store.directory, vehicles=[1], egos=[0])
    assert store.ca_certificate() == old_ca  # the refusal touched nothing
    replaced = issue(store.directory, vehicles=[1], egos=[0], overwrite=True)
    assert replaced.ca_certificate() != old_ca
    assert replaced.vehicles() == [1]  # the old CA's certificates are gone with it
    assert replaced.egos() == [0]
    replaced.load_certificate(vehicle_name(1)).verify_directly_issued_by(replaced.ca_certificate())
