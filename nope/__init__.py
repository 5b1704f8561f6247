"""NOPE: the observation graph and the method (model, geometry, training, evaluation)."""

from nope.graph import FEATURE_DIM, ObservationGraph, delaunay_edges

__all__ = ["FEATURE_DIM", "ObservationGraph", "delaunay_edges"]
