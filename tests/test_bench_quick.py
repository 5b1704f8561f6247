"""Smoke tests of the figure benchmarks: each runs in --quick mode in-process on a tiny
dataset and an untrained checkpoint, and must write a well-formed JSON and non-empty PNGs."""

import json
import math

import cv2
import numpy as np
import pytest
import torch

import codec
from bench import (
    ceiling,
    codec_bench,
    emulation_sweep,
    inference,
    packet_size,
    rate_distortion,
    tau_figure,
    tracking,
    tracking_ceiling,
)
from nope.dataset import Dataset
from v2x.over_codec import codebook_to_state, fit_codebook

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def checkpoint(small_dataset, tmp_path_factory):
    """An untrained NOPE({"dim": 128}) carrying a PCA codebook of the training features."""
    book = fit_codebook(Dataset(small_dataset, "train"))
    path = tmp_path_factory.mktemp("ckpt") / "untrained.pt"
    return inference.untrained_checkpoint(path, extras={"codebook": codebook_to_state(book)})


def read(path):
    assert path.is_file(), path
    return json.loads(path.read_text())


def assert_png(path):
    assert path.is_file(), path
    data = path.read_bytes()
    assert len(data) > 1000 and data.startswith(PNG_MAGIC)


def number(value, allow_none=False):
    if value is None:
        return allow_none
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def test_packet_size(tmp_path):
    assert packet_size.main(["--out", str(tmp_path), "--quick"]) == 0
    result = read(tmp_path / "packet_size.json")
    assert_png(tmp_path / "packet_size.png")
    assert result["frames"] == 2 and result["image_size"] == [1280, 720]
    sizes = {name: row["bytes_mean"] for name, row in result["sizes"].items()}
    for row in result["rows"]:
        assert number(row["bytes_mean"]) and row["bytes_mean"] > 0
        assert row["transmission_ms"] == pytest.approx(row["bytes_mean"] * 8 / 7.2e6 * 1e3)
        assert row["teammates_at_10hz"] == math.floor(7.2e6 / (8 * row["bytes_mean"] * 10))
        assert row["bytes_min"] <= row["bytes_mean"] <= row["bytes_max"]
    assert set(result["quantizers"]) == set(codec.QUANTIZERS)  # pca and pq included
    assert sizes["image_raw"] > sizes["image_png"] and sizes["image_raw"] > sizes["image_jpeg90"]
    assert sizes["image_jpeg90"] > sizes["graph_int8"]
    chain = ["graph_float32", "graph_float16", "graph_int8", "graph_int4", "graph_sign"]
    assert all(sizes[a] > sizes[b] for a, b in zip(chain, chain[1:]))
    assert sizes["graph_int4"] > sizes["graph_pq"] > sizes["graph_sign"]  # 192 > 48 > 48 B
    assert sizes["superglue_keypoints"] == 2048 * (2 + 1 + 256) * 4
    assert sizes["covisnet_tokens"] == 128 * 24 * 2
    assert sizes["covisnet_paper"] == 750_000 and sizes["nope_paper"] == 27_000


def test_rate_distortion(tmp_path, small_dataset, checkpoint):
    argv = ["--out", str(tmp_path), "--quick", "--threads", "1"]
    argv += ["--data", str(small_dataset), "--checkpoint", str(checkpoint), "--max-pairs", "10"]
    assert rate_distortion.main(argv) == 0
    result = read(tmp_path / "rate_distortion.json")
    assert_png(tmp_path / "rate_distortion.png")
    budgets = result["budgets"]
    assert budgets == sorted(budgets) and budgets[0] == 256 and budgets[-1] == 65536
    expected = set(codec.QUANTIZERS) | {"auto", "auto+signed"}
    assert set(result["curves"]) | set(result["skipped_curves"]) == expected
    assert {"float32", "float16", "int8", "int4", "sign", "pca", "pq"} <= set(result["curves"])
    assert result["pq_subvectors"] == 48
    reference = result["reference"]
    assert reference["quantizer"] == "float32" and reference["budget"] is None
    for name, points in result["curves"].items():
        assert [p["budget"] for p in points] == budgets
        sent = [p for p in points if "error" not in p]
        assert sent, name
        for p in sent:
            assert p["bytes_mean"] <= p["budget"] and p["bytes_max"] <= p["budget"]
            assert 0 <= p["nodes_kept"] <= 1
            for key in ("f1", "f1_e2e", "overlap_accuracy", "overlap_accuracy_e2e"):
                assert number(p[key]) and 0 <= p[key] <= 1, (name, key)
            assert p["f1_e2e"] <= p["f1"] + 1e-9  # a dropped true match is a miss end to end
            assert number(p["pe_median_m"], allow_none=True)
            if name == "float32":
                assert p["bytes_mean"] <= reference["bytes_mean"]
        for a, b in zip(sent, sent[1:]):  # more budget: never smaller packets, fewer nodes
            assert b["bytes_mean"] >= a["bytes_mean"] and b["nodes_kept"] >= a["nodes_kept"]
    assert result["target_f1"] == pytest.approx(0.99 * reference["f1_e2e"])
    assert result["smallest_budget"] is None or result["smallest_budget"] in budgets
    assert set(result["smallest_budget_per_curve"]) == set(result["curves"])


