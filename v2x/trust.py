"""Who signs and who verifies in a secured run, from the run's key store (v2x.identity).

A vehicle signs every packet it sends (`signer_for`); the ego, and the channel when asked,
verify every packet they receive (`verifier_for`) and count what they reject by reason
(`Rejections`). A run with `--insecure` has no key store: nothing is signed, and nothing
received is checked beyond the codec's own decoding.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from codec.envelope import Signer, Verifier, VerifierConfig
from codec.principals import vehicle_name
from v2x.identity import Credentials, KeyStore

CERTIFICATE_PERIOD_S = 1.0  # the full certificate about once a second (IEEE 1609.2 practice)


def signer_for(keys: str | Path, vehicle: int) -> Signer:
    """Vehicle `vehicle`'s signer: its key and certificate from the key store."""
    store = KeyStore(keys)
    name = vehicle_name(vehicle)
    return Signer(store.load_private_key(name), store.certificate_der(name), CERTIFICATE_PERIOD_S)


def credentials_for(keys: str | Path, name: str) -> Credentials:
    """The Zenoh TLS credentials of principal `name` (codec.principals) in the key store."""
    return KeyStore(keys).credentials(name)


def verifier_for(keys: str | Path, config: VerifierConfig | None = None) -> Verifier:
    """A verifier that trusts the key store's CA, and nothing else."""
    return Verifier(KeyStore(keys).ca_certificate(), config)


@dataclass
class Rejections:
    """Packets refused by one receiver: by reason, and the senders of unknown signers."""

    by_reason: dict[str, int] = field(default_factory=dict)
    unknown_signers: dict[str, int] = field(default_factory=dict)  # key sender -> count

    def add(self, reason: str, sender: str) -> None:
        self.by_reason[reason] = self.by_reason.get(reason, 0) + 1
        if reason == "unknown_signer":
            self.unknown_signers[sender] = self.unknown_signers.get(sender, 0) + 1

    @property
    def total(self) -> int:
        return sum(self.by_reason.values())
