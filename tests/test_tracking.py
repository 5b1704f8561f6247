"""The tracker (nope.tracking) on synthetic drives with seeded odometry and fix noise."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest

from nope.odometry import (
    Odometry,
    OdometryNoise,
    between,
    compose,
    se2_from_pose,
    wrap_angle,
)
from nope.tracking import (
    DropReason,
    Fix,
    PacketOutcome,
    Tracker,
    TrackerConfig,
    TrackState,
    fix_covariance,
    gate_correspondences,
)
from nope.tracking.gating import guided_fix

STEP_S = 0.1
NOISE = OdometryNoise()  # the world's odometer, which the tracker assumes by default
FIX_COVARIANCE = np.diag([0.1**2, 0.1**2, np.radians(0.3) ** 2])
MATE = "mate"


def drive(steps: int, start, speed: float, yaw_rate: float) -> np.ndarray:
    """True planar poses [steps x 3] at constant speed and turn rate."""
    poses = [np.asarray(start, np.float64)]
    for _ in range(steps - 1):
        poses.append(compose(poses[-1], np.array([speed * STEP_S, 0.0, yaw_rate * STEP_S])))
    return np.array(poses)


def dead_reckon(truth: np.ndarray, rng, noise: OdometryNoise = NOISE, reference: int = 0):
    """Odometry readings of a drive, from `reference` on (None before), as the world's
    odometer makes them (docs/world.md): the distance through a scale error drawn once and
    white noise, the turn through a gyro bias drawn once and white rate noise, the chord
    tilted by half the step's gyro error (the midpoint rule). The tracker takes increments'
    covariances from the noise model, so the readings carry none."""
    scale = noise.wheel_scale_sigma * rng.standard_normal()
    bias = np.radians(noise.gyro_bias_sigma_deg_s) * rng.standard_normal()
    rate_sigma = np.radians(noise.gyro_noise_deg_s_per_sqrt_hz) * np.sqrt(STEP_S)
    readings, pose = [], np.zeros(3)
    for t in range(len(truth)):
        if t > reference:
            motion = between(truth[t - 1], truth[t])
            distance = np.hypot(motion[0], motion[1])
            measured = distance * (1 + scale)
            measured += noise.wheel_noise_m_per_sqrt_m * np.sqrt(distance) * rng.standard_normal()
            gyro = bias * STEP_S + rate_sigma * rng.standard_normal()
            chord = np.arctan2(motion[1], motion[0]) + gyro / 2
            pose = compose(
                pose, [measured * np.cos(chord), measured * np.sin(chord), motion[2] + gyro]
            )
        readings.append(None if t < reference else Odometry(reference, t, pose, np.zeros((3, 3))))
    return readings


@dataclass
class Drive:
    """An ego and a teammate driving, what each one's odometry reads, and a fix per step."""

    ego: np.ndarray  # [T x 3] true poses
    mate: np.ndarray
    ego_odometry: list[Odometry]
    mate_odometry: list[Odometry]
    fixes: list[Fix]  # the matcher's fix of every step (used or not)

    @property
    def steps(self) -> int:
        return len(self.ego)

    def truth(self, step: int) -> np.ndarray:
        """The teammate's true pose in the ego frame."""
        return between(self.ego[step], self.mate[step])


def make_drive(seed: int, steps: int = 100, fix_covariance=FIX_COVARIANCE) -> Drive:
    rng = np.random.default_rng(seed)
    ego = drive(steps, [0.0, 0.0, 0.0], 10.0, 0.05)
    mate = drive(steps, [25.0, 4.0, 0.1], 9.0, 0.02)  # ahead, slightly left, in view
    ego_odometry, mate_odometry = dead_reckon(ego, rng), dead_reckon(mate, rng)
    sigma = np.sqrt(np.diag(fix_covariance))
    fixes = [
        Fix(between(e, m) + rng.normal(0.0, sigma), fix_covariance, num_inliers=5)
        for e, m in zip(ego, mate)
    ]
    return Drive(ego, mate, ego_odometry, mate_odometry, fixes)