def test_inference(tmp_path, checkpoint, small_dataset):
    argv = ["--out", str(tmp_path), "--quick", "--threads", "1", "--checkpoint", str(checkpoint)]
    assert inference.main([*argv, "--data", str(small_dataset)]) == 0
    result = read(tmp_path / "inference.json")
    real = result["real_pairs"]
    assert real["pairs"] == min(20, len(Dataset(small_dataset, "test")))
    assert real["pairs_per_s"] == pytest.approx(1e3 / real["predict_ms"])
    assert number(real["network_ms"]) and real["network_ms"] > 0
    assert number(real["geometric_matcher_ms"]) and real["geometric_matcher_ms"] > 0
    assert inference.main([*argv, "--data", str(tmp_path / "missing")]) == 2
    assert_png(tmp_path / "inference.png")
    assert result["threads"] == 1 and result["sizes"] == [10, 40]
    for op in ("match", "predict"):
        for mode in ("single", "batched"):
            for n in result["sizes"]:
                value = result["pairs_per_s"][op][mode][str(n)]
                assert number(value) and value > 0
        assert set(result["verdict"][op]) >= {"single_ok", "batched_ok"}
    assert result["targets"] == {
        "single_pairs_per_s": 200.0,
        "batched_pairs_per_s": 2000.0,
        "max_nodes": 40,
    }
    # the compute bound: matrix-product FLOPs grow about 4x from d = 128 to d = 256
    bound, peak = result["compute_bound"], result["peak_gflops"]
    assert set(bound) == {"128", "256"} and peak > 0
    for b in bound.values():
        assert 0 < b["encoder_mflop"] < b["high_level_mflop"] and b["pose_mflop"] > 0
        assert b["max_high_level_pairs_per_s"] == pytest.approx(peak * 1e3 / b["high_level_mflop"])
    assert 2.5 < bound["256"]["high_level_mflop"] / bound["128"]["high_level_mflop"] < 5
    # the same products, replayed alone, carry the FLOPs the bound counts
    alone = result["products_alone"]
    assert alone["mflop_per_pair"] == pytest.approx(bound["128"]["high_level_mflop"], rel=1e-6)
    assert alone["pairs_per_s"] == pytest.approx(8 / alone["ms_per_batch"] * 1e3)
    assert alone["share_of_peak"] == pytest.approx(alone["gflops"] / peak)


def test_record_products_sees_every_matrix_product_with_its_layout():
    import torch

    from bench.matrix_products import record_products

    layer, x = torch.nn.Linear(8, 4), torch.randn(3, 5, 8)
    with torch.inference_mode():
        recorded = record_products(lambda: layer(x) @ torch.randn(4, 2).T.T)
    names = [op.overloadpacket.__name__ for op, _ in recorded]
    assert names == ["linear", "matmul"]
    assert recorded[0][1][0] == (torch.Size([3, 5, 8]), (40, 8, 1))
    assert recorded[1][1][1][0] == torch.Size([4, 2])


def test_synthetic_pairs_share_objects():
    rng = np.random.default_rng(0)
    ego, mate = inference.synthetic_pair(rng, 20, 384)
    assert ego.num_nodes == mate.num_nodes == 20 and len(ego.edges) > 0
    assert (ego.positions[:, 0] > 0).all() and (ego.positions[:, 0] <= 80).all()
    similar = (ego.features @ mate.features.T).max(axis=1)
    assert (similar > 0.8).sum() == 10  # half the objects are seen by both


