"""Figures 1-3 of the paper and the paper's released heatmaps; each function returns a Figure.

Figures are built with ``matplotlib.figure.Figure`` (no pyplot state), so they
are safe in tests and display in notebooks. Coordinates are the map's global
frame (metres, x east, y north); heatmaps use the clean layout (row = y from south).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from riskpred.report.bootstrap import BootstrapConfig
from riskpred.report.figure_style import MIN_FONT_PT, page_figure
from riskpred.report.readable import words as axis_label
from riskpred.report.slices import SliceConfig, binned_difference, map_bin_difference, per_example
from riskpred.risk.heatmap import RiskHeatmap
from riskpred.risk.paper_counts import paper_heatmaps
from riskpred.risk.schemes import PAPER_SCHEMES, parse_scheme

DEFAULT_SPEED_EDGES = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0, 25.0, 40.0)  # m/s
DEFAULT_WEIGHT_EDGES = (1.0, 3.25, 5.5, 7.75, 10.0)  # the quarters of [1, 10]
FIGURE_3_SPEED_EDGES = (0.0, 2.0, 5.0, 8.0, 11.0, 14.0, 17.0, 20.0, 30.0)  # m/s: Fig. 3a's bins


def _axes(ax: Axes | None, panel_height_in: float = 4.6) -> tuple[Figure, Axes]:
    """``ax`` and its figure, or a new figure of the book's width with one axes."""
    if ax is not None:
        return ax.figure, ax
    fig, (ax,) = page_figure(1, panel_height_in=panel_height_in)
    return fig, ax


def _background(ax: Axes, background, extent) -> None:
    if background is not None:
        if extent is None:
            raise ValueError("a map background needs its extent (x_min, x_max, y_min, y_max) in metres")
        ax.imshow(background, origin="lower", extent=extent, cmap="Greys", alpha=0.6, interpolation="nearest")


def plot_heatmap(heatmap: RiskHeatmap, ax: Axes | None = None, title: str | None = None) -> Figure:
    """Fig. 1b: the heatmap weights over the map's grid."""
    fig, ax = _axes(ax)
    image = ax.imshow(heatmap.weights, origin="lower", extent=heatmap.grid.extent, cmap="viridis",
                      vmin=1.0, vmax=max(10.0, float(heatmap.weights.max())), interpolation="nearest")
    fig.colorbar(image, ax=ax, label="location weight")
    ax.set(title=title or heatmap.map_name, xlabel="x (m)", ylabel="y (m)")
    return fig


def plot_high_risk_map(heatmap: RiskHeatmap, background=None, background_extent=None, threshold: float = 5.5,
                       ax: Axes | None = None) -> Figure:
    """Fig. 1a: the map (background raster, rows from south) with the bins above ``threshold`` marked."""
    fig, ax = _axes(ax)
    _background(ax, background, background_extent)
    high = np.ma.masked_less_equal(heatmap.weights, threshold)
    ax.imshow(high, origin="lower", extent=heatmap.grid.extent, cmap="autumn_r", alpha=0.8,
              vmin=threshold, vmax=max(10.0, float(heatmap.weights.max())), interpolation="nearest")
    ax.set(title=f"{heatmap.map_name}: bins with weight > {threshold:g}", xlabel="x (m)", ylabel="y (m)")
    return fig


def plot_fde_difference_map(results: pd.DataFrame, scheme: str, heatmap: RiskHeatmap, background=None,
                            background_extent=None, horizon_s: float = 3.0, node_type: str = "VEHICLE",
                            metric: str = "fde_ml", baseline: str = "baseline", clip_m: float = 1.0,
                            ax: Axes | None = None) -> Figure:
    """Fig. 1c: per-bin mean ``metric`` difference (scheme - baseline) at bin centres, blue better, red worse.

    Colours are clipped to [-clip_m, clip_m] (m); empty bins are not drawn.
    """
    fig, ax = _axes(ax)
    _background(ax, background, background_extent)
    diff, counts = map_bin_difference(results, scheme, heatmap.grid, heatmap.map_name, node_type, horizon_s,
                                      metric, baseline)
    xc, yc = heatmap.grid.cell_centers()
    rows, cols = np.nonzero(counts)
    dots = ax.scatter(xc[cols], yc[rows], c=diff[rows, cols], cmap="bwr", norm=Normalize(-clip_m, clip_m), s=12)
    fig.colorbar(dots, ax=ax, extend="both", label=f"{axis_label(metric)} at {horizon_s:g} s, difference")
    ax.set(title=f"{scheme}\nminus {baseline}, {heatmap.map_name}", xlabel="x (m)", ylabel="y (m)",
           xlim=heatmap.grid.extent[:2], ylim=heatmap.grid.extent[2:])
    return fig