def run(
    drive: Drive,
    tracker: Tracker | None = None,
    fixes=lambda step: True,
    packets=lambda step: True,
    arrival=lambda step: step,
    replace_fix: dict[int, Fix] | None = None,
    steps: int | None = None,
):
    """Drive the tracker frame by frame: the ego's odometry, the packets that arrive at
    this step (captured at `step`, arriving at `arrival(step)`; the fix when `fixes(step)`),
    then the frame. -> (tracker, {step: TrackEstimate}, {capture step: PacketOutcome})."""
    tracker = tracker or Tracker()
    replace_fix = replace_fix or {}
    estimates, outcomes = {}, {}
    sent = [k for k in range(drive.steps) if packets(k)]
    for step in range(steps or drive.steps):
        tracker.ego_odometry(drive.ego_odometry[step])
        for k in [k for k in sent if arrival(k) == step]:
            fix = replace_fix.get(k, drive.fixes[k]) if fixes(k) else None
            outcomes[k] = tracker.receive(MATE, k, drive.mate_odometry[k], fix)
        for estimate in tracker.frame(step):
            estimates[step] = estimate
    return tracker, estimates, outcomes


def position_error(estimate, truth) -> float:
    """Metres between an estimate's position (a TrackEstimate, a Fix or a pose) and the truth."""
    pose = getattr(estimate, "pose", estimate)
    return float(np.hypot(*(pose[:2] - truth[:2])))


def position_mahalanobis(estimate, truth) -> float:
    """How many sigmas of its position ellipse the estimate is from the truth."""
    error = estimate.pose[:2] - truth[:2]
    return float(np.sqrt(error @ np.linalg.solve(estimate.covariance[:2, :2], error)))


# The factor graph


def test_the_graph_recovers_a_known_trajectory():
    drive = make_drive(seed=0)
    _, estimates, outcomes = run(drive)
    assert len(estimates) == drive.steps
    assert outcomes[0] is PacketOutcome.STARTED
    confirm = TrackerConfig().confirm_fixes
    assert all(estimates[s].state is TrackState.TENTATIVE for s in range(confirm - 1))
    assert estimates[confirm - 1].state is TrackState.CONFIRMED  # the last fix needed
    tracked = [position_error(estimates[s], drive.truth(s)) for s in range(10, drive.steps)]
    raw = [position_error(drive.fixes[s], drive.truth(s)) for s in range(10, drive.steps)]
    # Odometry links the fixes: the track is about twice as accurate as a single fix.
    assert np.sqrt(np.mean(np.square(tracked))) < 0.6 * np.sqrt(np.mean(np.square(raw)))
    assert max(tracked) < 0.2
    yaw = [abs(wrap_angle(estimates[s].pose[2] - drive.truth(s)[2])) for s in range(10, 100)]
    assert np.degrees(max(yaw)) < 0.5
    # and its covariance is honest: the truth is inside the 3-sigma ellipse
    inside = [position_mahalanobis(estimates[s], drive.truth(s)) < 3.0 for s in range(100)]
    assert np.mean(inside) >= 0.95


def test_a_track_coasts_through_a_3s_gap_within_its_covariance():
    gap = range(30, 60)  # 3 s of packets without a fix: the views do not overlap
    coasting_ok, worst = 0, []
    for seed in range(6):
        drive = make_drive(seed, steps=80)
        _, estimates, outcomes = run(drive, fixes=lambda s: s not in gap)
        sigmas = [np.trace(estimates[s].covariance[:2, :2]) for s in gap]
        assert np.all(np.diff(sigmas) > 0)  # the covariance grows while coasting
        assert all(outcomes[s] is PacketOutcome.NO_FIX for s in gap)
        assert estimates[29].state is TrackState.CONFIRMED
        assert all(estimates[s].state is TrackState.COASTING for s in gap[3:])
        assert estimates[60].state is TrackState.CONFIRMED  # the fix after the gap is accepted
        assert outcomes[60] is PacketOutcome.ACCEPTED
        distances = [position_mahalanobis(estimates[s], drive.truth(s)) for s in gap]
        coasting_ok += max(distances) < 3.0
        worst.append(max(distances))
        assert position_error(estimates[59], drive.truth(59)) < 1.0
    # The truth stays inside the 3-sigma ellipse through the whole gap in (almost) every run.
    assert coasting_ok >= 5, worst


# Wrong fixes


def look_alike(drive: Drive, step: int) -> Fix:
    """A fix of the teammate 10 m to the side of where it is (a look-alike alignment)."""
    truth = drive.truth(step)
    return Fix(truth + np.array([0.0, 10.0, 0.0]), FIX_COVARIANCE, num_inliers=5)


