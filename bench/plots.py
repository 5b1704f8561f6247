"""Shared helpers of the figure benchmarks: one figure style, byte axes on log2 scales, small
PNGs, the machine line every benchmark prints, and strict JSON output.

    from bench.plots import figure, log2_bytes_axis, save
    fig, axes = figure(1, 2)
    ...
    save(fig, out / "plot.png")

matplotlib runs on the Agg backend (no display needed); pyplot is imported lazily, so
importing this module costs nothing until a figure is drawn.
"""

from __future__ import annotations

import json
import math
import os
import platform
from pathlib import Path
from typing import Any

import numpy as np

DPI = 100  # small PNGs: a 10 x 4 inch figure is 1000 x 400 pixels
STYLE = {
    "figure.facecolor": "white",
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linestyle": "-",
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.titlesize": 11,
    "axes.labelsize": 10,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "legend.fontsize": 8,
    "legend.frameon": False,
    "lines.linewidth": 1.6,
    "lines.markersize": 5,
}
# one colour per curve name, stable across figures (quantizers first, then the rest)
PALETTE = {
    "float32": "#1f77b4",
    "float16": "#ff7f0e",
    "int8": "#2ca02c",
    "int4": "#d62728",
    "pca": "#9467bd",
    "sign": "#8c564b",
    "auto": "#000000",
    "fixed": "#d62728",
    "measured": "#1f77b4",
    "computed": "#ff7f0e",
    "quoted": "#7f7f7f",
}
EXTRA_COLOURS = ("#e377c2", "#17becf", "#bcbd22", "#7f7f7f")


def pyplot():
    """matplotlib.pyplot on the Agg backend, with the shared style applied."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update(STYLE)
    return plt


def colour(name: str, index: int = 0) -> str:
    return PALETTE.get(name, EXTRA_COLOURS[index % len(EXTRA_COLOURS)])


def figure(rows: int = 1, cols: int = 1, width: float = 4.2, height: float = 3.4):
    """(fig, axes) with axes always a flat list; width and height are per panel, inches."""
    plt = pyplot()
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    return fig, list(axes.ravel())


def bytes_label(n: float) -> str:
    """256 B, 1 KiB, 64 KiB, 2 MiB: binary prefixes, exact for powers of two."""
    n = float(n)
    for unit, size in (("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            value = n / size
            return f"{value:.0f} {unit}" if value == round(value) else f"{value:.3g} {unit}"
    return f"{n:.0f} B"


def si_bytes_label(n: float) -> str:
    """808 B, 27.0 kB, 2.30 MB: decimal prefixes, as the paper quotes sizes."""
    n = float(n)
    for unit, size in (("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            value = n / size
            digits = 2 if value < 10 else 1 if value < 100 else 0
            return f"{value:.{digits}f} {unit}"
    return f"{n:.0f} B"


def log2_bytes_axis(ax, lo: float, hi: float, axis: str = "x", label: str = "bytes") -> None:
    """A log2 byte axis from lo to hi with a labelled tick at every power of two in it
    (every second one when there are more than ten)."""
    from matplotlib.ticker import FixedLocator, NullLocator

    lo, hi = max(float(lo), 1.0), max(float(hi), 2.0)
    first, last = math.floor(math.log2(lo)), math.ceil(math.log2(hi))
    exponents = list(range(first, last + 1))
    if len(exponents) > 10:
        exponents = exponents[:: math.ceil(len(exponents) / 10)]
    ticks = [2.0**e for e in exponents]
    if axis == "x":
        ax.set_xscale("log", base=2)
        ax.set_xlim(2.0**first / 1.15, 2.0**last * 1.15)
        target, ax_label = ax.xaxis, ax.set_xlabel
    else:
        ax.set_yscale("log", base=2)
        ax.set_ylim(2.0**first / 1.15, 2.0**last * 1.15)
        target, ax_label = ax.yaxis, ax.set_ylabel
    target.set_major_locator(FixedLocator(ticks))
    target.set_minor_locator(NullLocator())
    target.set_ticklabels([bytes_label(t) for t in ticks])
    ax_label(label)
    if axis == "x":
        for tick in ax.get_xticklabels():
            tick.set_rotation(40)
            tick.set_horizontalalignment("right")


def log2_count_axis(ax, values: list[float], axis: str = "x", label: str = "") -> None:
    """A log2 axis with a tick and a plain label at each of `values` (e.g. 2, 4, ..., 32)."""
    from matplotlib.ticker import FixedLocator, NullLocator

    values = sorted(float(v) for v in values)
    if axis == "x":
        ax.set_xscale("log", base=2)
        ax.set_xlim(values[0] / 1.25, values[-1] * 1.25)
        target = ax.xaxis
        ax.set_xlabel(label)
    else:
        ax.set_yscale("log", base=2)
        target = ax.yaxis
        ax.set_ylabel(label)
    target.set_major_locator(FixedLocator(values))
    target.set_minor_locator(NullLocator())
    target.set_ticklabels([f"{v:g}" for v in values])


def save(fig, path: str | Path, dpi: int = DPI) -> Path:
    """Write the figure as a PNG at `dpi`, close it, return the path."""
    plt = pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


# ------------------------------------------------------------------ machine and JSON


def machine() -> dict[str, Any]:
    """What the figures were measured on (load average included: the cores may be shared)."""
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "load_average": load,
    }
    try:
        import torch

        info["torch"] = torch.__version__
        info["torch_threads"] = torch.get_num_threads()
    except ImportError:
        pass
    return info


def print_machine(info: dict[str, Any] | None = None) -> dict[str, Any]:
    info = info or machine()
    threads = (
        f", torch {info['torch']} on {info['torch_threads']} threads" if "torch" in info else ""
    )
    print(
        f"machine: {info['platform']}, {info['processor']}, {info['cores']} cores, "
        f"python {info['python']}{threads}, load average {info['load_average']}"
    )
    return info


def clean(value: Any) -> Any:
    """JSON-ready: numpy scalars and arrays to Python, NaN and infinities to None."""
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return clean(value.tolist())
    if isinstance(value, np.bool_ | bool):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating | float):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, Path):
        return str(value)
    return value


def write_json(path: str | Path, data: dict[str, Any]) -> Path:
    """Strict JSON (no NaN: not-measured figures are null), indented."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(clean(data), indent=2, allow_nan=False) + "\n")
    return path


def fmt(value: Any, spec: str = ".3f", width: int = 0) -> str:
    """A table cell: '-' for None and NaN."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        text = "-"
    else:
        text = format(value, spec)
    return text.rjust(width) if width else text
