"""One plotting style for every study: figures with titled, unit-labelled axes.

Figures are plain :class:`matplotlib.figure.Figure` objects (no pyplot state, Agg
canvas), so studies can make many of them without closing anything, and a
notebook shows them as they are::

    fig, ax = new_figure(xlabel=axis_label("time", "s"), ylabel=label_from_name("bus_voltage_v"))
    ax.plot(t, v)
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PathCollection
from matplotlib.figure import Figure

# edge unit suffix (as in config keys and metric names) -> how it is printed
UNIT_TEXT = {
    "s": "s", "ms": "ms", "hz": "Hz", "v": "V", "mv": "mV", "a": "A", "w": "W", "kw": "kW",
    "j": "J", "wh": "Wh", "kwh": "kWh", "g": "g", "kg": "kg", "m": "m", "mm": "mm",
    "rpm": "rpm", "rad_per_s": "rad/s", "nm": "N m", "n": "N", "pct": "%", "kgm2": "kg m²",
    "ohm": "Ω", "mohm": "mΩ", "f": "F", "mf": "mF", "uf": "µF", "mah": "mAh", "ah": "Ah",
    "deg": "°", "rad": "rad", "degc": "°C", "k": "K", "min": "min", "m_per_s": "m/s",
    "g_per_kwh": "g/kWh", "wh_per_kg": "Wh/kg", "kg_per_s": "kg/s", "g_per_s": "g/s",
}

STYLE = {"grid_alpha": 0.3, "dpi": 120, "size_in": (6.4, 4.0)}


def new_figure(
    title: str | None = None,
    xlabel: str | None = None,
    ylabel: str | None = None,
    *,
    nrows: int = 1,
    ncols: int = 1,
    sharex: bool = False,
    size_in: tuple[float, float] | None = None,
) -> tuple[Figure, Any]:
    """A figure in the project style and its axes (an array if ``nrows*ncols > 1``).

    ``xlabel`` goes on the bottom axes, ``ylabel`` on every axes of the first column.
    """
    fig = Figure(figsize=size_in or STYLE["size_in"], dpi=STYLE["dpi"], layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    for ax in axes.flat:
        ax.grid(True, alpha=STYLE["grid_alpha"])
    if xlabel:
        for ax in axes[-1]:
            ax.set_xlabel(xlabel)
    if ylabel:
        for ax in axes[:, 0]:
            ax.set_ylabel(ylabel)
    if title:
        fig.suptitle(title)
    return fig, axes[0, 0] if axes.size == 1 else (axes.ravel() if 1 in axes.shape else axes)


def axis_label(quantity: str, unit: str = "") -> str:
    """``axis_label("bus voltage", "v")`` -> ``"bus voltage [V]"``."""
    shown = UNIT_TEXT.get(unit.lower(), unit)
    return f"{quantity} [{shown}]" if shown else quantity


def label_from_name(name: str) -> str:
    """An axis label from an edge name: ``"options.t_end_s"`` -> ``"t end [s]"``.

    The root of a config path (``options.``, ``overrides.``) is dropped and the
    longest known unit suffix (or a unit of two or more letters inside the name)
    is printed in brackets.
    """
    parts = name.split(".")
    if parts[0] in ("options", "overrides", "hardware") and len(parts) > 1:
        parts = parts[1:]
    stem = " ".join(parts)
    units = sorted(UNIT_TEXT, key=len, reverse=True)
    for unit in units:
        if stem.endswith("_" + unit) and len(stem) > len(unit) + 1:
            return axis_label(stem[: -len(unit) - 1].replace("_", " "), unit)
    for unit in (u for u in units if len(u) > 1):  # a unit inside: overshoot_pct_order3 -> overshoot order3 [%]
        head, sep, tail = stem.partition(f"_{unit}_")
        if sep and head:
            return axis_label(f"{head} {tail}".replace("_", " "), unit)
    return stem.replace("_", " ")


def has_data(fig: Figure) -> bool:
    """Whether any axes of ``fig`` shows data: a line or marker with a finite point, a bar, a patch, an image."""
    for ax in fig.axes:
        if ax.patches or ax.images:
            return True
        if any(np.isfinite(np.asarray(line.get_xydata(), float)).all(axis=1).any() for line in ax.lines):
            return True
        for collection in ax.collections:
            if isinstance(collection, PathCollection):  # scatter: its path is the marker, the data are offsets
                offsets = np.asarray(collection.get_offsets(), float).reshape(-1, 2)
                if np.isfinite(offsets).all(axis=1).any():
                    return True
            elif any(len(path.vertices) for path in collection.get_paths()):
                return True
    return False


def fit_titles(fig: Figure) -> None:
    """Wrap the figure title and axes titles that are wider than the figure onto more lines."""
    if not isinstance(fig.canvas, FigureCanvasAgg):  # a bare Figure(): give it the Agg canvas to measure on
        FigureCanvasAgg(fig)
    renderer = fig.canvas.get_renderer()  # a text's width needs its font, not a drawn figure
    texts = [fig._suptitle, *(t for ax in fig.axes for t in (ax.title, ax._left_title, ax._right_title))]
    limit = 0.96 * fig.bbox.width
    for text in (t for t in texts if t is not None and t.get_text()):
        for _ in range(3):
            width = text.get_window_extent(renderer).width
            if width <= limit:
                break
            longest = max(len(line) for line in text.get_text().splitlines())
            chars = max(10, int(longest * limit / width * 0.95))
            text.set_text(textwrap.fill(" ".join(text.get_text().split()), chars))


def save_figure(fig: Figure, folder: Path, name: str) -> list[Path]:
    """Write ``fig`` as ``<name>.png`` and ``<name>.svg`` into ``folder`` (titles wrapped to fit).

    The layout is computed once, by the PNG's one draw (``savefig`` would lay the figure out
    in a draw of its own for each format); the SVG is drawn with that layout.
    """
    folder.mkdir(parents=True, exist_ok=True)
    fit_titles(fig)
    png, svg = folder / f"{name}.png", folder / f"{name}.svg"
    dpi, engine = fig.dpi, fig.get_layout_engine()
    try:
        fig.dpi = STYLE["dpi"]
        fig.canvas.print_png(png, metadata=_fixed_metadata(".png"))  # lays out and renders in one draw
        if engine is not None:
            fig.set_layout_engine("none")  # keep the PNG's layout
        fig.savefig(svg, dpi=STYLE["dpi"], metadata=_fixed_metadata(".svg"))
    finally:
        fig.dpi = dpi
        if engine is not None:
            fig.set_layout_engine(engine)
    return [png, svg]


def _fixed_metadata(suffix: str) -> dict[str, Any]:
    """No creation dates in the files, so the same figure gives the same bytes."""
    return {"Software": None} if suffix == ".png" else {"Date": None, "Creator": None}