def test_a_single_wrong_fix_10m_off_is_rejected():
    drive = make_drive(seed=1, steps=60)
    wrong = {40: look_alike(drive, 40)}
    _, without, _ = run(drive, fixes=lambda s: s != 40)  # the frame had no fix at all
    _, estimates, outcomes = run(drive, replace_fix=wrong)
    assert outcomes[40] is PacketOutcome.REJECTED
    assert estimates[40].fix_accepted is False
    assert estimates[40].rejected_fixes == 1
    assert estimates[41].fix_accepted is True
    assert all(estimates[s].state is TrackState.CONFIRMED for s in range(40, 60))
    for s in range(40, 60):  # not fused at all: the track is the one without that fix
        np.testing.assert_allclose(estimates[s].pose, without[s].pose, atol=1e-9)
        assert position_error(estimates[s], drive.truth(s)) < 0.1


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_the_robust_loss_bounds_a_wrong_fix_that_passes_the_gate(loss):
    drive = make_drive(seed=1, steps=60)
    wrong = {40: look_alike(drive, 40)}
    conf = TrackerConfig(gate_chi2=float("inf"), robust_loss=loss)  # no gate: all fused
    _, clean, _ = run(drive, Tracker(conf))
    _, estimates, outcomes = run(drive, Tracker(conf), replace_fix=wrong)
    assert outcomes[40] is PacketOutcome.ACCEPTED
    pull = max(position_error(estimates[s], clean[s].pose) for s in range(40, 60))
    assert pull < 0.1  # a few cm, where the fix said 10 m
    _, gaussian, _ = run(drive, Tracker(replace(conf, robust_loss="none")), replace_fix=wrong)
    assert position_error(gaussian[40], clean[40].pose) > 0.5  # without the robust loss


def test_a_tentative_track_is_replaced_by_an_inconsistent_fix():
    drive = make_drive(seed=2, steps=20)
    wrong = {0: look_alike(drive, 0)}  # the track starts on a wrong fix
    _, estimates, outcomes = run(drive, replace_fix=wrong)
    assert outcomes[0] is PacketOutcome.STARTED
    assert outcomes[1] is PacketOutcome.STARTED  # one fix against one: the newer wins
    # the new track, from step 1, needs confirm_fixes consistent fixes
    assert estimates[TrackerConfig().confirm_fixes].state is TrackState.CONFIRMED
    assert position_error(estimates[10], drive.truth(10)) < 0.2


def test_a_contradicted_track_gives_way_to_the_challenger_its_rejected_fixes_confirm():
    drive = make_drive(seed=3, steps=50)
    # From step 20 on the matcher keeps reporting the teammate 10 m to the side.
    wrong = {s: look_alike(drive, s) for s in range(20, 50)}
    confirm = TrackerConfig().confirm_fixes
    _, estimates, outcomes = run(drive, replace_fix=wrong)
    assert [outcomes[s] for s in range(20, 19 + confirm)] == [PacketOutcome.REJECTED] * (
        confirm - 1
    )
    assert all(estimates[s].confident for s in range(20, 19 + confirm))  # the old track
    assert position_error(estimates[18 + confirm], drive.truth(18 + confirm)) < 0.2
    assert outcomes[19 + confirm] is PacketOutcome.REPLACED  # the challenger's 5th fix
    assert estimates[19 + confirm].state is TrackState.CONFIRMED
    assert position_error(estimates[49], wrong[49].pose) < 0.2


def test_look_alikes_that_disagree_with_one_another_never_end_a_coasting_track():
    drive = make_drive(seed=3, steps=120)
    # The views part at step 20; from then on the matcher now and then (every 1.2 s) aligns
    # look-alikes, each time somewhere else (5 to 40 m off).
    rng = np.random.default_rng(30)
    stray = {}
    for s in range(24, 120, 12):
        offset = rng.uniform(5.0, 40.0) * np.array([np.cos(a := rng.uniform(0, 6.3)), np.sin(a)])
        stray[s] = Fix(drive.truth(s) + [*offset, 0.0], FIX_COVARIANCE, num_inliers=4)
    _, estimates, outcomes = run(drive, fixes=lambda s: s < 20 or s in stray, replace_fix=stray)
    assert [outcomes[s] for s in stray] == [PacketOutcome.REJECTED] * len(stray)
    assert all(estimates[s].state is TrackState.COASTING for s in range(24, 120))
    _, without, _ = run(drive, fixes=lambda s: s < 20)  # no fix at all after step 19
    for s in range(24, 120):  # the same track, as if the look-alikes had not come
        np.testing.assert_allclose(estimates[s].pose, without[s].pose, atol=1e-9)


