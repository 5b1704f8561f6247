"""The V2X codec: an ObservationGraph to a budgeted, checksummed packet and back.

    from codec import encode, decode
    packet = encode(graph, budget=4000, sender_id=7, seq=1, timestamp_ns=t)
    received = decode(packet)  # Packet; received.graph is an ObservationGraph

The byte layout is specified in docs/wire-format.md.
"""

from codec.codebook import CODEBOOKS, Codebook, fit_pca_codebook, register_codebook
from codec.decoder import DecodeError, Packet, decode
from codec.encoder import encode, encoded_size
from codec.quantizers import FIDELITY_ORDER, PCA_INNER_QUANTIZERS, QUANTIZER_IDS, QUANTIZERS
from codec.wire import HEADER_SIZE, MAGIC, VERSION, Flag

__all__ = [
    "CODEBOOKS",
    "FIDELITY_ORDER",
    "HEADER_SIZE",
    "MAGIC",
    "PCA_INNER_QUANTIZERS",
    "QUANTIZERS",
    "QUANTIZER_IDS",
    "VERSION",
    "Codebook",
    "DecodeError",
    "Flag",
    "Packet",
    "decode",
    "encode",
    "encoded_size",
    "fit_pca_codebook",
    "register_codebook",
]