def test_tau_figure_computed_and_from_metrics(tmp_path, small_dataset, checkpoint):
    argv = ["--out", str(tmp_path / "a"), "--quick", "--threads", "1"]
    argv += ["--data", str(small_dataset), "--checkpoint", str(checkpoint), "--max-pairs", "10"]
    assert tau_figure.main(argv) == 0
    result = read(tmp_path / "a" / "tau_figure.json")
    assert_png(tmp_path / "a" / "tau_figure.png")
    taus = [p["threshold"] for p in result["sweep"]]
    assert taus == sorted(taus) and len(taus) >= 10 and 0 < taus[0] and taus[-1] < 1
    for p in result["sweep"]:
        assert 0 <= p["f1"] <= 1 and 0 <= p["overlap_accuracy"] <= 1
    assert result["best_f1"]["threshold"] in taus and result["model_threshold"] == 0.65
    assert result["pairs"] == 10

    metrics = tmp_path / "metrics.json"
    metrics.write_text(json.dumps({"pairs": 10, "threshold": 0.65, "tau_sweep": result["sweep"]}))
    assert tau_figure.main(["--out", str(tmp_path / "b"), "--metrics", str(metrics)]) == 0
    again = read(tmp_path / "b" / "tau_figure.json")
    assert_png(tmp_path / "b" / "tau_figure.png")
    assert again["best_f1"] == result["best_f1"] and again["sweep"] == result["sweep"]

    metrics.write_text(json.dumps({"pairs": 10}))
    assert tau_figure.main(["--out", str(tmp_path / "c"), "--metrics", str(metrics)]) == 2


def test_emulation_sweep(tmp_path, checkpoint):
    # one vehicle count and 2 s instead of --quick's 2 and 4 vehicles for 5 s: each run
    # spends most of its time starting processes, and the file must stay under 90 s
    argv = ["--out", str(tmp_path), "--quick", "--vehicles", "2", "--duration", "2"]
    assert emulation_sweep.main(argv + ["--checkpoint", str(checkpoint)]) == 0
    result = read(tmp_path / "emulation_sweep.json")
    assert_png(tmp_path / "emulation_sweep.png")
    rows = result["rows"]
    assert [(r["vehicles"], r["budget"]) for r in rows] == [(2, 16384), (2, "auto")]
    for r in rows:
        assert r["error"] is None
        assert 0 <= r["delivered_ratio"] <= 1 and r["offered_packets"] > 0
        assert number(r["latency_p99_ms"]) and number(r["aoi_p50_ms"])
        assert number(r["ego_pe_median_m"], allow_none=True)
        # F1 is undefined, hence None, exactly when no true correspondence arrived
        assert (r["ego_f1"] is None) == (r["ego_true_matches"] == 0)
        assert r["ego_f1"] is None or 0 <= r["ego_f1"] <= 1
        assert r["packet_bytes_mean"] <= (r["budget"] if r["budget"] != "auto" else 1e9)


def test_ceiling(tmp_path, small_dataset, checkpoint):
    argv = ["--out", str(tmp_path), "--quick", "--data", str(small_dataset)]
    assert ceiling.main(argv + ["--checkpoint", str(checkpoint)]) == 0
    result = read(tmp_path / "ceiling.json")
    assert_png(tmp_path / "ceiling.png")
    shares = result["share_of_overlapping_pairs_by_true_matches"]
    assert list(shares) == ["1", "2", "3", "4", "5", "6+"]
    assert sum(shares.values()) == pytest.approx(1.0)
    for row in result["oracle_pose_by_true_matches"].values():
        assert row["pairs"] > 0 and row["pe_median_m"] >= 0 and row["re_median_deg"] >= 0
    # the best threshold is never worse than rejecting every hard pair
    assert result["hard_pairs_best_accuracy"] >= result["hard_pairs_always_no_accuracy"]
    assert 0 <= result["overlap_accuracy_estimate"] <= 1
    evidence = result["covisibility_evidence_by_consistent_matches"]
    assert set(evidence) == {"3", "4"}
    for row in evidence.values():
        assert 0 <= row["overlapping"] <= row["pairs"]
        for key in ("auc_covisible_share", "auc_strongest_probability"):
            assert row[key] is None or 0 <= row[key] <= 1


