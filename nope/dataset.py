"""Pairs of observations with ground truth, and the on-disk format (docs/dataset-format.md)."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nope.graph import ObservationGraph
from nope.gravity import up_problem
from nope.odometry import Odometry
from nope.sensor_noise import SensorNoise


@dataclass
class PairRecord:
    """An (ego, teammate) pair of observations taken at the same instant, with ground truth."""

    ego: ObservationGraph
    mate: ObservationGraph
    ego_object_ids: np.ndarray  # [N] int64 world object id per ego node, -1 = false positive
    mate_object_ids: np.ndarray  # [M] int64, same for the teammate's nodes
    relative_pose: np.ndarray  # [7] teammate pose in the ego frame (t, q as w, x, y, z)
    overlap: bool  # at least one true object seen by both (the paper's rule)
    hard_negative: bool = False  # non-overlapping, yet both see look-alike objects

    def correspondences(self) -> np.ndarray:
        """True matches as [K x 2] (ego node, mate node) index pairs."""
        return true_correspondences(self.ego_object_ids, self.mate_object_ids)


def true_correspondences(ego_ids: np.ndarray, mate_ids: np.ndarray) -> np.ndarray:
    """Index pairs (i, j) with ego_ids[i] == mate_ids[j] >= 0: [K x 2] int64."""
    ego_ids, mate_ids = np.asarray(ego_ids), np.asarray(mate_ids)
    same = (ego_ids[:, None] == mate_ids[None, :]) & (ego_ids[:, None] >= 0)
    return np.argwhere(same).astype(np.int64).reshape(-1, 2)


# --- on-disk format -----------------------------------------------------------------------

FORMAT_NAME = "nope-v2x-dataset"
FORMAT_VERSION = 1  # pairs
SEQUENCE_FORMAT_VERSION = 2  # pairs that form tracks, with every view's odometry
READABLE_VERSIONS = (FORMAT_VERSION, SEQUENCE_FORMAT_VERSION)
SPLITS = ("train", "test")

# Arrays of one shard file, with dtype and shape; N_total = sum of nodes over all views.
SHARD_ARRAYS = {
    "view_offsets": ("int64", "[V+1]"),  # nodes of view v are rows offsets[v]:offsets[v+1]
    "view_pose": ("float64", "[V x 7]"),  # observer pose in the town frame (ground truth)
    "view_vehicle": ("int32", "[V]"),
    "view_step": ("int32", "[V]"),
    "positions": ("float32", "[N_total x 3]"),  # estimated, observer frame
    "features": ("float16", "[N_total x D]"),
    "class_ids": ("int16", "[N_total]"),
    "confidences": ("float32", "[N_total]"),
    "object_ids": ("int64", "[N_total]"),  # -1 = false positive
    "true_positions": ("float32", "[N_total x 3]"),  # ground truth, observer frame
    "pair_views": ("int32", "[P x 2]"),  # (ego view, teammate view)
    "pair_pose": ("float64", "[P x 7]"),  # teammate pose in the ego frame
    "pair_overlap": ("bool", "[P]"),
    "pair_hard_negative": ("bool", "[P]"),
}


# Arrays a shard of either version may hold; readers of shards without them assume defaults.
OPTIONAL_ARRAYS = {
    # each view's declared sensor noise (depth_rel_sigma, bearing_sigma_deg), NaN: none declared
    "view_noise": ("float32", "[V x 2]"),
    # each view's declared up direction in the observer's frame (nope.gravity), NaN: none
    "view_up": ("float64", "[V x 3]"),
}

# The arrays a version-2 shard adds; T = tracks in the shard.
SEQUENCE_ARRAYS = {
    "track_offsets": ("int64", "[T+1]"),  # pairs of track t are rows offsets[t]:offsets[t+1]
    "view_odometry_reference": ("int32", "[V]"),  # the step the odometry is relative to
    "view_odometry": ("float64", "[V x 3]"),  # x, y, yaw in the frame of the reference step
    "view_odometry_covariance": ("float64", "[V x 3 x 3]"),
}


@dataclass
class Track:
    """Consecutive steps of one (ego, teammate) couple: a pair and both odometries per step."""

    pairs: list[PairRecord]
    steps: np.ndarray  # [L] world step of each pair, consecutive
    ego_vehicle: int
    mate_vehicle: int
    ego_odometry: list[Odometry]
    mate_odometry: list[Odometry]


class DatasetError(ValueError):
    """A dataset on disk is missing, incomplete or corrupt; the message says what and where."""


@dataclass
class Shard:
    """One shard in memory: the arrays of SHARD_ARRAYS."""

    arrays: dict[str, np.ndarray]

    @property
    def has_tracks(self) -> bool:
        return "track_offsets" in self.arrays

    @property
    def num_tracks(self) -> int:
        return len(self.arrays["track_offsets"]) - 1 if self.has_tracks else 0

    def odometry(self, view: int) -> Odometry:
        a = self.arrays
        return Odometry(
            reference_step=int(a["view_odometry_reference"][view]),
            step=int(a["view_step"][view]),
            pose=a["view_odometry"][view],
            covariance=a["view_odometry_covariance"][view],
        )

    def track(self, t: int) -> Track:
        a = self.arrays
        rows = range(int(a["track_offsets"][t]), int(a["track_offsets"][t + 1]))
        views = a["pair_views"][list(rows)]
        return Track(
            pairs=[self.pair(k) for k in rows],
            steps=a["view_step"][views[:, 0]].astype(np.int64),
            ego_vehicle=int(a["view_vehicle"][views[0, 0]]) if len(rows) else -1,
            mate_vehicle=int(a["view_vehicle"][views[0, 1]]) if len(rows) else -1,
            ego_odometry=[self.odometry(int(v)) for v in views[:, 0]],
            mate_odometry=[self.odometry(int(v)) for v in views[:, 1]],
        )

    @property
    def num_pairs(self) -> int:
        return len(self.arrays["pair_views"])

    @property
    def num_views(self) -> int:
        return len(self.arrays["view_offsets"]) - 1

    def view_slice(self, view: int) -> slice:
        offsets = self.arrays["view_offsets"]
        return slice(int(offsets[view]), int(offsets[view + 1]))

    def noise(self, view: int) -> SensorNoise | None:
        """The view's declared sensor noise, or None."""
        if "view_noise" not in self.arrays or np.isnan(self.arrays["view_noise"][view, 0]):
            return None
        return SensorNoise(*map(float, self.arrays["view_noise"][view]))

    def up(self, view: int) -> np.ndarray | None:
        """The view's declared up vector [3], or None."""
        if "view_up" not in self.arrays or np.isnan(self.arrays["view_up"][view, 0]):
            return None
        return self.arrays["view_up"][view].copy()

    def graph(self, view: int) -> ObservationGraph:
        a, rows = self.arrays, self.view_slice(view)
        return ObservationGraph(
            a["positions"][rows],
            a["features"][rows].astype(np.float32),
            a["class_ids"][rows],
            a["confidences"][rows],
            noise=self.noise(view),
            up=self.up(view),
        )

    def pair(self, k: int) -> PairRecord:
        a = self.arrays
        ego_view, mate_view = (int(v) for v in a["pair_views"][k])
        return PairRecord(
            ego=self.graph(ego_view),
            mate=self.graph(mate_view),
            ego_object_ids=a["object_ids"][self.view_slice(ego_view)],
            mate_object_ids=a["object_ids"][self.view_slice(mate_view)],
            relative_pose=a["pair_pose"][k],
            overlap=bool(a["pair_overlap"][k]),
            hard_negative=bool(a["pair_hard_negative"][k]),
        )

    def validate(self, name: str, feature_dim: int, version: int = FORMAT_VERSION) -> None:
        a = self.arrays
        expected = SHARD_ARRAYS | (SEQUENCE_ARRAYS if version == SEQUENCE_FORMAT_VERSION else {})
        for key, (dtype, _) in expected.items():
            if key not in a:
                raise DatasetError(f"{name}: array '{key}' is missing")
            if a[key].dtype != np.dtype(dtype):
                raise DatasetError(
                    f"{name}: array '{key}' has dtype {a[key].dtype}, expected {dtype}"
                )
        offsets, total = a["view_offsets"], len(a["positions"])
        views = len(offsets) - 1
        if views < 0 or offsets[0] != 0 or offsets[-1] != total or np.any(np.diff(offsets) < 0):
            raise DatasetError(f"{name}: view_offsets do not partition the {total} nodes")
        node_shapes = {
            "positions": (total, 3),
            "features": (total, feature_dim),
            "class_ids": (total,),
            "confidences": (total,),
            "object_ids": (total,),
            "true_positions": (total, 3),
        }
        view_shapes = {"view_pose": (views, 7), "view_vehicle": (views,), "view_step": (views,)}
        pairs = len(a["pair_views"])
        pair_shapes = {
            "pair_views": (pairs, 2),
            "pair_pose": (pairs, 7),
            "pair_overlap": (pairs,),
            "pair_hard_negative": (pairs,),
        }
        for key, shape in {**node_shapes, **view_shapes, **pair_shapes}.items():
            if a[key].shape != shape:
                raise DatasetError(
                    f"{name}: array '{key}' has shape {a[key].shape}, expected {shape}"
                )
        if pairs and (a["pair_views"].min() < 0 or a["pair_views"].max() >= views):
            raise DatasetError(f"{name}: pair_views index a view that does not exist")
        if not np.isfinite(a["positions"]).all():
            raise DatasetError(f"{name}: positions contain NaN or infinity")
        if "view_noise" in a:
            self._validate_noise(name, views)
        if "view_up" in a:
            self._validate_up(name, views)
        if version == SEQUENCE_FORMAT_VERSION:
            self._validate_tracks(name, views, pairs)

    def _validate_noise(self, name: str, views: int) -> None:
        noise = self.arrays["view_noise"]
        if noise.dtype != np.float32 or noise.shape != (views, 2):
            raise DatasetError(
                f"{name}: array 'view_noise' is {noise.dtype} {noise.shape}, "
                f"expected float32 {(views, 2)}"
            )
        for view in np.flatnonzero(~np.isnan(noise[:, 0])).tolist():
            problem = SensorNoise(*map(float, noise[view])).problem()
            if problem:
                raise DatasetError(f"{name}: view {view}: {problem}")

    def _validate_up(self, name: str, views: int) -> None:
        up = self.arrays["view_up"]
        if up.dtype != np.float64 or up.shape != (views, 3):
            raise DatasetError(
                f"{name}: array 'view_up' is {up.dtype} {up.shape}, expected float64 {(views, 3)}"
            )
        for view in np.flatnonzero(~np.isnan(up[:, 0])).tolist():
            problem = up_problem(up[view])
            if problem:
                raise DatasetError(f"{name}: view {view}: {problem}")

    def _validate_tracks(self, name: str, views: int, pairs: int) -> None:
        a = self.arrays
        for key, shape in {
            "view_odometry_reference": (views,),
            "view_odometry": (views, 3),
            "view_odometry_covariance": (views, 3, 3),
        }.items():
            if a[key].shape != shape:
                raise DatasetError(
                    f"{name}: array '{key}' has shape {a[key].shape}, expected {shape}"
                )
        offsets = a["track_offsets"]
        if len(offsets) < 1 or offsets[0] != 0 or offsets[-1] != pairs:
            raise DatasetError(f"{name}: track_offsets do not partition the {pairs} pairs")
        if np.any(np.diff(offsets) < 1):
            raise DatasetError(f"{name}: a track is empty or track_offsets decrease")
        steps = a["view_step"][a["pair_views"][:, 0]] if pairs else np.zeros(0)
        starts = set(offsets[:-1].tolist())
        for k in range(1, pairs):
            if k not in starts and steps[k] != steps[k - 1] + 1:
                raise DatasetError(f"{name}: pair {k} is not one step after pair {k - 1}")
        if not np.isfinite(a["view_odometry"]).all():
            raise DatasetError(f"{name}: view_odometry contains NaN or infinity")