def test_a_guided_fix_is_fused_but_never_counts_as_evidence_for_or_against_its_track():
    drive = make_drive(seed=4, steps=60)
    truth_fixes = {s: replace(drive.fixes[s], guided=True) for s in range(20, 60)}
    # From step 20 the matcher finds nothing; the track's own guided fixes come instead.
    _, guided, outcomes = run(drive, replace_fix=truth_fixes)
    _, coasting, _ = run(drive, fixes=lambda s: s < 20)
    assert all(outcomes[s] is PacketOutcome.ACCEPTED for s in truth_fixes)
    assert guided[59].accepted_fixes == coasting[59].accepted_fixes == 20  # not evidence
    assert guided[59].state is TrackState.COASTING  # no matcher fix since step 19
    # ... but fused: the pose stays where the objects put it, with a smaller covariance
    assert position_error(guided[59], drive.truth(59)) < position_error(
        coasting[59], drive.truth(59)
    )
    assert np.linalg.det(guided[59].covariance[:2, :2]) < np.linalg.det(
        coasting[59].covariance[:2, :2]
    )
    # A guided fix the track rejects is no evidence against it: no challenger, no end.
    wrong = {s: replace(look_alike(drive, s), guided=True) for s in range(20, 60)}
    tracker, estimates, outcomes = run(drive, replace_fix=wrong)
    assert all(outcomes[s] is PacketOutcome.REJECTED for s in wrong)
    assert estimates[59].rejected_fixes == 0 and estimates[59].confident
    assert not tracker._challengers


def test_one_fix_with_many_inliers_confirms_at_once():
    drive = make_drive(seed=4, steps=5)
    strong = replace(drive.fixes[0], num_inliers=TrackerConfig().confirm_inliers)
    _, estimates, _ = run(drive, fixes=lambda s: s == 0, replace_fix={0: strong})
    assert estimates[0].state is TrackState.CONFIRMED


# Packets


def test_lost_packets_are_carried_over():
    drive = make_drive(seed=5, steps=100)
    rng = np.random.default_rng(50)
    lost = set(np.flatnonzero(rng.random(drive.steps) < 0.3)) | set(range(50, 58))
    lost.discard(0)
    _, estimates, outcomes = run(drive, packets=lambda s: s not in lost)
    assert sorted(outcomes) == [s for s in range(drive.steps) if s not in lost]
    assert len(estimates) == drive.steps  # a pose at every frame, packet or not
    assert all(estimates[s].state is not TrackState.DROPPED for s in estimates)
    assert all(estimates[s].state is TrackState.COASTING for s in range(53, 58))
    assert all(position_error(estimates[s], drive.truth(s)) < 0.3 for s in range(10, 100))
    inside = [position_mahalanobis(estimates[s], drive.truth(s)) < 3.0 for s in range(100)]
    assert np.mean(inside) >= 0.95
    # the covariance grows through the 0.8 s burst of losses and shrinks at the next fix
    trace = [np.trace(estimates[s].covariance) for s in range(49, 59)]
    assert np.all(np.diff(trace[:-1]) > 0) and trace[-1] < trace[-2]


def test_late_packets_are_inserted_at_their_own_step():
    drive = make_drive(seed=6, steps=80)
    rng = np.random.default_rng(60)
    delay = rng.integers(0, 4, drive.steps)  # 0 to 3 steps: packets overtake each other
    delay[0] = 0

    def arrival(step):
        return min(step + int(delay[step]), drive.steps - 1)

    in_order, ordered, ordered_outcomes = run(drive)
    late, estimates, outcomes = run(drive, arrival=arrival)
    overtaken = [k for k in range(1, 75) if any(arrival(j) < arrival(k) for j in range(k + 1, 80))]
    assert overtaken  # some packets did arrive after newer ones
    assert outcomes == ordered_outcomes  # the same fixes accepted (and none too late)
    assert PacketOutcome.TOO_LATE not in outcomes.values()
    # Once every packet is in, the two graphs hold the same factors: same poses.
    for step in range(50, 80):
        a, b = in_order.predict(MATE, step), late.predict(MATE, step)
        np.testing.assert_allclose(a[0], b[0], atol=2e-3)
        np.testing.assert_allclose(a[1], b[1], rtol=0.05, atol=1e-6)
    # Until a frame's own packet arrives, the frame is a prediction, a little less sure.
    assert all(position_error(estimates[s], drive.truth(s)) < 0.3 for s in range(10, 80))
    waiting = [s for s in range(10, 80) if arrival(s) > s]
    assert all(
        np.trace(estimates[s].covariance) >= np.trace(ordered[s].covariance) for s in waiting
    )


def test_a_new_track_survives_the_packets_latency():
    drive = make_drive(seed=17, steps=40)
    # Every packet arrives two frames after its capture, and the first packet has a fix:
    # the track's first frames are guesses (no speed known yet), and it still confirms.
    _, estimates, outcomes = run(drive, arrival=lambda s: min(s + 2, 39))
    assert outcomes[0] is PacketOutcome.STARTED
    assert all(e.state is not TrackState.DROPPED for e in estimates.values())
    assert estimates[39].state is TrackState.CONFIRMED
    # A teammate whose packets came before its first fix is carried by its own speed.
    _, known, _ = run(drive, fixes=lambda s: s >= 5, arrival=lambda s: min(s + 2, 39))
    assert min(known) == 7 and min(estimates) == 2  # each frame is 0.2 s ahead of its packet
    assert np.trace(known[7].covariance) < 0.1 * np.trace(estimates[2].covariance)


