"""Learned PCA codebooks: a mean and an orthonormal basis shared by sender and receiver.

A codebook is fitted once on a feature matrix (`fit_pca_codebook`), saved next to the model
(`Codebook.save`, a plain .npz that loads with allow_pickle=False) and looked up by its
uint16 id when a packet names it. Packets carry the codebook's CRC32 fingerprint too, so a
receiver holding a *different* codebook under the same id refuses the packet instead of
silently reconstructing garbage features.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from os import PathLike

import numpy as np

from codec.quantizers import PCA_INNER_QUANTIZERS


@dataclass(frozen=True, eq=False)
class Codebook:
    """PCA projection to k dims, the scalar quantizer for its coefficients, and its id."""

    id: int  # uint16, named in the packet header
    mean: np.ndarray  # [D] float32
    basis: np.ndarray  # [k x D] float32, orthonormal rows
    inner: str = "int8"  # scalar quantizer of the [N x k] coefficients
    fingerprint: int = field(init=False)  # CRC32 of the contents, sent in PCA packets

    def __post_init__(self) -> None:
        if not (isinstance(self.id, int | np.integer) and 0 <= int(self.id) <= 0xFFFF):
            raise ValueError(f"codebook id must be an integer in [0, 65535], got {self.id!r}")
        if self.inner not in PCA_INNER_QUANTIZERS:
            raise ValueError(f"inner quantizer must be one of {PCA_INNER_QUANTIZERS}")
        mean = np.ascontiguousarray(self.mean, dtype="<f4").reshape(-1)
        basis = np.ascontiguousarray(self.basis, dtype="<f4")
        if basis.ndim != 2 or basis.shape[1] != len(mean):
            raise ValueError(f"basis must be [k x {len(mean)}], got {basis.shape}")
        k, d = basis.shape
        if not (1 <= k <= d <= 0xFFFF):
            raise ValueError(f"need 1 <= k <= D <= 65535, got k={k}, D={d}")
        if not (np.isfinite(mean).all() and np.isfinite(basis).all()):
            raise ValueError("codebook contains NaN or inf")
        mean.flags.writeable = False  # shared by every packet: nobody may mutate it
        basis.flags.writeable = False
        object.__setattr__(self, "id", int(self.id))
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "basis", basis)
        object.__setattr__(
            self, "fingerprint", codebook_fingerprint(self.id, self.inner, mean, basis)
        )

    @property
    def dim(self) -> int:
        """D, the width of the features it encodes."""
        return self.basis.shape[1]

    @property
    def k(self) -> int:
        """Number of PCA coefficients sent per node."""
        return self.basis.shape[0]

    def project(self, features: np.ndarray) -> np.ndarray:
        """Coefficients (x - mean) @ basis.T: [N x k] float32."""
        return _matmul(features - self.mean, self.basis.T).astype(np.float32)

    def reconstruct(self, coeffs: np.ndarray) -> np.ndarray:
        """mean + coeffs @ basis, not yet renormalized: [N x D] float32."""
        return (self.mean + _matmul(coeffs, self.basis)).astype(np.float32)

    def save(self, path: str | PathLike) -> None:
        """Write an .npz holding only plain arrays (loadable with allow_pickle=False)."""
        np.savez(
            path,
            id=np.array(self.id, dtype=np.uint16),
            mean=self.mean,
            basis=self.basis,
            inner=np.array(self.inner),
        )

    @classmethod
    def load(cls, path: str | PathLike) -> Codebook:
        """Read a codebook written by `save`; raises ValueError on a malformed file."""
        with np.load(path, allow_pickle=False) as data:
            missing = {"id", "mean", "basis", "inner"} - set(data.files)
            if missing:
                raise ValueError(f"codebook file {path} lacks {sorted(missing)}")
            return cls(int(data["id"]), data["mean"], data["basis"], str(data["inner"]))


# OpenBLAS runs a GEMM single-threaded when m * n * k is at most 65536 * 4. For a packet's
# small product, waking its threads costs more than it saves, and on a loaded machine those
# threads spin against other processes: medians of 10+ ms were measured for a 30 x 384 x 64
# product that takes ~30 us on one thread. So the rows go in blocks under that threshold.
_SINGLE_THREAD_GEMM = 65536 * 4


def _matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b, in row blocks small enough for BLAS to stay on the calling thread."""
    rows = max(1, _SINGLE_THREAD_GEMM // max(1, a.shape[1] * b.shape[1]))
    if len(a) <= rows:
        return a @ b
    return np.concatenate([a[i : i + rows] @ b for i in range(0, len(a), rows)])


def codebook_fingerprint(codebook_id: int, inner: str, mean: np.ndarray, basis: np.ndarray) -> int:
    """CRC32 of id (uint16 LE), inner name (ASCII), mean and basis (float32 LE, C order)."""
    crc = zlib.crc32(struct.pack("<H", codebook_id) + inner.encode("ascii"))
    crc = zlib.crc32(np.ascontiguousarray(mean, dtype="<f4").tobytes(), crc)
    return zlib.crc32(np.ascontiguousarray(basis, dtype="<f4").tobytes(), crc)


def fit_pca_codebook(
    features: np.ndarray, k: int, codebook_id: int, inner: str = "int8"
) -> Codebook:
    """Fit mean and top-k principal directions of `features` [M x D] (M >= k)."""
    x = np.asarray(features, dtype=np.float64)
    if x.ndim != 2 or not (1 <= k <= min(x.shape)):
        raise ValueError(f"need features [M x D] with 1 <= k <= min(M, D), got {x.shape}, k={k}")
    mean = x.mean(axis=0)
    centred = x - mean
    # Eigenvectors of the D x D scatter matrix: the same directions as an SVD of the M x D
    # data, several times faster for M >> D, and float64 leaves ample precision for the top k.
    _, vectors = np.linalg.eigh(centred.T @ centred)
    basis = vectors[:, ::-1][:, :k].T  # eigh sorts ascending; take the k largest
    # SVD fixes each direction only up to sign; pin it (largest entry positive) so that the
    # same data always yields the same codebook bytes, hence the same fingerprint.
    pivots = np.abs(basis).argmax(axis=1)
    basis = basis * np.sign(basis[np.arange(k), pivots])[:, None]
    return Codebook(codebook_id, mean, basis, inner)


# The default registry decode() looks codebook ids up in (a receiver registers the codebooks
# stored with its model at start-up).
CODEBOOKS: dict[int, Codebook] = {}


def register_codebook(codebook: Codebook, replace: bool = False) -> None:
    """Add `codebook` to CODEBOOKS; a different codebook under a taken id needs replace=True."""
    old = CODEBOOKS.get(codebook.id)
    if old is not None and old.fingerprint != codebook.fingerprint and not replace:
        raise ValueError(f"codebook id {codebook.id} is already registered with other contents")
    CODEBOOKS[codebook.id] = codebook