class Dataset:
    """Read access to one split of a dataset directory (see docs/dataset-format.md)."""

    def __init__(self, path: str | Path, split: str = "train"):
        self.path = Path(path)
        self.meta = read_meta(self.path)
        if split not in self.meta["splits"]:
            raise DatasetError(
                f"{self.path}: no split '{split}' (has {', '.join(self.meta['splits'])})"
            )
        self.split = split
        self.version = int(self.meta["version"])
        self.feature_dim = int(self.meta["feature_dim"])
        self.shard_entries = self.meta["splits"][split]["shards"]
        counts = [int(s["pairs"]) for s in self.shard_entries]
        self._starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self._cache: tuple[int, Shard] | None = None

    def __len__(self) -> int:
        return int(self._starts[-1])

    def shard(self, index: int) -> Shard:
        if self._cache is None or self._cache[0] != index:
            entry = self.shard_entries[index]
            shard = load_shard(self.path / entry["file"], self.feature_dim, self.version)
            self._cache = (index, shard)
            if self._cache[1].num_pairs != int(entry["pairs"]):
                raise DatasetError(
                    f"{self.path / entry['file']}: holds "
                    f"{self._cache[1].num_pairs} pairs, meta.json says "
                    f"{entry['pairs']}"
                )
        return self._cache[1]

    def shards(self) -> Iterator[Shard]:
        for index in range(len(self.shard_entries)):
            yield self.shard(index)

    def locate(self, k: int) -> tuple[int, int]:
        """(shard index, pair index inside that shard) of pair k of the split."""
        if not 0 <= k < len(self):
            raise IndexError(f"pair {k} out of range: the {self.split} split has {len(self)} pairs")
        index = int(np.searchsorted(self._starts, k, side="right") - 1)
        return index, k - int(self._starts[index])

    def __getitem__(self, k: int) -> PairRecord:
        index, local = self.locate(k)
        return self.shard(index).pair(local)

    def __iter__(self) -> Iterator[PairRecord]:
        for shard in self.shards():
            for k in range(shard.num_pairs):
                yield shard.pair(k)

    def tracks(self) -> Iterator[Track]:
        """Every track of the split, in order; a dataset of pairs (version 1) has none."""
        if self.version != SEQUENCE_FORMAT_VERSION:
            raise DatasetError(
                f"{self.path} holds pairs, not tracks (format version {self.version}); "
                "make one with `v2x dataset --sequences`"
            )
        for shard in self.shards():
            for t in range(shard.num_tracks):
                yield shard.track(t)