def test_a_packet_older_than_the_window_is_too_late():
    drive = make_drive(seed=7, steps=60)
    conf = TrackerConfig()
    tracker, _, _ = run(drive, packets=lambda s: s not in (20, 55))
    assert 20 < 59 - conf.window_steps
    outcome = tracker.receive(MATE, 20, drive.mate_odometry[20], drive.fixes[20])
    assert outcome is PacketOutcome.TOO_LATE
    outcome = tracker.receive(MATE, 55, drive.mate_odometry[55], drive.fixes[55])
    assert outcome is PacketOutcome.ACCEPTED
    ahead = Odometry(0, 60, drive.mate_odometry[59].pose, drive.mate_odometry[59].covariance)
    assert tracker.receive(MATE, 60, ahead) is PacketOutcome.NO_EGO_ODOMETRY


def test_a_packet_without_odometry_is_carried_by_a_guess():
    drive = make_drive(seed=8, steps=40)
    tracker = Tracker()
    for step in range(40):
        tracker.ego_odometry(drive.ego_odometry[step])
        odometry = None if 20 <= step < 25 else drive.mate_odometry[step]
        tracker.receive(MATE, step, odometry, drive.fixes[step] if step < 20 else None)
        (estimate,) = tracker.frame(step)
        if 20 <= step < 25:  # the guess (held twist) keeps the truth inside 3 sigma
            assert position_mahalanobis(estimate, drive.truth(step)) < 3.0
    assert estimate.state is TrackState.COASTING


def test_links_take_the_odometers_noise_model():
    from nope.tracking.motion import odometry_covariance

    start, end = make_drive(seed=18, steps=12).mate_odometry[1:12:10]
    motion, covariance = start.increment(end)  # 1 s: the contract's covariance
    spread = odometry_covariance(motion, 1.0, NOISE, bias_horizon_s=1.0)
    np.testing.assert_allclose(spread, covariance, rtol=1e-9, atol=1e-15)
    # a shorter link carries the constant errors' share spread over the horizon
    one_step = odometry_covariance(motion / 10, 0.1, NOISE, bias_horizon_s=1.0)
    white = odometry_covariance(motion / 10, 0.1, replace(NOISE, wheel_scale_sigma=0.0), 0.1)
    assert one_step[0, 0] > 5 * white[0, 0]  # the scale error dominates along the track


# Ending


def test_a_teammate_that_leaves_ends_its_track():
    drive = make_drive(seed=9, steps=40)
    tracker, _, _ = run(drive, steps=30)
    tracker.leave(MATE)
    tracker.ego_odometry(drive.ego_odometry[30])
    assert tracker.receive(MATE, 30, drive.mate_odometry[30]) is PacketOutcome.NO_TRACK
    (last,) = tracker.frame(30)
    assert last.state is TrackState.DROPPED and last.drop_reason is DropReason.LEFT
    assert tracker.teammates == []
    tracker.ego_odometry(drive.ego_odometry[31])
    assert tracker.frame(31) == []
    assert tracker.predict(MATE, 31) is None


def test_one_teammates_estimate_leaves_the_others_frame_alone():
    """estimate(A) reports A alone: B's fix of this frame is still reported by frame()."""
    drive = make_drive(seed=9, steps=20)
    tracker, _, _ = run(drive, steps=10)
    tracker.ego_odometry(drive.ego_odometry[10])
    for teammate in ("a", MATE):
        tracker.receive(teammate, 10, drive.mate_odometry[10], drive.fixes[10])
    a = tracker.estimate("a", 10)
    assert a.teammate == "a" and a.fix_accepted
    by_name = {e.teammate: e for e in tracker.frame(10)}
    assert by_name[MATE].fix_accepted and by_name["a"].fix_accepted is None  # reported once
    assert tracker.estimate("nobody", 10) is None


def test_a_silent_teammate_ends_its_track():
    drive = make_drive(seed=10, steps=60)
    _, estimates, _ = run(drive, packets=lambda s: s < 20)  # it drove out of radio range
    dropped = [s for s, e in estimates.items() if e.state is TrackState.DROPPED]
    assert len(dropped) == 1
    last = estimates[dropped[0]]
    assert last.drop_reason in (DropReason.SILENT, DropReason.UNCERTAIN)
    assert dropped[0] <= 19 + TrackerConfig().steps(TrackerConfig().max_packet_gap_s) + 1
    assert max(estimates) == dropped[0]  # no estimate after the end


