import numpy as np
import pytest

from nope.dataset import Dataset
from nope.pose import transform_points
from v2x.world import World, WorldConfig
from v2x.world.sensor import occluded_fraction, segments_blocked
from v2x.world.town import CLASS_ID


@pytest.fixture(scope="module")
def world():
    w = World(seed=5)
    w.step(30)
    return w


def observations(world, steps=6):
    out = []
    for _ in range(steps):
        out += [world.observe(v) for v in range(world.num_connected)]
        world.step(10)
    return out


def test_camera_intrinsics_match_the_configured_view():
    config = WorldConfig()
    world = World(config, seed=1)
    k = world.camera.K
    assert (world.camera.width, world.camera.height) == (1280, 720)
    assert 2 * np.degrees(np.arctan(k[0, 2] / k[0, 0])) == pytest.approx(config.hfov_deg)
    # a point straight ahead at camera height lands on the principal point
    assert world.camera.project(np.array([10.0, 0.0, config.camera_height_m])) == pytest.approx(
        [640, 360]
    )
    # +y is left in the vehicle frame, so it lands left of the image centre
    assert world.camera.project(np.array([10.0, 2.0, config.camera_height_m]))[0] < 640


def test_true_correspondences_land_on_each_other_under_the_relative_pose(small_dataset):
    errors, bounds = [], []
    for pair_index, pair in enumerate(Dataset(small_dataset, "train")):
        if pair_index > 150:
            break
        shard, local = Dataset(small_dataset, "train").locate(pair_index)
        arrays = Dataset(small_dataset, "train").shard(shard).arrays
        ego_view, mate_view = arrays["pair_views"][local]
        rows = [
            slice(arrays["view_offsets"][v], arrays["view_offsets"][v + 1])
            for v in (ego_view, mate_view)
        ]
        truth = [arrays["true_positions"][r] for r in rows]
        for i, j in pair.correspondences():
            moved_true = transform_points(pair.relative_pose, truth[1][j][None])[0]
            assert np.linalg.norm(moved_true - truth[0][i]) < 1e-3  # exact frames
            moved = transform_points(pair.relative_pose, pair.mate.positions[j][None])[0]
            errors.append(np.linalg.norm(moved - pair.ego.positions[i]))
            ranges = np.linalg.norm(truth[0][i]), np.linalg.norm(truth[1][j])
            bounds.append(4 * np.hypot(0.05 * ranges[0], 0.05 * ranges[1]) + 0.3)
    assert len(errors) > 50
    # the estimated positions agree within the noise model (5 % of range along the ray)
    assert np.mean(np.array(errors) <= np.array(bounds)) > 0.99
    assert np.median(errors) > 0.05  # and the noise is really there


def test_objects_behind_buildings_are_never_observed(world):
    town = world.town
    seen = 0
    for obs in observations(world):
        xy = obs.pose[:2]
        yaw = 2 * np.arctan2(obs.pose[6], obs.pose[3])
        rotation = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        for p in obs.true_positions[obs.object_ids >= 0]:
            target = xy + rotation @ p[:2]
            # independent check: walk the line of sight in 10 cm steps
            t = np.linspace(0, 1, int(np.linalg.norm(target - xy) / 0.1) + 2)[1:-1]
            line = xy + t[:, None] * (target - xy)
            assert not town.inside_building(line).any()
            seen += 1
    assert seen > 200


def test_segment_test_against_a_box():
    box = np.array([[10.0, -5.0, 20.0, 5.0, 30.0]])
    starts = np.array([0.0, 0.0])
    ends = np.array([[30.0, 0.0], [5.0, 0.0], [30.0, 20.0], [15.0, 0.0]])
    assert segments_blocked(starts, ends, box).tolist() == [True, False, False, True]
    # a segment along an axis (no x extent), and boxes behind the start
    assert segments_blocked(np.array([15.0, -20.0]), np.array([[15.0, 20.0]]), box).tolist() == [
        True
    ]
    assert not segments_blocked(np.array([25.0, 0.0]), np.array([[40.0, 0.0]]), box).any()


def test_occlusion_counts_the_grid_points_nearer_boxes_cover():
    boxes = np.array(
        [
            [0.0, 0.0, 10.0, 10.0],  # far, half behind the near box's left edge at u = 5
            [5.0, -5.0, 20.0, 20.0],  # near
            [30.0, 0.0, 40.0, 10.0],  # far, beside it
            [6.0, 0.0, 8.0, 10.0],  # inside the near box's image, but only 0.2 m behind it
        ]
    )
    distance = np.array([30.0, 10.0, 30.0, 10.2])
    # grid columns at u = 1, 3, 5, 7, 9: the last three lie in the near box (5 <= u <= 20)
    assert occluded_fraction(boxes, distance).tolist() == [0.6, 0.0, 0.0, 0.0]
    assert occluded_fraction(np.zeros((0, 4)), np.zeros(0)).shape == (0,)


