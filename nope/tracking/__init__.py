"""The ego's memory: every teammate tracked through time with both vehicles' odometry.

Pure library code: no clock, no I/O, and neither the codec nor the emulator is imported.
Time is the capture step each call names (nope.tracking.tracker); docs/tracking.md is the
user documentation.

The formulation
---------------
The world is planar. Let E(k) be the ego's pose and M(k) the teammate's, at step k, in
some world frame that no vehicle knows (the project is GNSS-free). What the ego wants is
the relative pose T(k) = E(k)^-1 M(k), the teammate in the ego frame. Each vehicle measures
its own motion: the ego A(k1, k2) = E(k1)^-1 E(k2), the teammate B(k1, k2) = M(k1)^-1
M(k2) (its packets carry its odometry). The matcher measures T(k) directly (a fix).

Because T(k2) = A^-1 T(k1) B, and the two odometries' errors over disjoint intervals are
independent (taken to be: see the approximations), T is a Markov chain driven by both
vehicles' odometry, and the fixes observe it alone. Marginalizing the ego's and the
teammate's absolute poses out of the joint graph therefore loses nothing, and the graph of
one teammate needs one variable per packet step, not two. We write that variable in the
frame of the ego's dead reckoning: X(k) = D(k) T(k), with D(k) the ego's dead-reckoned pose
(known: the ego's own odometry, chained by nope.tracking.ego). Then, with the ego's
measured motion Am = D(k1)^-1 D(k2) and the teammate's Bm (from its packets),

    X(k2) = D(k2) A^-1 T(k1) B = X(k1) (T(k1)^-1 Am A^-1 T(k1)) B,

a BetweenFactorPose2(X(k1), X(k2), Bm) whose noise is the teammate's odometry noise plus the
ego's, turned by the adjoint of the predicted relative pose P = D(k2)^-1 X(k1) Bm: an error
xi of the ego's motion moves the teammate, seen from the ego, by exp(-Ad(P^-1) xi). This is
why the ego's yaw drift moves a teammate 50 m away by 50 m times that drift. A fix z(k) is
a PriorFactorPose2 on X(k) with mean D(k) z(k) and the fix's covariance, under a robust
loss. The answer at any step s is T(s) = D(s)^-1 X(s), whose covariance is X(s)'s marginal
(a right perturbation of X is the same right perturbation of T).

Approximations:

- first order throughout: the link noise is evaluated once, at the estimate the graph had
  when the link was added, and never relinearized;
- the odometry's errors are taken as independent from one link to the next, although a
  wheel-scale error and a gyro bias are constant for a run: their share of each link's
  covariance (nope.odometry.OdometryNoise, the world's model) is spread over a horizon
  (`bias_horizon_s`, 3 s) so that a chain of links spanning it has their full effect
  (nope.tracking.motion); the constants themselves are not estimated;
- tracks of different teammates are independent, although the ego's odometry noise is
  common to all of them (nothing fuses tracks with each other);
- a motion that no odometry gives (a packet without odometry, a change of a vehicle's
  odometry reference, the time after the newest packet) is the last twist held, with a
  covariance grown by an unknown acceleration (nope.tracking.motion.guessed_motion);
- the fixed-lag window (GTSAM's IncrementalFixedLagSmoother) marginalizes variables older
  than `window_s` into a Gaussian prior, fixed at the linearization point of the moment;
- a prediction between two variables (for a late packet) comes from the older one only.
"""

from nope.tracking.config import TrackerConfig
from nope.tracking.fixes import Fix, fix_covariance
from nope.tracking.gating import correspondence_mahalanobis2, gate_correspondences
from nope.tracking.track import DropReason, PacketOutcome, TrackEstimate, TrackState
from nope.tracking.tracker import Tracker

__all__ = [
    "DropReason",
    "Fix",
    "PacketOutcome",
    "TrackEstimate",
    "TrackState",
    "Tracker",
    "TrackerConfig",
    "correspondence_mahalanobis2",
    "fix_covariance",
    "gate_correspondences",
]