def test_an_uncertain_track_ends():
    drive = make_drive(seed=11, steps=60)
    # odometers ten times worse than the world's: a coasting track soon knows nothing
    poor = OdometryNoise(wheel_scale_sigma=0.1, gyro_bias_sigma_deg_s=2.0)
    _, estimates, _ = run(
        drive, Tracker(TrackerConfig(odometry_noise=poor)), fixes=lambda s: s < 10
    )
    ends = [e for e in estimates.values() if e.state is TrackState.DROPPED]
    assert [e.drop_reason for e in ends] == [DropReason.UNCERTAIN]


def test_an_unconfirmed_track_ends():
    drive = make_drive(seed=12, steps=30)
    _, estimates, _ = run(drive, fixes=lambda s: s == 0)
    timeout = TrackerConfig().steps(TrackerConfig().tentative_timeout_s)
    assert all(estimates[s].state is TrackState.TENTATIVE for s in range(timeout + 1))
    assert estimates[timeout + 1].drop_reason is DropReason.UNCONFIRMED


# Odometry references


def test_a_change_of_odometry_reference_keeps_the_track():
    drive = make_drive(seed=13, steps=80)
    rng = np.random.default_rng(130)
    # Both vehicles re-anchor their odometry at step 40 (the ego's reading of step 40 is
    # then the identity); the teammate's packet of that step is lost.
    ego = drive.ego_odometry[:40] + dead_reckon(drive.ego, rng, reference=40)[40:]
    mate = drive.mate_odometry[:40] + dead_reckon(drive.mate, rng, reference=40)[40:]
    drive = replace(drive, ego_odometry=ego, mate_odometry=mate)
    _, estimates, outcomes = run(drive, packets=lambda s: s != 40, fixes=lambda s: s < 35)
    assert outcomes[41] is PacketOutcome.NO_FIX
    for s in range(38, 80):
        assert estimates[s].state is TrackState.COASTING
        assert position_mahalanobis(estimates[s], drive.truth(s)) < 3.0


# Prediction and prior-guided matching


def test_predict_carries_the_newest_pose_forward():
    drive = make_drive(seed=14, steps=30)
    tracker, estimates, _ = run(drive, steps=20)
    assert tracker.predict("nobody", 19) is None
    pose, covariance = tracker.predict(MATE, 19)
    np.testing.assert_allclose(pose, estimates[19].pose)
    tracker.ego_odometry(drive.ego_odometry[20])
    guessed = tracker.predict(MATE, 20)  # no packet yet: the teammate's last twist held
    measured = tracker.predict(MATE, 20, drive.mate_odometry[20])  # with its odometry
    assert position_error(guessed[0], drive.truth(20)) < 0.3
    assert position_error(measured[0], drive.truth(20)) < 0.3
    assert np.trace(measured[1]) < np.trace(guessed[1])
    assert np.trace(covariance) < np.trace(measured[1])
    assert tracker.predict(MATE, 21) is None  # no ego odometry of that step yet


def test_predicting_a_step_before_receiving_it_changes_nothing():
    # The ego predicts every packet's step before the packet goes in (prior-guided
    # matching), and may predict a step whose packet is late or lost. The track carries
    # its pose once for a prediction and the packet that follows it; the predictions
    # must change nothing, whatever came in between.
    drive = make_drive(seed=21, steps=60)
    plain, predicting = Tracker(), Tracker()
    # Packets 4, 11, 18, ... arrive 3 steps late; the two after each carry no odometry
    # (the track guesses their motion); every 11th step a packet comes again, with a fix,
    # for a step the track has; a step's own packet has no fix every fifth step.
    late = {k + 3: k for k in range(drive.steps) if k % 7 == 4}  # arrival -> capture
    for step in range(drive.steps):
        for tracker in (plain, predicting):
            tracker.ego_odometry(drive.ego_odometry[step])
        # by the teammate's odometry of the step, or by a guess without it
        predicting.predict(MATE, step, drive.mate_odometry[step] if step % 2 else None)
        captured = [late[step]] if step in late else []
        if step % 11 == 10:
            captured.append(step - 2)
        if step % 7 != 4:
            captured.append(step)
        for k in captured:
            fix = drive.fixes[k] if k % 5 or k != step else None
            odometry = None if k % 7 in (5, 6) else drive.mate_odometry[k]
            outcomes = [tracker.receive(MATE, k, odometry, fix) for tracker in (plain, predicting)]
            assert outcomes[0] is outcomes[1]
        frames = plain.frame(step), predicting.frame(step)
        assert len(frames[0]) == len(frames[1])
        for a, b in zip(*frames):
            np.testing.assert_array_equal(a.pose, b.pose)
            np.testing.assert_array_equal(a.covariance, b.covariance)
            assert a.state is b.state
    assert plain.state(MATE) is TrackState.CONFIRMED