def test_auc_known_values():
    labels = np.array([False, True, False, True])
    assert ceiling.auc(np.array([0.1, 0.9, 0.2, 0.8]), labels) == 1.0
    assert ceiling.auc(np.array([0.9, 0.1, 0.8, 0.2]), labels) == 0.0
    assert ceiling.auc(np.array([0.5, 0.5, 0.5, 0.5]), labels) == 0.5
    assert ceiling.auc(np.array([0.5, 0.6]), np.array([True, True])) is None


def test_best_threshold_accuracy_known_values():
    labels = np.array([False, False, True, True])
    assert ceiling.best_threshold_accuracy(np.array([0.1, 0.2, 0.8, 0.9]), labels) == 1.0
    assert ceiling.best_threshold_accuracy(np.array([0.9, 0.8, 0.2, 0.1]), labels) == 0.5
    tied = np.array([0.5, 0.5, 0.5, 0.5])  # no cut separates equal values
    assert ceiling.best_threshold_accuracy(tied, labels) == 0.5


def test_pq_encode_floor_adds_its_measured_parts():
    rng = np.random.default_rng(0)
    book = codec.fit_pq_codebook(codec_bench.unit_rows(rng.normal(size=(600, 48))), 6, 9, 2)
    sign = codec_bench.Row("n=30", "sign", 0, 0.0, None, None, None, None, 500.0, 0.0, None)
    floor = codec_bench.pq_encode_floor([sign], book)
    assert floor["multiply_adds"] == 30 * 48 * book.size
    assert floor["scores"] == 30 * 6 * book.size
    # the packet's other work: the sign packet (500 us here) less its own bit test
    assert 0 < floor["rest_of_packet_us"] < 500.0
    for threads in ("1_thread", "2_threads"):
        peak = floor[f"peak_gmacs_{threads}"]
        assert floor[f"products_us_{threads}"] == pytest.approx(30 * 48 * book.size / peak / 1e3)
        parts = floor[f"products_us_{threads}"] + floor[f"scan_us_{threads}"]
        assert floor[f"floor_us_{threads}"] == pytest.approx(parts + floor["rest_of_packet_us"])
    assert floor["scan_us_2_threads"] == pytest.approx(floor["scan_us_1_thread"] / 2)


def test_blas_priming_probe_runs_in_a_fresh_process():
    priming = codec_bench.blas_priming(runs=50)
    assert set(priming) == {"before_us", "after_us"}
    assert all(0 < value < 1e5 for value in priming.values())


def test_tracking(tmp_path, tracks_dataset, checkpoint):
    argv = ["--out", str(tmp_path), "--data", str(tracks_dataset), "--panels", "2"]
    assert tracking.main([*argv, "--checkpoint", str(checkpoint)]) == 0
    result = read(tmp_path / "tracking.json")
    keys = set(tracking.LABELS) | {"tracks", "tracks_with_fix", "frames"}
    for method in ("single_frame", "tracked"):
        assert keys <= set(result[method])
        assert result[method]["tracks"] == 3 and result[method]["frames"] == 3 * 30
        for key in tracking.LABELS:
            assert number(result[method][key], allow_none=True), (method, key)
    update = result["update_ms"]
    assert update["frames"] == 90 and update["target_ms"] == 1.0
    assert 0 < update["median_ms"] <= update["p95_ms"] <= update["max_ms"]
    assert len(result["pe_over_time"]) == 2 == len(result["figure_tracks"])
    for record in result["pe_over_time"]:
        assert len(record["seconds"]) == len(record["overlap_true"]) == 30
        assert len(record["single_frame_pe_m"]) == len(record["tracked_pe_m"]) == 30
        assert all(number(v, allow_none=True) for v in record["tracked_pe_m"])
    assert_png(tmp_path / "tracking.png")
    image = cv2.imread(str(tmp_path / "tracking.png"))
    assert image.shape == (tracking.FIGURE_PX[1], tracking.FIGURE_PX[0], 3)
    assert tracking.main(["--out", str(tmp_path), "--data", str(tmp_path / "missing")]) == 2


def test_tracking_draws_tracks_that_cross_overlap_first():
    def record(share, single=True):
        overlap = [k < 10 * share for k in range(10)]
        return {
            "overlap_true": overlap,
            "single_frame_pe_m": [1.0 if single else None] * 10,
            "tracked_pe_m": [0.5] * 10,
        }

    records = [record(1.0), record(0.5), record(0.5, single=False), record(0.3), record(0.6)]
    assert tracking.pick_tracks(records, 2) == [1, 4]  # evenly spaced over 1, 3, 4
    assert tracking.pick_tracks(records, 4) == [0, 1, 3, 4]  # then the others, in order


