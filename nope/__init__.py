"""NOPE: the observation graph and the method (network, decisions, geometry, checkpoints,
training, evaluation)."""

from nope.graph import FEATURE_DIM, ObservationGraph, delaunay_edges

__all__ = ["FEATURE_DIM", "ObservationGraph", "delaunay_edges"]
