"""Rate-distortion: NOPE's F1, overlap accuracy and pose error against packet bytes.

    python -m bench.rate_distortion --out DIR [--quick] [--data DIR] [--checkpoint CKPT]
                                    [--max-pairs 400] [--budgets 256,512,...] [--threads 2]
                                    [--pq-subvectors 48]

For every quantizer in codec.QUANTIZERS (at run time; "pca" uses the checkpoint's codebook,
"pq" the checkpoint's too, or, when it has none or --pq-subvectors asks for another m, one
fitted on the train split here) forced at each budget from 256 B to 64 KiB (powers of two),
and for the codec's automatic choice at the same budgets (with both codebooks, as `v2x
evaluate --budget` has them), the teammate graphs of the test pairs cross the codec
(v2x.over_codec.receive_all: where a quantizer cannot fit every node the codec drops nodes,
least useful first) and NOPE scores the pairs as received (nope.evaluate.nope_decisions,
score), the flow of `v2x evaluate`. The reference is float32 with no budget. The curve
"auto+signed" is auto inside the security envelope of a secured run (docs/wire-format.md,
section 13): each packet is encoded for its budget minus its envelope (the certificate in
every tenth packet, the digest otherwise), and its size counts the envelope.

Two F1s are recorded. `f1` is `v2x evaluate`'s: the truth is the correspondences among the
nodes that arrived. `f1_e2e` (end to end, the one plotted and used for the verdict) keeps
every true correspondence of the graph the teammate had, so a correspondence lost with a
dropped node is a miss; likewise `overlap_accuracy_e2e` scores against the pair's original
overlap label. Median position error is over truly overlapping pairs given a pose.

The x axis is the actual mean packet size (log2), not the budget. The verdict: the smallest
budget from which on (every larger budget included) some curve stays within 1 % (relative)
of the float32 F1, and the same for the automatic choice alone. Without --data a small
dataset of the default world is generated into a temporary directory; without --checkpoint
the shipped model is used. Writes DIR/rate_distortion.json and DIR/rate_distortion.png.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

BUDGETS = tuple(2**k for k in range(8, 17))  # 256 B .. 64 KiB
TOLERANCE = 0.01  # relative distance to the float32 F1
AUTO = "auto"
SIGNED = "auto+signed"  # auto inside a security envelope whose bytes count in the budget
CERTIFICATE_EVERY = 10  # a secured vehicle sends its certificate once a second at 10 Hz


def generated_dataset(scratch: str | Path, pairs: int, seed: int = 1) -> Path:
    """A dataset of the default world (a quarter of the pairs in test towns) in `scratch`."""
    from v2x.pairs import generate
    from v2x.world import DatasetConfig

    config = DatasetConfig()
    config.sampling.test_fraction = 0.25
    path = generate(config, Path(scratch) / f"generated-{pairs}", pairs, seed=seed, workers=1)
    print(f"generated {pairs} pairs (seed {seed}, default world) in {path}")
    return path


def signed_overheads(count: int) -> list[int]:
    """The envelope bytes of `count` consecutive packets of one secured vehicle: the
    certificate in every CERTIFICATE_EVERY-th (the size of a run's vehicle certificate,
    from a key store issued here), the digest in the others."""
    from codec.envelope import envelope_overhead
    from codec.principals import vehicle_name
    from v2x.identity import issue

    with tempfile.TemporaryDirectory() as keys:
        certificate = len(issue(keys, [0], []).certificate_der(vehicle_name(0)))
    with_certificate, with_digest = envelope_overhead(certificate), envelope_overhead(None)
    return [with_certificate if k % CERTIFICATE_EVERY == 0 else with_digest for k in range(count)]


def receive_signed(pairs, budget: int, book, overheads: list[int]):
    """Like receive_all under auto, each packet encoded for the budget its envelope
    leaves (as a secured vehicle does); sizes include the envelope."""
    from v2x.over_codec import received

    arrived, sizes = [], []
    for pair, overhead in zip(pairs, overheads):
        pair, size = received(pair, budget=budget - overhead, quantizer=None, book=book)
        arrived.append(pair)
        sizes.append(size + overhead)
    return arrived, sizes


def evaluate_point(
    model, pairs, sent_true: int, budget, quantizer, book, overheads: list[int] | None = None
) -> dict[str, Any]:
    """One (quantizer, budget) point: the pairs through the codec, then NOPE, then metrics.
    With `overheads` (the SIGNED curve), every packet is signed within the budget."""
    from nope.evaluate import HEADLINE_METRICS, nope_decisions, score
    from nope.metrics import MatchCounts
    from v2x.over_codec import receive_all

    if overheads is not None:
        arrived, sizes = receive_signed(pairs, budget, book, overheads)
    else:
        single = None if quantizer == AUTO else quantizer
        arrived, sizes = receive_all(pairs, budget, single, book)
    decisions, _ = nope_decisions(model, arrived)
    metrics = score(arrived, decisions)
    counts = MatchCounts()
    for pair, d in zip(arrived, decisions):
        counts.add(d.matches, pair.correspondences())
    # end to end: the true correspondences of the graph the teammate had, dropped or not
    fn = sent_true - counts.tp
    precision = counts.precision
    recall = counts.tp / sent_true if sent_true else 0.0
    f1_e2e = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    said = np.array([d.overlap for d in decisions], bool)
    original = np.array([p.overlap for p in pairs], bool)
    kept = sum(p.mate.num_nodes for p in arrived) / max(sum(p.mate.num_nodes for p in pairs), 1)
    return {
        "quantizer": quantizer,
        "budget": budget,
        "bytes_mean": float(np.mean(sizes)),
        "bytes_max": int(np.max(sizes)),
        "nodes_kept": kept,
        "f1_e2e": f1_e2e,
        "recall_e2e": recall,
        "overlap_accuracy_e2e": float((said == original).mean()),
        "tp": counts.tp,
        "fp": counts.fp,
        "fn_e2e": fn,
        **{k: metrics[k] for k in HEADLINE_METRICS},
    }


def saturation(pairs, quantizer: str, book) -> int | None:
    """The budget from which every teammate graph of `pairs` travels whole under
    `quantizer` (for auto: under float32, its first choice), so larger budgets change
    nothing; None if the codec cannot say."""
    import codec

    q = "float32" if quantizer == AUTO else quantizer
    try:
        return max(codec.encoded_size(p.mate, q, codebook=book) for p in pairs)
    except (ValueError, TypeError, KeyError):
        return None


def curve_names(books: dict) -> tuple[list[str], dict[str, str]]:
    """Every quantizer of codec.QUANTIZERS the run can use, then auto; and the skipped."""
    import codec

    reasons = {
        "pca": "the checkpoint carries no PCA codebook",
        "pq": "no PQ codebook (--pq-subvectors 0)",
    }
    names, skipped = [], {}
    for q in codec.QUANTIZERS:
        if q in reasons and books.get(q) is None:
            skipped[q] = reasons[q]
        else:
            names.append(q)
    return names + [AUTO, SIGNED], skipped


def curve_book(name: str, books: dict):
    """The codebook a curve's packets use: its own for pca and pq; for auto both of them, as
    `v2x evaluate --budget` gives the codec every codebook of the checkpoint; none for the
    rest."""
    if name in (AUTO, SIGNED):
        return [book for book in (books.get("pca"), books.get("pq")) if book is not None]
    return books.get(name)


def sweep(model, pairs, budgets, books: dict, log=print) -> tuple[dict, dict, dict]:
    """(reference point, {curve: [points]}, {curve: reason skipped}); books: {"pca": ...,
    "pq": ...}, each a codebook or None."""
    sent_true = sum(len(p.correspondences()) for p in pairs)
    reference = evaluate_point(model, pairs, sent_true, None, "float32", None)
    names, skipped = curve_names(books)
    curves: dict[str, list[dict]] = {}
    overheads = signed_overheads(len(pairs))
    for name in names:
        book = curve_book(name, books)
        # signed packets never saturate: the envelope always takes its bytes
        full = None if name == SIGNED else saturation(pairs, name, book)
        points: list[dict] = []
        saturated: dict | None = None
        for budget in budgets:
            if saturated is not None:  # everything already fits: the same packets again
                points.append({**saturated, "budget": budget})
                continue
            try:
                signed = overheads if name == SIGNED else None
                point = evaluate_point(model, pairs, sent_true, budget, name, book, signed)
            except ValueError as error:  # below the smallest packet, or unusable here
                if "minimum packet size" in str(error):
                    points.append({"quantizer": name, "budget": budget, "error": str(error)})
                    continue
                skipped[name] = str(error)
                points = []
                break
            except (TypeError, KeyError) as error:  # a quantizer this flow cannot drive
                skipped[name] = str(error)
                points = []
                break
            points.append(point)
            if full is not None and budget >= full:
                saturated = point
        if points:
            curves[name] = points
            log(f"  {name:8s} done ({len(points)} budgets)")
    return reference, curves, skipped


def smallest_budget(points: list[dict], target: float) -> int | None:
    """The smallest budget from which every point (to the largest budget) has f1_e2e >=
    target; None if even the largest does not."""
    best = None
    for point in reversed(points):
        f1 = point.get("f1_e2e")
        if f1 is None or f1 < target:
            break
        best = point["budget"]
    return best


def verdict(reference: dict, curves: dict, tolerance: float) -> dict[str, Any]:
    target = (1 - tolerance) * reference["f1_e2e"]
    per_curve = {name: smallest_budget(points, target) for name, points in curves.items()}
    found = {name: b for name, b in per_curve.items() if b is not None}
    best = min(found, key=lambda name: (found[name], name != AUTO)) if found else None
    return {
        "reference_f1": reference["f1_e2e"],
        "tolerance": tolerance,
        "target_f1": target,
        "smallest_budget": found[best] if best else None,
        "smallest_budget_curve": best,
        "smallest_budget_auto": per_curve.get(AUTO),
        "smallest_budget_per_curve": per_curve,
    }


def print_tables(curves: dict, budgets) -> None:
    from bench.plots import bytes_label, fmt

    names = list(curves)
    columns = [
        ("mean packet bytes", "bytes_mean", ",.0f"),
        ("nodes kept", "nodes_kept", ".2f"),
        ("F1 end to end", "f1_e2e", ".3f"),
        ("F1 as v2x evaluate (truth: arrived nodes)", "f1", ".3f"),
        ("overlap accuracy end to end", "overlap_accuracy_e2e", ".3f"),
        ("median position error, m", "pe_median_m", ".2f"),
    ]
    for title, key, spec in columns:
        print(f"{title}:")
        print(f"{'budget':>9s}" + "".join(f"{n:>12s}" for n in names))
        for k, budget in enumerate(budgets):
            cells = [curves[n][k].get(key) for n in names]
            print(f"{bytes_label(budget):>9s}" + "".join(fmt(c, spec, 12) for c in cells))


def plot(reference: dict, curves: dict, result: dict, budgets, path: Path, title: str) -> Path:
    from bench.plots import colour, figure, log2_bytes_axis, save

    panels = [
        ("f1_e2e", "F1 (end to end)"),
        ("overlap_accuracy_e2e", "overlap accuracy (end to end)"),
        ("pe_median_m", "median position error (m)"),
    ]
    fig, axes = figure(1, 3, width=4.3, height=3.6)
    xs = [p["bytes_mean"] for ps in curves.values() for p in ps if "bytes_mean" in p]
    for ax, (key, label) in zip(axes, panels):
        for k, (name, points) in enumerate(curves.items()):
            good = [p for p in points if p.get(key) is not None and "bytes_mean" in p]
            if not good:
                continue
            ax.plot(
                [p["bytes_mean"] for p in good],
                [p[key] for p in good],
                marker="o" if name != AUTO else "s",
                markersize=3.5 if name != AUTO else 4.5,
                linewidth=2.4 if name == AUTO else 1.3,
                color=colour(name, k),
                label=name,
                zorder=3 if name == AUTO else 2,
            )
        if reference.get(key) is not None:
            ax.axhline(reference[key], color="grey", linestyle="--", linewidth=1)
        log2_bytes_axis(ax, min(xs + [budgets[0]]), max(xs + [budgets[-1]]), label="mean packet")
        ax.set_ylabel(label)
    axes[0].axhspan(result["target_f1"], reference["f1_e2e"], color="grey", alpha=0.15)
    axes[0].legend(loc="lower right", ncol=2)
    fig.suptitle(title, fontsize=10)
    return save(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bench")
    parser.add_argument("--quick", action="store_true", help="12 pairs, 5 budgets")
    parser.add_argument("--data", help="dataset directory (default: generate a small one)")
    parser.add_argument("--split", default="test")
    parser.add_argument("--checkpoint", help="NOPE checkpoint (default: the shipped model)")
    parser.add_argument("--max-pairs", type=int, help="pairs, spread over the split (default 400)")
    parser.add_argument("--budgets", help="comma-separated bytes (default 256 .. 65536)")
    parser.add_argument("--tolerance", type=float, default=TOLERANCE, help="relative, 0.01")
    parser.add_argument(
        "--pq-subvectors",
        type=int,
        default=None,
        help="fit a PQ codebook of this many sub-vectors on the train split for the pq curve "
        "(default: the checkpoint's, else 48; 0: no pq curve)",
    )
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--seed", type=int, default=0, help="torch seed")
    args = parser.parse_args(argv)
    import torch

    from bench.plots import bytes_label, print_machine, write_json
    from nope.checkpoint import load_model
    from nope.dataset import Dataset
    from v2x.over_codec import PQ_SUBVECTORS, checkpoint_codebooks, fit_pq

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    info = print_machine()
    if args.budgets:
        budgets = tuple(sorted(int(b) for b in args.budgets.split(",")))
    else:
        budgets = (256, 1024, 4096, 16384, 65536) if args.quick else BUDGETS
    try:
        model, state = load_model(args.checkpoint)
    except (FileNotFoundError, ValueError) as error:
        print(f"rate_distortion: error: {error}", file=sys.stderr)
        return 2
    model.compile()  # every point runs the network on every pair
    stored = checkpoint_codebooks(state)
    books = {"pca": stored.get("pca")}
    start = time.time()
    with contextlib.ExitStack() as stack:
        data = args.data
        if data is None:
            scratch = stack.enter_context(tempfile.TemporaryDirectory())
            data = generated_dataset(scratch, 200 if args.quick else 2000)
        dataset = Dataset(data, args.split)
        wanted = args.max_pairs or (12 if args.quick else 400)
        count = min(wanted, len(dataset))
        # spread over the whole split (every town), not its first town's pairs
        pairs = [dataset[int(k)] for k in np.linspace(0, len(dataset) - 1, count).round()]
        subvectors = PQ_SUBVECTORS if args.pq_subvectors is None else args.pq_subvectors
        books["pq"] = stored.get("pq") if args.pq_subvectors is None else None
        if subvectors and books["pq"] is None:  # the checkpoint has none, or another m asked
            books["pq"] = fit_pq(Dataset(data, "train"), subvectors)
    print(
        f"{count} {args.split} pairs (evenly spaced over the split) of {data}, "
        f"{len(budgets)} budgets "
        f"({bytes_label(budgets[0])} .. {bytes_label(budgets[-1])}), checkpoint "
        f"{args.checkpoint or 'shipped default'}"
    )
    reference, curves, skipped = sweep(model, pairs, budgets, books)
    result = verdict(reference, curves, args.tolerance)
    print_tables(curves, budgets)
    for name, reason in skipped.items():
        print(f"curve {name} skipped: {reason}")
    print(
        f"float32 without a budget: F1 {reference['f1_e2e']:.3f}, overlap accuracy "
        f"{reference['overlap_accuracy']:.3f}, {reference['bytes_mean']:,.0f} B per packet"
    )
    small, curve = result["smallest_budget"], result["smallest_budget_curve"]
    auto = result["smallest_budget_auto"]
    print(
        f"smallest budget within {args.tolerance:.0%} of the float32 F1 "
        f"({result['target_f1']:.3f}): "
        + (f"{small:,d} B ({curve})" if small else "none of the budgets")
        + "; automatic choice: "
        + (f"{auto:,d} B" if auto else "none of the budgets")
    )
    out = Path(args.out)
    title = (
        f"{count} {args.split} pairs; smallest budget within {args.tolerance:.0%} of float32 "
        f"F1: {bytes_label(small) + ' (' + curve + ')' if small else 'none'}"
    )
    png = plot(reference, curves, result, budgets, out / "rate_distortion.png", title)
    path = write_json(
        out / "rate_distortion.json",
        {
            "machine": info,
            "data": str(args.data or "generated"),
            "split": args.split,
            "pairs": count,
            "checkpoint": str(args.checkpoint or "shipped default"),
            "pca_codebook": books["pca"] is not None,
            "pq_subvectors": books["pq"].subvectors if books["pq"] is not None else None,
            "budgets": list(budgets),
            "reference": reference,
            "curves": curves,
            "skipped_curves": skipped,
            **result,
            "seconds": time.time() - start,
        },
    )
    print(f"wrote {path} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