def _examples(results: pd.DataFrame, node_type: str, config: SliceConfig) -> pd.DataFrame:
    metric = "fde_ml"  # any metric: only the metadata of each example is used
    return per_example(results, metric, node_type, config.horizons_s[0])


def plot_speed_distribution(results: pd.DataFrame, config: SliceConfig | None = None, bins: int = 40,
                            ax: Axes | None = None) -> Figure:
    """Fig. 2a: vehicle max-history-speed histogram, stationary / non-stationary stacked, > 14 m/s shaded."""
    config = config or SliceConfig()
    fig, ax = _axes(ax)
    ex = _examples(results, "VEHICLE", config)
    stat = ex["path_length"].to_numpy() < config.stationary_path_length_m
    speed = ex["max_hist_speed"].to_numpy()
    # up to the fastest example (the shaded high-speed band always shows)
    edges = np.linspace(0.0, max(float(speed.max(initial=0.0)), config.high_speed_mps + 1.0), bins + 1)
    ax.hist([speed[stat], speed[~stat]], bins=edges, stacked=True,
            label=[f"stationary (path < {config.stationary_path_length_m:g} m): {stat.sum()}",
                   f"non-stationary: {(~stat).sum()}"])
    fast = int((speed > config.high_speed_mps).sum())
    ax.axvspan(config.high_speed_mps, edges[-1], color="tab:red", alpha=0.15,
               label=f"> {config.high_speed_mps:g} m/s: {fast}")
    ax.axvline(config.high_speed_mps, color="k")
    ax.set(xlabel="maximum history speed (m/s)", ylabel="examples", title="Vehicle speeds")
    ax.legend(loc="upper right", framealpha=0.9)
    return fig


def plot_weight_distribution(results: pd.DataFrame, node_type: str = "VEHICLE", config: SliceConfig | None = None,
                             bins: int = 36, ax: Axes | None = None) -> Figure:
    """Fig. 2b (vehicles) / 2c (pedestrians): location-weight histogram of the
    examples of a result table, with the category edges in black."""
    config = config or SliceConfig()
    weights = _examples(results, node_type, config)["location_weight"].to_numpy()
    return plot_weight_histogram(weights, node_type, config, bins, ax)


def plot_weight_histogram(weights, node_type: str = "VEHICLE", config: SliceConfig | None = None, bins: int = 36,
                          ax: Axes | None = None) -> Figure:
    """Histogram of location weights [N] with the category edges of ``node_type`` in black."""
    config = config or SliceConfig()
    fig, ax = _axes(ax)
    weights = np.asarray(weights, dtype=np.float64)
    ax.hist(weights, bins=np.linspace(1.0, max(10.0, float(weights.max(initial=1.0))), bins + 1), color="tab:blue")
    edges = config.weight_edges[:2] if node_type == "VEHICLE" else config.weight_edges[:1]
    for edge in edges:
        ax.axvline(edge, color="k", linewidth=1.5)
    ax.set(xlabel="location weight", ylabel="examples", yscale="log",
           title=f"{node_type.title()} location weights\n(category edges {', '.join(f'{e:g}' for e in edges)})")
    return fig


def plot_figure_2(results: pd.DataFrame, config: SliceConfig | None = None) -> Figure:
    """Fig. 2 in three panels (two per row) over the test examples of a result
    table (each example once, whatever its runs and seeds): (a) vehicle speeds
    with the speed slices (:func:`plot_speed_distribution`), (b, c) vehicle
    and pedestrian location weights with their category edges
    (:func:`plot_weight_distribution`)."""
    config = config or SliceConfig()
    fig, axes = page_figure(3, panel_height_in=3.4)
    plot_speed_distribution(results, config, ax=axes[0])
    plot_weight_distribution(results, "VEHICLE", config, ax=axes[1])
    plot_weight_distribution(results, "PEDESTRIAN", config, ax=axes[2])
    return fig