def test_the_largest_eigenvalue_in_closed_form():
    from nope.tracking.track import largest_eigenvalue_2x2

    rng = np.random.default_rng(3)
    for _ in range(200):
        root = rng.normal(size=(2, 2)) * rng.uniform(0.01, 10.0)
        matrix = root @ root.T
        assert largest_eigenvalue_2x2(matrix) == pytest.approx(
            np.linalg.eigvalsh(matrix).max(), rel=1e-9, abs=1e-12
        )


def point_noise(points):
    from nope.geometry import PointNoise

    return PointNoise.of(points)


def test_gating_keeps_a_true_correspondence_and_refuses_a_look_alike():
    mate_pose = np.array([20.0, 3.0, 0.2])  # the teammate in the ego frame
    world = np.array([[30.0, 5.0, 0.5], [35.0, -4.0, 0.8]])  # objects, in the ego frame
    ego_points = world[:1]  # the ego sees the first object only
    c, s = np.cos(mate_pose[2]), np.sin(mate_pose[2])
    offset = world[:, :2] - mate_pose[:2]  # the objects seen from the teammate
    mate_points = np.c_[offset @ np.array([[c, -s], [s, c]]), world[:, 2]]
    look_alike = mate_points[0] + np.array([0.0, 10.0, 0.0])  # the same kind of object, 10 m on
    mate_points = np.vstack([mate_points, look_alike])
    predicted = mate_pose + np.array([0.3, -0.2, np.radians(0.5)])  # a prediction, a bit off
    covariance = np.diag([0.3**2, 0.3**2, np.radians(1.0) ** 2])
    ego_noise, mate_noise = point_noise(ego_points), point_noise(mate_points)
    mask = gate_correspondences(
        ego_points, mate_points, predicted, covariance, ego_noise, mate_noise
    )
    assert mask.shape == (1, 3)
    assert mask.tolist() == [[True, False, False]]  # the one shared object, nothing else
    # The gate is the prediction's: with a pose known only to 20 m, the look-alike passes.
    vague = np.diag([20.0**2, 20.0**2, np.radians(1.0) ** 2])
    assert gate_correspondences(ego_points, mate_points, predicted, vague, ego_noise, mate_noise)[
        0, 2
    ]


def test_the_gate_distance_is_each_pairs_own_mahalanobis_distance():
    from nope.tracking.fixes import residual_jacobians
    from nope.tracking.gating import correspondence_mahalanobis2

    rng = np.random.default_rng(4)
    ego_points, mate_points = rng.normal(0, 20, (6, 3)), rng.normal(0, 20, (5, 3))
    pose = np.array([12.0, -3.0, 0.4])
    root = rng.normal(size=(3, 3)) * 0.3
    covariance = root @ root.T
    ego_noise, mate_noise = point_noise(ego_points), point_noise(mate_points)
    got = correspondence_mahalanobis2(
        ego_points, mate_points, pose, covariance, ego_noise, mate_noise
    )
    c, s = np.cos(pose[2]), np.sin(pose[2])
    rotation = np.array([[c, -s], [s, c]])
    for i, e in enumerate(ego_points):
        for j, m in enumerate(mate_points):
            residual = rotation @ m[:2] + pose[:2] - e[:2]
            jacobian = residual_jacobians(m[None], pose)[0]
            total = (
                ego_noise.covariance()[i, :2, :2]
                + rotation @ mate_noise.covariance()[j, :2, :2] @ rotation.T
                + jacobian @ covariance @ jacobian.T
            )
            expected = residual @ np.linalg.solve(total, residual)
            assert got[i, j] == pytest.approx(expected, rel=1e-9)


