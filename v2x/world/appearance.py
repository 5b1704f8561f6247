"""Appearance: the visual feature a large vision model would give each detected object.

A feature mixes a class look, a look-alike group look (make and colour, sign type) and an
instance look, each seen from the front, the side or the back, plus noise that grows with
distance and occlusion, and is unit-normalized. Class and group looks come from one fixed
"universe" seed, so a stop sign looks like a stop sign in every town; instance looks come
from the town. The interface `Encoder.encode(view) -> [K x D]` is where a real image
encoder (crop the rendered or camera image to the box, run the network) plugs in.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from v2x.world.town import CLASSES, GROUPS_PER_CLASS

UNIVERSE_SEED = 20240917
ASPECTS = 3  # front, side, back

# How much of a feature comes from the class, the look-alike group and the instance.
# Signs, poles and lights of one type are near-identical; people and cars vary more.
MIX = {
    "car": (0.45, 0.75, 0.35),
    "truck": (0.45, 0.75, 0.30),
    "bus": (0.45, 0.80, 0.20),
    "cyclist": (0.45, 0.60, 0.40),
    "pedestrian": (0.45, 0.55, 0.50),
    "traffic_light": (0.50, 0.80, 0.10),
    "traffic_sign": (0.45, 0.85, 0.10),
    "pole": (0.50, 0.80, 0.10),
    "tree": (0.50, 0.65, 0.30),
    "bin": (0.50, 0.75, 0.15),
}
# how strongly a class's look depends on the viewing side (trees and poles barely do)
ASPECT_DEPENDENCE = {
    "traffic_sign": 1.0,
    "car": 0.8,
    "truck": 0.8,
    "bus": 0.8,
    "cyclist": 0.7,
    "pedestrian": 0.5,
    "traffic_light": 0.7,
    "pole": 0.1,
    "tree": 0.15,
    "bin": 0.3,
}


@dataclass
class ViewedObjects:
    """What the encoder is told about the objects one camera sees."""

    ids: np.ndarray  # [K] world object id, -1 for a false positive
    classes: np.ndarray  # [K] reported class
    groups: np.ndarray  # [K] look-alike group (ignored for false positives)
    relative_yaw: np.ndarray  # [K] object heading minus the bearing from camera to object
    range_m: np.ndarray  # [K]
    occlusion: np.ndarray  # [K] fraction hidden by nearer objects


class Encoder(Protocol):
    feature_dim: int

    def encode(self, view: ViewedObjects, rng: np.random.Generator) -> np.ndarray: ...


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)


class LatentAppearance:
    """The default encoder: latent looks per class, group and instance, see module doc."""

    def __init__(
        self,
        feature_dim: int,
        town_seed: int,
        max_instances: int,
        noise: float,
        noise_far: float,
        noise_occluded: float,
        max_range: float,
    ):
        self.feature_dim = feature_dim
        universe = np.random.default_rng(UNIVERSE_SEED)
        d = feature_dim
        self.class_looks = _unit(universe.standard_normal((len(CLASSES), d)))
        self.group_looks = _unit(universe.standard_normal((sum(GROUPS_PER_CLASS), ASPECTS, d)))
        town = np.random.default_rng(np.random.SeedSequence(town_seed, spawn_key=(3,)))
        self.instance_looks = _unit(town.standard_normal((max_instances, ASPECTS, d)))
        self.mix = np.array([MIX[c] for c in CLASSES])
        self.aspect_dependence = np.array([ASPECT_DEPENDENCE[c] for c in CLASSES])
        self.noise, self.noise_far, self.noise_occluded = noise, noise_far, noise_occluded
        self.max_range = max_range

    def aspect_weights(self, relative_yaw: np.ndarray, classes: np.ndarray) -> np.ndarray:
        """[K x 3] soft weights of the front, side and back looks."""
        c, s = np.cos(relative_yaw), np.abs(np.sin(relative_yaw))
        # relative_yaw = pi means the object faces the camera: its front is seen
        w = np.stack([np.maximum(-c, 0), s, np.maximum(c, 0)], axis=1) ** 2
        w /= w.sum(axis=1, keepdims=True)
        dependence = self.aspect_dependence[classes][:, None]
        return dependence * w + (1 - dependence) / ASPECTS

    def encode(self, view: ViewedObjects, rng: np.random.Generator) -> np.ndarray:
        k, d = len(view.ids), self.feature_dim
        if k == 0:
            return np.zeros((0, d), dtype=np.float32)
        real = view.ids >= 0
        weights = self.aspect_weights(view.relative_yaw, view.classes)[:, :, None]
        mix = self.mix[view.classes]
        group = (weights * self.group_looks[view.groups]).sum(axis=1)
        # A SUMO world's road users come and go without end: they share the looks modulo
        # their count (the built-in world's ids all have a look of their own).
        looks = np.where(real, view.ids, 0) % len(self.instance_looks)
        instance = (weights * self.instance_looks[looks]).sum(axis=1)
        # false positives: clutter that only vaguely resembles its class
        clutter = _unit(rng.standard_normal((k, d)))
        group = np.where(real[:, None], group, clutter)
        instance = np.where(real[:, None], instance, 0.0)
        sigma = (
            self.noise
            + self.noise_far * (view.range_m / self.max_range) ** 2
            + self.noise_occluded * view.occlusion
        )
        noise = rng.standard_normal((k, d)) / np.sqrt(d)
        feature = (
            mix[:, :1] * self.class_looks[view.classes]
            + mix[:, 1:2] * group
            + mix[:, 2:3] * instance
            + sigma[:, None] * noise
        )
        return _unit(feature).astype(np.float32)