def test_frustum_and_range(world):
    config = world.config
    for obs in observations(world, steps=2):
        p = obs.true_positions[obs.object_ids >= 0]
        assert (p[:, 0] > 0).all()
        bearing = np.degrees(np.abs(np.arctan2(p[:, 1], p[:, 0])))
        assert (bearing <= config.hfov_deg / 2 + 1e-6).all()
        assert (np.linalg.norm(p[:, :2], axis=1) <= config.max_range_m + 1e-6).all()
        assert world.vehicle_object_id(obs.vehicle) not in obs.object_ids


def test_depth_error_lies_along_the_ray_and_grows_with_range(world):
    radial, across, ranges = [], [], []
    for obs in observations(world):
        real = obs.object_ids >= 0
        ray = obs.true_positions[real] - [0, 0, world.config.camera_height_m]
        est = obs.graph.positions[real] - [0, 0, world.config.camera_height_m]
        r = np.linalg.norm(ray, axis=1)
        unit = ray / r[:, None]
        error = est - ray
        along = (error * unit).sum(axis=1)
        radial.append(along / r)
        across.append(np.linalg.norm(error - along[:, None] * unit, axis=1) / r)
        ranges.append(r)
    radial, across = np.concatenate(radial), np.concatenate(across)
    assert np.std(radial) == pytest.approx(0.05, rel=0.15)  # 5 % of range along the ray
    assert np.median(across) < 0.2 * np.median(np.abs(radial))  # small bearing error


def test_detector_misses_more_far_away_and_reports_false_positives():
    config = WorldConfig(false_positives_per_frame=2.0)
    world = World(config, seed=9)
    world.step(20)
    from v2x.world.sensor import visible_objects

    near_total = near_hit = far_total = far_hit = fps = 0
    for _ in range(5):
        for v in range(world.num_connected):
            xy, _ = world.vehicle_state(v)
            index, _, _ = visible_objects(
                world.objects(),
                world.vehicle_frame(v),
                world.camera,
                config,
                world.town.buildings,
                world.vehicle_object_id(v),
            )
            obs = world.observe(v)
            distance = np.linalg.norm(world.objects().centres[index, :2] - xy, axis=1)
            seen = np.isin(world.objects().ids[index], obs.object_ids)
            near_total += (distance < 25).sum()
            near_hit += seen[distance < 25].sum()
            far_total += (distance > 60).sum()
            far_hit += seen[distance > 60].sum()
            fps += (obs.object_ids < 0).sum()
        world.step(10)
    assert near_hit / near_total > 0.85
    assert far_hit / far_total < near_hit / near_total - 0.15
    assert fps / (5 * world.num_connected) == pytest.approx(2.0, rel=0.3)


def test_features_are_unit_and_look_alikes_are_alike(world):
    obs = [o for o in observations(world, steps=3) if o.graph.num_nodes > 1]
    feats = np.concatenate([o.graph.features for o in obs])
    assert np.allclose(np.linalg.norm(feats, axis=1), 1, atol=1e-5)
    groups = np.concatenate([o.groups for o in obs])
    ids = np.concatenate([o.object_ids for o in obs])
    classes = np.concatenate([o.graph.class_ids for o in obs])
    sim = feats @ feats.T
    same_group = (groups[:, None] == groups[None]) & (ids[:, None] != ids[None])
    signs = classes == CLASS_ID["traffic_sign"]
    other = (groups[:, None] != groups[None]) & (classes[:, None] == classes[None])
    # two different signs of one type look more alike than signs of different types
    assert sim[same_group & signs[:, None]].mean() > sim[other & signs[:, None]].mean() + 0.1


def test_appearance_depends_on_the_viewing_side(world):
    encoder = world.encoder
    car = CLASS_ID["car"]
    weights = encoder.aspect_weights(np.array([np.pi, np.pi / 2, 0.0]), np.array([car] * 3))
    assert weights.argmax(axis=1).tolist() == [0, 1, 2]  # front, side, back
    pole = encoder.aspect_weights(np.array([np.pi, 0.0]), np.array([CLASS_ID["pole"]] * 2))
    assert np.abs(pole[0] - pole[1]).max() < 0.2  # poles look the same from all sides


def test_same_seed_same_world_and_steps_are_deterministic():
    a, b = World(seed=3), World(seed=3)
    a.step(25)
    b.step(25)
    oa, ob = a.observe(2), b.observe(2)
    assert np.array_equal(oa.graph.positions, ob.graph.positions)
    assert np.array_equal(oa.graph.features, ob.graph.features)
    assert not np.array_equal(World(seed=4).town.road_x, a.town.road_x)


def test_traffic_moves_along_roads():
    world = World(seed=2)
    before = world.traffic.poses()[0].copy()
    world.step(10)
    after = world.traffic.poses()[0]
    moved = np.linalg.norm(after - before, axis=1)
    cars = world.traffic.classes == CLASS_ID["car"]
    assert np.median(moved[cars]) == pytest.approx(11, abs=3.5)  # about 11 m/s for 1 s
    assert not world.town.inside_building(after).any()