def test_a_guided_fix_pulls_the_prediction_toward_the_objects_it_allows():
    mate_pose = np.array([20.0, 3.0, 0.2])  # the truth
    world = np.array([[30.0, 5.0, 0.5], [35.0, -4.0, 0.8]])  # two shared objects (ego frame)
    c, s = np.cos(mate_pose[2]), np.sin(mate_pose[2])
    mate_points = np.c_[(world[:, :2] - mate_pose[:2]) @ np.array([[c, -s], [s, c]]), world[:, 2]]
    predicted = mate_pose + np.array([0.6, -0.4, np.radians(1.0)])  # a coasting track, off
    covariance = np.diag([0.5**2, 0.5**2, np.radians(2.0) ** 2])
    probs = np.eye(2) * 0.5
    noise = point_noise(world), point_noise(mate_points)
    pose, fix_cov, pairs = guided_fix(
        world, mate_points, predicted, covariance, *noise, probs, 0.01
    )
    assert pairs == 2  # two objects fix the whole pose: it lands on the truth
    assert position_error(pose, mate_pose) < 0.05 and abs(pose[2] - mate_pose[2]) < 1e-3
    assert np.linalg.eigvalsh(fix_cov).max() < 3.0**2  # the points' noise at 30 m, no more
    # One object alone leaves a direction free: the fix is certain across it, not along it.
    pose, fix_cov, pairs = guided_fix(
        world[:1], mate_points[:1], predicted, covariance, point_noise(world[:1]),
        point_noise(mate_points[:1]), probs[:1, :1], 0.01,
    )  # fmt: skip
    assert pairs == 1
    moved = (
        pose[:2]
        + np.array([[np.cos(pose[2]), -np.sin(pose[2])], [np.sin(pose[2]), np.cos(pose[2])]])
        @ mate_points[0, :2]
    )
    np.testing.assert_allclose(moved, world[0, :2], atol=0.05)  # it puts the object in place
    assert np.linalg.eigvalsh(fix_cov).max() > 10.0**2  # and leaves the rest to the graph
    # Below the match probability, or outside the gate, there is no fix.
    assert guided_fix(world, mate_points, predicted, covariance, *noise, probs, 0.6) is None
    far = predicted + np.array([10.0, 0.0, 0.0])
    assert guided_fix(world, mate_points, far, covariance, *noise, probs, 0.01) is None


def test_fix_covariance_matches_the_spread_of_the_matchers_fits():
    from nope.geometry import PointNoise, ransac_pose

    rng = np.random.default_rng(15)
    truth = np.array([18.0, -2.0, 0.3])
    ego_points = np.c_[rng.uniform(8, 40, 5), rng.uniform(-10, 10, 5), rng.uniform(0, 2, 5)]
    c, s = np.cos(truth[2]), np.sin(truth[2])
    shifted = ego_points[:, :2] - truth[:2]
    mate_points = np.c_[
        c * shifted[:, 0] + s * shifted[:, 1], -s * shifted[:, 0] + c * shifted[:, 1]
    ]
    mate_points = np.c_[mate_points, ego_points[:, 2]]
    ego_cov, mate_cov = (
        PointNoise.of(ego_points).covariance(),
        PointNoise.of(mate_points).covariance(),
    )
    predicted = fix_covariance(ego_points, mate_points, truth, ego_cov, mate_cov)
    errors = []
    for _ in range(200):
        noisy_ego = ego_points + np.array(
            [rng.multivariate_normal(np.zeros(3), c) for c in ego_cov]
        )
        noisy_mate = mate_points + np.array(
            [rng.multivariate_normal(np.zeros(3), c) for c in mate_cov]
        )
        fit = ransac_pose(noisy_mate, noisy_ego)
        if fit.num_inliers < 5:  # the matcher's 99 % gate dropped a true match
            continue
        planar = se2_from_pose(fit.pose)
        errors.append(np.r_[planar[:2] - truth[:2], wrap_angle(planar[2] - truth[2])])
    errors = np.array(errors)
    assert len(errors) > 150
    nees = np.mean([e @ np.linalg.solve(predicted, e) for e in errors])
    assert 2.4 < nees < 3.6  # 3 on average when the covariance is right
    with pytest.raises(ValueError, match="2 inliers"):
        fix_covariance(ego_points[:1], mate_points[:1], truth, ego_cov[:1], mate_cov[:1])


def test_settings_are_checked():
    with pytest.raises(ValueError, match="robust_loss"):
        TrackerConfig(robust_loss="tukey")
    with pytest.raises(ValueError, match="window_s"):
        TrackerConfig(window_s=0)
    tracker = Tracker()
    drive = make_drive(seed=16, steps=3)
    tracker.ego_odometry(drive.ego_odometry[1])
    with pytest.raises(ValueError, match="steps must increase"):
        tracker.ego_odometry(drive.ego_odometry[0])
    with pytest.raises(ValueError, match="no ego odometry"):
        tracker.frame(2)
    with pytest.raises(ValueError, match="carries odometry of step"):
        tracker.receive(MATE, 1, drive.mate_odometry[0], drive.fixes[1])
