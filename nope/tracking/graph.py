"""One teammate's factor graph: its pose at every packet step, on GTSAM's iSAM2.

Variables X(k): the teammate's pose at packet step k in the frame of the ego's dead
reckoning (nope.tracking, "The formulation"). Factors:

- a *link* between consecutive packet steps, BetweenFactorPose2(X(k1), X(k2), B) with B the
  teammate's odometry increment and a Gaussian noise that also carries the ego's own
  odometry noise over the same interval;
- a *fix*, PriorFactorPose2(X(k), D(k) z) with z the matcher's relative pose and D(k) the
  ego's dead-reckoned pose, under the fix's covariance and a robust loss (Huber or Cauchy),
  so that a wrong fix that slips past the gate pulls on the track with a bounded force.

The graph lives in GTSAM's IncrementalFixedLagSmoother (iSAM2 underneath): variables older
than `window_s` behind the newest are marginalized into a Gaussian prior on the variables
they touch, so an update costs the same after an hour as after a second. A late packet
between two variables replaces the link that spans it by two links through its own step.
"""

from __future__ import annotations

import gtsam
import numpy as np

from nope.tracking.config import TrackerConfig
from nope.tracking.se2 import symmetric


def key(step: int) -> int:
    """The variable of step `step`."""
    return gtsam.symbol("x", step)


def gaussian(covariance: np.ndarray) -> gtsam.noiseModel.Base:
    return gtsam.noiseModel.Gaussian.Covariance(symmetric(np.asarray(covariance, np.float64)))


class TeammateGraph:
    """The smoother and the bookkeeping around it: which steps are variables, and which
    factor links two consecutive ones."""

    def __init__(self, conf: TrackerConfig) -> None:
        self.conf = conf
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(conf.relinearize_threshold)
        params.relinearizeSkip = conf.relinearize_skip
        params.findUnusedFactorSlots = True  # removed factors' slots are reused: bounded size
        self._smoother = gtsam.IncrementalFixedLagSmoother(conf.window_s, params)
        self._links: dict[tuple[int, int], int] = {}  # (k1, k2) -> factor index
        self._covariances: dict[int, np.ndarray] = {}  # cache, cleared by every update
        self.steps: list[int] = []  # the variables in the window, oldest first
        self.updates = 0  # how many times the graph has changed
        if conf.robust_loss == "huber":
            self._loss = gtsam.noiseModel.mEstimator.Huber.Create(conf.robust_threshold)
        elif conf.robust_loss == "cauchy":
            self._loss = gtsam.noiseModel.mEstimator.Cauchy.Create(conf.robust_threshold)
        else:
            self._loss = None

    # Reading

    def has(self, step: int) -> bool:
        return step in self.steps

    def estimate(self, step: int) -> gtsam.Pose2:
        return self._smoother.calculateEstimatePose2(key(step))

    def covariance(self, step: int) -> np.ndarray:
        """The marginal tangent covariance [3 x 3] of X(step)."""
        if step not in self._covariances:
            self._covariances[step] = symmetric(self._smoother.marginalCovariance(key(step)))
        return self._covariances[step]

    def previous(self, step: int) -> int | None:
        """The newest variable before `step`."""
        earlier = [s for s in self.steps if s < step]
        return earlier[-1] if earlier else None

    def following(self, step: int) -> int | None:
        """The oldest variable after `step`."""
        later = [s for s in self.steps if s > step]
        return later[0] if later else None

    # Writing

    def _fix_factor(self, step: int, mean: gtsam.Pose2, covariance: np.ndarray):
        noise = gaussian(covariance)
        if self._loss is not None:
            noise = gtsam.noiseModel.Robust.Create(self._loss, noise)
        return gtsam.PriorFactorPose2(key(step), mean, noise)

    def _update(
        self,
        factors: gtsam.NonlinearFactorGraph,
        new_step: int | None,
        initial: gtsam.Pose2 | None,
        remove: list[int],
    ) -> list[int]:
        values, stamps = gtsam.Values(), {}
        if new_step is not None:
            values.insert(key(new_step), initial)
            stamps[key(new_step)] = new_step * self.conf.step_seconds
        self._smoother.update(factors, values, stamps, remove)
        self.updates += 1
        self._covariances.clear()
        self.steps = sorted(gtsam.symbolIndex(k) for k in self._smoother.timestamps())
        self._links = {
            link: index
            for link, index in self._links.items()
            if link[0] in self.steps and link[1] in self.steps
        }
        return list(self._smoother.getISAM2Result().getNewFactorsIndices())

    def start(self, step: int, mean: gtsam.Pose2, covariance: np.ndarray) -> None:
        """The first variable, from a fix (mean, tangent covariance)."""
        factors = gtsam.NonlinearFactorGraph()
        factors.add(self._fix_factor(step, mean, covariance))
        self._update(factors, step, mean, [])

    def add_fix(self, step: int, mean: gtsam.Pose2, covariance: np.ndarray) -> None:
        """A fix on an existing variable."""
        factors = gtsam.NonlinearFactorGraph()
        factors.add(self._fix_factor(step, mean, covariance))
        self._update(factors, None, None, [])

    def extend(
        self,
        step: int,
        links: list[tuple[int, int, gtsam.Pose2, np.ndarray]],
        initial: gtsam.Pose2,
        fix: tuple[gtsam.Pose2, np.ndarray] | None,
    ) -> None:
        """A new variable X(step) at `initial`, joined by `links` (k1, k2, motion, tangent
        covariance; one of k1, k2 is `step`), with an optional fix (mean, covariance). A
        link that spans `step` is replaced."""
        neighbours = {k for k1, k2, _, _ in links for k in (k1, k2) if k != step}
        spanned = [
            index
            for (k1, k2), index in self._links.items()
            if k1 in neighbours and k2 in neighbours and k1 < step < k2
        ]
        factors = gtsam.NonlinearFactorGraph()
        for k1, k2, motion, covariance in links:
            factors.add(gtsam.BetweenFactorPose2(key(k1), key(k2), motion, gaussian(covariance)))
        if fix is not None:
            factors.add(self._fix_factor(step, *fix))
        self._links = {link: i for link, i in self._links.items() if i not in spanned}
        indices = self._update(factors, step, initial, spanned)
        for (k1, k2, _, _), index in zip(links, indices):
            if k1 in self.steps and k2 in self.steps:
                self._links[(k1, k2)] = index