def test_sumo_worlds(tmp_path):
    pytest.importorskip("libsumo")
    from bench import sumo_worlds

    worlds = ["builtin", "sumo:grid"]
    argv = ["--out", str(tmp_path), "--quick", "--worlds", *worlds, "--workers", "1"]
    assert sumo_worlds.main(argv) == 0
    result = json.loads((tmp_path / "sumo_worlds.json").read_text())
    assert list(result["speed"]) == worlds and list(result["accuracy"]) == worlds
    for world in worlds:
        assert result["speed"][world]["observe_ms_per_vehicle"] > 0
        (run,) = result["accuracy"][world]["runs"]
        assert run["test_pairs"] > 0 and 0 <= run["f1"] <= 1
        assert result["accuracy"][world]["summary"]["f1"]["mean"] == run["f1"]
    assert cv2.imread(str(tmp_path / "sumo_worlds.png")) is not None


def test_team(tmp_path):
    from bench import team

    assert team.main(["--out", str(tmp_path), "--quick"]) == 0
    result = json.loads((tmp_path / "team.json").read_text())
    row = result["sizes"]["8"]
    for method in ("pairwise", "team"):
        assert row[method]["frames"] > 0 and 0 <= row[method]["pose_availability"] <= 1
    assert row["compute"]["pairs_per_frame"] > 7  # the ego's 7 pairs and teammate pairs
    assert cv2.imread(str(tmp_path / "team.png")) is not None


def test_robustness(tmp_path):
    from bench import robustness

    argv = ["--out", str(tmp_path), "--quick", "--workers", "1"]
    assert robustness.main(argv) == 0
    result = json.loads((tmp_path / "robustness.json").read_text())
    for key in ("depth_rel_sigma", "false_positives_per_frame", "extra_miss"):
        points = result["curves"][key]["points"]
        assert len(points) == 2 and points[0]["value"] < points[1]["value"]
        for point in points:
            assert set(point["methods"]) == {"shipped", robustness.BASELINE}
            assert 0 <= point["methods"]["shipped"]["f1"] <= 1
    declarations = result["harsh"]["declarations"]
    assert list(declarations) == [label for label, _, _ in robustness.DECLARATIONS]
    assert all(row["methods"]["shipped"]["pairs"] > 0 for row in declarations.values())
    frames = result["hills"]["frames"]
    assert sum(b["pairs"] for b in frames["declared up"]["methods"]["shipped"]["tilt_bins"]) > 0
    for name in ("robustness.png", "robustness-declarations.png"):
        assert cv2.imread(str(tmp_path / name)) is not None


def test_tracking_ceiling(tmp_path, tracks_dataset, small_dataset):
    """Oracle trackers bound what memory adds to the overlap decision."""
    argv = ["--data", str(tracks_dataset), "--out", str(tmp_path), "--quick"]
    assert tracking_ceiling.main(argv) == 0
    found = json.loads((tmp_path / "tracking_ceiling.json").read_text())
    assert found["frames"] == 3 * 30 and found["split"] == "train"
    assert all(0.0 <= v <= 1.0 for v in found["overlap_accuracy"].values())
    # Needing more shared objects before a first fix can only miss more frames.
    ceilings = [found["ceiling_if_k_shared_objects_are_needed_first"][str(k)] for k in (2, 3, 4, 5)]
    assert ceilings == sorted(ceilings, reverse=True)
    # One object per frame: three distinct within a window by the third, never in one frame
    assert tracking_ceiling.first_with([{1}, {2}, {3}], 3, 10) == 2
    assert tracking_ceiling.first_with([{1}, {2}, {3}], 3, 1) == 3
    assert tracking_ceiling.first_with([{1}, {1}, {1}], 2, 10) == 3  # one object, seen thrice
    # Objects gathered over a window come sooner than in one frame, never later.
    within = found["ceiling_if_k_shared_objects_are_needed_within_the_window"]
    assert all(within[str(k)] >= c for k, c in zip((2, 3, 4, 5), ceilings))
    pairs = tmp_path / "pairs"
    assert tracking_ceiling.main(["--data", str(small_dataset), "--out", str(pairs)]) == 1
    assert not (pairs / "tracking_ceiling.json").exists()
