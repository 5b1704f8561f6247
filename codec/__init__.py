"""The V2X codec: an ObservationGraph to a budgeted, checksummed packet and back.

    from codec import encode, decode
    packet = encode(graph, budget=4000, sender_id=7, seq=1, timestamp_ns=t)
    received = decode(packet)  # Packet; received.graph is an ObservationGraph

A packet can also carry the sender's odometry (nope.odometry.Odometry), 50 bytes that
count in the budget and are never dropped:

    packet = encode(graph, budget=4000, odometry=odometry)
    decode(packet).odometry  # the Odometry, float32-exact; None when none was sent

Shared codebooks (PCA or product quantization) add compact quantizers:

    pq = fit_pq_codebook(train_features, subvectors=48, codebook_id=2)
    packet = encode(graph, budget=1500, codebook=[pca, pq])  # both become candidates
    received = decode(packet, codebooks={pca.id: pca, pq.id: pq})

The byte layout is specified in docs/wire-format.md.
"""

from codec.codebook import (
    CODEBOOKS,
    AnyCodebook,
    Codebook,
    PQCodebook,
    fit_pca_codebook,
    fit_pq_codebook,
    load_codebook,
    register_codebook,
)
from codec.decoder import DecodeError, Packet, decode
from codec.encoder import encode, encoded_size, smallest_packet_size
from codec.quantizers import (
    CODEBOOK_QUANTIZERS,
    FIDELITY_ORDER,
    PCA_INNER_QUANTIZERS,
    QUANTIZER_IDS,
    QUANTIZERS,
)
from codec.wire import HEADER_SIZE, MAGIC, VERSION, Flag

__all__ = [
    "CODEBOOKS",
    "CODEBOOK_QUANTIZERS",
    "FIDELITY_ORDER",
    "HEADER_SIZE",
    "MAGIC",
    "PCA_INNER_QUANTIZERS",
    "QUANTIZERS",
    "QUANTIZER_IDS",
    "VERSION",
    "AnyCodebook",
    "Codebook",
    "DecodeError",
    "Flag",
    "PQCodebook",
    "Packet",
    "decode",
    "encode",
    "encoded_size",
    "smallest_packet_size",
    "fit_pca_codebook",
    "fit_pq_codebook",
    "load_codebook",
    "register_codebook",
]