def plot_difference_by_bin(results: pd.DataFrame, scheme: str, column: str, edges, node_type: str = "VEHICLE",
                           horizon_s: float = 3.0, metric: str = "fde_ml", baseline: str = "baseline",
                           bootstrap: BootstrapConfig | None = None, ax: Axes | None = None) -> Figure:
    """Fig. 3: mean paired ``metric`` difference per bin of ``column``, 95 % CI bars, the examples above each bar.

    3a: column="max_hist_speed" (vehicles); 3b / 3c: column="location_weight"
    for vehicles / pedestrians.
    """
    fig, ax = _axes(ax, panel_height_in=3.6)
    table = binned_difference(results, scheme, column, edges, node_type, horizon_s, metric, baseline, bootstrap)
    centres = 0.5 * (table["bin_low"] + table["bin_high"]).to_numpy()
    widths = 0.9 * (table["bin_high"] - table["bin_low"]).to_numpy()
    mean = table["mean_diff"].to_numpy()
    err = np.abs(np.stack([mean - table["ci_low"].to_numpy(), table["ci_high"].to_numpy() - mean]))
    ax.bar(centres, np.nan_to_num(mean), width=widths, color=np.where(mean < 0, "tab:blue", "tab:red"),
           yerr=np.nan_to_num(err), capsize=3)
    for x, m, n in zip(centres, mean, table["n"]):
        ax.annotate(f"{n}", (x, 0.0 if not np.isfinite(m) else m), ha="center", va="bottom", fontsize=MIN_FONT_PT)
    ax.axhline(0.0, color="k", linewidth=0.8)
    ax.set(xlabel=axis_label(column), ylabel=f"{axis_label(metric)}\ndifference at {horizon_s:g} s",
           title=f"{node_type.title()}: {scheme} − {baseline}")
    return fig


def plot_figure_3(results: pd.DataFrame, weight_edges: Sequence[float] = DEFAULT_WEIGHT_EDGES,
                  speed_edges: Sequence[float] = FIGURE_3_SPEED_EDGES,
                  bootstrap: BootstrapConfig | None = None) -> Figure:
    """Fig. 3 in three panels, two per row (:func:`plot_difference_by_bin`, most-
    likely FDE @3 s): (a) the non-stationary scheme's difference to the
    baseline by maximum history speed (m/s) for vehicles, (b, c) the
    location-risk scheme's by location weight for vehicles and pedestrians.
    A scheme's seeds are averaged example by example. A panel whose
    scheme is not in ``results`` says so instead."""
    fig, axes = page_figure(3, panel_height_in=3.6)
    panels = [("non_stationary", "max_hist_speed", speed_edges, "VEHICLE"),
              ("location_risk", "location_weight", weight_edges, "VEHICLE"),
              ("location_risk", "location_weight", weight_edges, "PEDESTRIAN")]
    schemes = set(results["scheme"])
    for ax, (scheme, column, edges, node_type) in zip(axes, panels):
        if scheme in schemes:
            plot_difference_by_bin(results, scheme, column, edges, node_type, bootstrap=bootstrap, ax=ax)
        else:
            ax.axis("off")
            ax.text(0.5, 0.5, f"no {scheme} run", ha="center", va="center")
    return fig