def read_meta(path: Path) -> dict:
    meta_path = Path(path) / "meta.json"
    if not Path(path).is_dir():
        raise DatasetError(f"dataset directory not found: {path}")
    if not meta_path.is_file():
        raise DatasetError(
            f"{path} is not a complete dataset: meta.json is missing "
            "(was its generation interrupted?)"
        )
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise DatasetError(f"{meta_path} is corrupt: {error}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise DatasetError(f"{meta_path} is not a {FORMAT_NAME} meta file")
    if meta.get("version") not in READABLE_VERSIONS:
        raise DatasetError(
            f"{meta_path}: format version {meta.get('version')} is not "
            f"supported (this reader knows versions {', '.join(map(str, READABLE_VERSIONS))})"
        )
    try:
        int(meta["feature_dim"])
        for split in meta["splits"].values():
            for entry in split["shards"]:
                str(entry["file"]), int(entry["pairs"])
    except (KeyError, TypeError, ValueError, AttributeError) as error:
        raise DatasetError(f"{meta_path}: malformed entry ({error!r})") from None
    return meta


def load_shard(path: Path, feature_dim: int, version: int = FORMAT_VERSION) -> Shard:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except FileNotFoundError:
        raise DatasetError(f"shard file missing: {path}") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as error:
        raise DatasetError(f"shard file {path} is corrupt: {error}") from None
    shard = Shard(arrays)
    shard.validate(str(path), feature_dim, version)
    return shard


class DatasetWriter:
    """Writes a dataset shard by shard into a temporary directory, then moves it into place,
    so an interrupted run never leaves something that looks like a complete dataset."""

    def __init__(
        self,
        path: str | Path,
        feature_dim: int,
        config: dict,
        overwrite: bool = False,
        version: int = FORMAT_VERSION,
    ):
        self.path = Path(path)
        self.replaces = False
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            if not overwrite:
                raise DatasetError(
                    f"output {self.path} already exists and is not empty; "
                    "choose a new directory (or --overwrite a dataset)"
                )
            read_meta(self.path)  # only ever replace something that is a dataset
            self.replaces = True
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.staging = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", dir=self.path.parent))
        self.meta = {
            "format": FORMAT_NAME,
            "version": version,
            "feature_dim": feature_dim,
            "config": config,
            "splits": {s: {"pairs": 0, "shards": []} for s in SPLITS},
        }

    def add_shard(self, split: str, arrays: dict[str, np.ndarray], **info) -> None:
        index = len(self.meta["splits"][split]["shards"])
        name = f"{split}/shard-{index:05d}.npz"
        dtypes = SHARD_ARRAYS | SEQUENCE_ARRAYS | OPTIONAL_ARRAYS
        arrays = {k: np.asarray(v, dtype=dtypes[k][0]) for k, v in arrays.items()}
        Shard(arrays).validate(name, self.meta["feature_dim"], self.meta["version"])
        (self.staging / split).mkdir(exist_ok=True)
        np.savez(self.staging / name, **arrays)
        pairs = len(arrays["pair_views"])
        self.meta["splits"][split]["shards"].append({"file": name, "pairs": pairs, **info})
        self.meta["splits"][split]["pairs"] += pairs

    def finish(self, **summary) -> Path:
        self.meta.update(summary)
        (self.staging / "meta.json").write_text(json.dumps(self.meta, indent=1))
        if self.replaces:  # the old dataset stays complete until the new one is
            retired = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.old.", dir=self.path.parent))
            os.replace(self.path, retired / "data")
            os.replace(self.staging, self.path)
            shutil.rmtree(retired, ignore_errors=True)
        else:
            if self.path.exists():
                self.path.rmdir()  # known empty
            os.replace(self.staging, self.path)
        return self.path

    def abort(self) -> None:
        shutil.rmtree(self.staging, ignore_errors=True)