def plot_figure_1c(results: pd.DataFrame, heatmaps: Mapping[str, RiskHeatmap]) -> Figure:
    """Fig. 1c as a grid: one row per map of ``heatmaps`` (by name), one column
    per location-risk scheme in ``results`` (:func:`plot_fde_difference_map`,
    vehicles, most-likely FDE @3 s); a single note when ``results`` has no
    location-risk scheme."""
    risky = [s for s in PAPER_SCHEMES if parse_scheme(s).uses("location") and s in set(results["scheme"])]
    names = sorted(heatmaps)
    if not risky or not names:
        fig, (ax,) = page_figure(1, panel_height_in=1.2)
        ax.axis("off")
        ax.text(0.5, 0.5, "no location-risk run" if not risky else "no heatmap", ha="center", va="center")
        return fig
    fig, axes = page_figure(len(names) * len(risky), columns=len(risky), panel_height_in=3.6)
    for i, ax in enumerate(axes):
        plot_fde_difference_map(results, risky[i % len(risky)], heatmaps[names[i // len(risky)]], ax=ax)
    return fig


def plot_training_losses(losses: pd.DataFrame) -> Figure:
    """The study's training curves: one panel per node type, one line per run
    (colour = scheme, line style = seed) through its finished epochs' mean
    batch losses (``report.study.study_losses``). Each scheme weights its own
    objective, so compare a scheme's seeds, not the schemes' levels; a single
    note when no run has finished an epoch."""
    return _runs_by_epoch(losses, "loss", "mean batch loss (the scheme's objective)",
                          "no run of the study has finished an epoch")


def plot_epoch_records(records: pd.DataFrame) -> Figure:
    """Most-likely FDE of each run after each kept epoch, on the batches its
    record covers (``report.study.study_epoch_records``): one panel per node
    type, one line per run (colour = scheme, line style = seed), and each
    run's constant-velocity FDE on the same examples dashed in grey; a single
    note when no run has a record."""
    horizon = f"@{records['horizon_s'].iloc[0]:g} s " if len(records) else ""
    return _runs_by_epoch(records, "fde_ml", f"most-likely FDE {horizon}(m)", "no run of the study has an epoch record",
                          reference="fde_cv", title_note=" (grey dashed: constant velocity)")


def _runs_by_epoch(frame: pd.DataFrame, column: str, ylabel: str, empty_note: str, reference: str | None = None,
                   title_note: str = "") -> Figure:
    """One panel per node type of ``frame`` (columns scheme, seed, epoch,
    node_type, ``column``), one line per run through ``column`` by epoch
    (colour = scheme, line style = seed), and with ``reference`` that column
    of each run dashed in grey; ``empty_note`` alone when ``frame`` has no rows."""
    node_types = sorted(frame["node_type"].unique()) if len(frame) else []
    if not node_types:
        fig, (ax,) = page_figure(1, panel_height_in=1.2)
        ax.axis("off")
        ax.text(0.5, 0.5, empty_note, ha="center", va="center")
        return fig
    colours = {scheme: f"C{i}" for i, scheme in enumerate(dict.fromkeys(frame["scheme"]))}
    styles = ("-", "--", ":", "-.")
    fig, axes = page_figure(len(node_types), panel_height_in=3.2)
    for ax, node_type in zip(axes, node_types):
        of_type = frame[frame["node_type"] == node_type]
        for (scheme, seed), run in of_type.groupby(["scheme", "seed"], sort=False):
            ax.plot(run["epoch"], run[column], marker="o", markersize=3, color=colours[scheme],
                    linestyle=styles[int(seed) % len(styles)], label=f"{scheme}, seed {seed}")
            if reference is not None:
                ax.plot(run["epoch"], run[reference], color="0.6", linestyle="--", linewidth=0.8)
        ax.set(title=node_type.title() + title_note, xlabel="epoch", ylabel=ylabel)
        ax.xaxis.get_major_locator().set_params(integer=True)
    # one legend for the runs, below the panels (off the data)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=3, fontsize=MIN_FONT_PT)
    return fig


def plot_paper_heatmaps(heatmaps: Mapping[str, RiskHeatmap] | None = None) -> Figure:
    """The paper's four released nuScenes heatmaps (default: ``riskpred.risk.paper_heatmaps()``), or any set.

    One panel per map; the released counts are placed with their generator's
    bin numbering (see ``riskpred.risk.paper_counts``).
    """
    heatmaps = paper_heatmaps() if heatmaps is None else heatmaps
    return plot_heatmap_panels({name: (heatmaps[name], name) for name in sorted(heatmaps)})


def plot_heatmap_panels(panels: Mapping[str, tuple[RiskHeatmap, str]], n_cols: int = 2) -> Figure:
    """One panel per entry (key -> (heatmap, title)), in the given order, all in the same
    colour scale (location weight 1 to 10, ``plot_heatmap``), so that maps of different
    sources (this data's, the paper's) compare by colour."""
    fig, axes = page_figure(len(panels), columns=n_cols, panel_height_in=3.0)
    for ax, (heatmap, title) in zip(axes, panels.values()):
        plot_heatmap(heatmap, ax=ax, title=title)
    return fig


def plot_maps_beside_paper(heatmaps: Mapping[str, RiskHeatmap],
                           paper: Mapping[str, RiskHeatmap] | None = None) -> Figure:
    """This data's heatmaps, then the paper's released nuScenes heatmaps (None: absent),
    titled by source, in one colour scale (``plot_heatmap_panels``)."""
    panels = {f"this data: {m}": (heatmaps[m], f"this data: {m}") for m in sorted(heatmaps)}
    panels.update({f"paper: {m}": (paper[m], f"paper (nuScenes): {m}") for m in sorted(paper or {})})
    return plot_heatmap_panels(panels)


@dataclass
class PredictedExample:
    """One example's observed and predicted paths, in the scene frame (m), with
    the scene's map raster (built by ``riskpred.experiments.predictions``)."""

    case: str  # what the example shows, e.g. "high-risk moving vehicle"
    node_type: str
    scene: str
    t: int  # timestep index in the scene
    agent: str
    location_weight: float
    history: np.ndarray  # [H, 2] observed positions, oldest first
    truth: np.ndarray  # [T, 2] the future
    most_likely: np.ndarray  # [T, 2]
    samples: np.ndarray  # [S, T, 2]
    raster: np.ndarray | None  # [C, X, Y] uint8 map layers of the node type, pixel (i, j) at (i, j) / resolution
    resolution: float  # raster pixels per metre


MAP_LAYER_COLOURS = ("#d9d9d9", "#9ecae1", "#fdd0a2")  # the raster's channels, drawn in this order


def _map_crop(ax: Axes, raster: np.ndarray, resolution: float, box: tuple[float, float, float, float]) -> None:
    """The raster's layers inside ``box`` (x0, x1, y0, y1 in m), each channel
    in its colour of ``MAP_LAYER_COLOURS`` where it is set."""
    x0, x1, y0, y1 = (int(np.clip(np.floor(v * resolution), 0, n)) for v, n in
                      zip(box, (raster.shape[1],) * 2 + (raster.shape[2],) * 2))
    if x1 <= x0 or y1 <= y0:
        return
    extent = (x0 / resolution, x1 / resolution, y0 / resolution, y1 / resolution)
    for channel, colour in zip(raster[:, x0:x1, y0:y1], MAP_LAYER_COLOURS):
        layer = np.ma.masked_equal(channel.T, 0)  # [Y, X]: rows are y
        ax.imshow(layer, origin="lower", extent=extent, cmap=_single_colour(colour), vmin=0, vmax=255,
                  interpolation="nearest", alpha=0.8)


def _single_colour(colour: str):
    from matplotlib.colors import ListedColormap

    return ListedColormap([colour])


def plot_predictions(examples: Sequence[PredictedExample], titles: Sequence[str] | None = None, n_cols: int = 2,
                     margin_m: float = 8.0, max_samples: int = 100) -> Figure:
    """One panel per example: the map around it, the observed history (black),
    the true future (green), up to ``max_samples`` sampled futures (thin blue,
    translucent: their density shows the predicted distribution) and the
    most-likely path (red), framed on all of them plus ``margin_m`` metres."""
    if not examples:
        raise ValueError("plot_predictions: no examples to draw")
    titles = list(titles) if titles is not None else [f"{e.case}\n{e.scene} t={e.t}, weight {e.location_weight:.1f}"
                                                      for e in examples]
    fig, axes = page_figure(len(examples), columns=n_cols, panel_height_in=3.6)
    for ax, e, title in zip(axes, examples, titles):
        shown = e.samples[:max_samples]
        points = np.concatenate([e.history, e.truth, e.most_likely, shown.reshape(-1, 2)])
        lo, hi = np.nanmin(points, axis=0) - margin_m, np.nanmax(points, axis=0) + margin_m
        half = 0.5 * float(np.max(hi - lo))  # a square frame, so the map is not stretched
        mid = 0.5 * (lo + hi)
        box = (mid[0] - half, mid[0] + half, mid[1] - half, mid[1] + half)
        if e.raster is not None:
            _map_crop(ax, e.raster, e.resolution, box)
        for k, path in enumerate(shown):
            ax.plot(path[:, 0], path[:, 1], color="tab:blue", lw=0.6, alpha=0.15,
                    label="samples" if k == 0 else None)
        ax.plot(e.history[:, 0], e.history[:, 1], "k.-", lw=1.5, label="history")
        ax.plot(e.truth[:, 0], e.truth[:, 1], ".-", color="tab:green", lw=1.5, label="ground truth")
        ax.plot(e.most_likely[:, 0], e.most_likely[:, 1], ".--", color="tab:red", lw=1.5, label="most likely")
        ax.set_xlim(box[0], box[1])
        ax.set_ylim(box[2], box[3])
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=MIN_FONT_PT)
        ax.set_xlabel("x (m, scene frame)")
        ax.set_ylabel("y (m)")
    # one legend for every panel, below them (off the paths)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=4, fontsize=MIN_FONT_PT)
    return fig
