"""The report's figures (matplotlib, Agg): each metric against the round's varied factor, as grouped
bars with their 95 % intervals (one group per factor value, one bar per series value: D3ARC / D3AR in
the cooperation round), and the time split per robot as stacked bars."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .metrics import BY_KEY

# The panels of the metrics figure: metric keys drawn together (MD: the mean as bars, the median as marks).
PANELS = (("msr_pct",), ("mtlr_pct",), ("md_avg_min", "md_median_min"), ("tufd_min",), ("mscs_pct",),
          ("fpds_pct",), ("mlfa_pct",))
TIME_PARTS = (("movement_time_min", "Movement", "mtp_pct"), ("computation_time_min", "Computation", "ctp_pct"),
              ("transmission_time_min", "Transmission", "ttp_pct"))
SERIES_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")
PART_COLOURS = ("#4c72b0", "#dd8452", "#55a868")
HATCHES = ("", "//", "..", "xx", "\\\\", "oo")


def _grid(report):
    """Factor labels along x, series labels, and the setup at each (x, series) cell (None if absent)."""
    from .report import value_label

    def values(key):
        seen = []
        for s in report.setups:
            v = s.setup.get(key) if key else None
            if v not in seen:
                seen.append(v)
        return seen

    xs, series = values(report.factor), values(report.series)
    cells = {(s.setup.get(report.factor) if report.factor else None,
              s.setup.get(report.series) if report.series else None): s for s in report.setups}
    x_labels = [value_label(report.factor, x) if report.factor else "all" for x in xs]
    s_labels = [value_label(report.series, v) if report.series else None for v in series]
    return xs, series, x_labels, s_labels, cells


def _bar_positions(n_x: int, n_series: int):
    width = 0.8 / max(1, n_series)
    return width, [np.arange(n_x) + (j - (n_series - 1) / 2) * width for j in range(n_series)]


def _errors(estimates):
    values = np.array([np.nan if e is None or e.value is None else e.value for e in estimates])
    lo = np.array([np.nan if e is None or e.lo is None else e.lo for e in estimates])
    hi = np.array([np.nan if e is None or e.hi is None else e.hi for e in estimates])
    return values, np.vstack([values - lo, hi - values])


def plot_round(report, out: Path, stem: str) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs, series, x_labels, s_labels, cells = _grid(report)
    width, positions = _bar_positions(len(xs), len(series))
    factor_name = report.factor.split(".")[-1] if report.factor else ""

    fig, axes = plt.subplots(2, 4, figsize=(15, 7))
    for ax, keys in zip(axes.flat, PANELS):
        main = BY_KEY[keys[0]]
        for j, sv in enumerate(series):
            ests = [cells[(x, sv)].metrics[main.key] if (x, sv) in cells else None for x in xs]
            values, err = _errors(ests)
            # One series (rounds 1 and 3): a colour per factor value; else a colour per series.
            colours = ([SERIES_COLOURS[i % len(SERIES_COLOURS)] for i in range(len(xs))] if len(series) == 1
                       else SERIES_COLOURS[j % len(SERIES_COLOURS)])
            ax.bar(positions[j], np.nan_to_num(values), width, yerr=np.nan_to_num(err), capsize=3,
                   color=colours, label=s_labels[j])
            for x, v in zip(positions[j], values):
                if np.isnan(v):
                    ax.text(x, 0, "n/a", ha="center", va="bottom", fontsize=8, color="grey")
            for extra in keys[1:]:
                marks, _ = _errors([cells[(x, sv)].metrics[extra] if (x, sv) in cells else None for x in xs])
                ax.plot(positions[j], marks, "D", color="black", markersize=5,
                        label=BY_KEY[extra].label if j == 0 else None)
        ax.set_title(" / ".join(BY_KEY[k].label for k in keys) + f" ({main.unit})")
        ax.set_xticks(np.arange(len(xs)), x_labels)
        ax.set_xlabel(factor_name)
        if main.unit == "%":
            ax.set_ylim(0, 105)
        ax.grid(axis="y", alpha=0.3)
        if len(keys) > 1 or (s_labels[0] is not None and ax is axes.flat[0]):
            ax.legend(fontsize=8)
    _time_split(axes.flat[len(PANELS)], xs, series, x_labels, s_labels, cells, width, positions, factor_name)
    fig.suptitle(f"{report.name}: {report.title}")
    fig.tight_layout()
    metrics_png = out / f"{stem}-metrics.png"
    fig.savefig(metrics_png, dpi=90)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(max(5.0, 1.4 * len(xs) * max(1, len(series))), 4.5))
    _time_split(ax, xs, series, x_labels, s_labels, cells, width, positions, factor_name, shares=True)
    fig.suptitle(f"{report.name}: time per robot")
    fig.tight_layout()
    time_png = out / f"{stem}-time.png"
    fig.savefig(time_png, dpi=90)
    plt.close(fig)
    return [metrics_png, time_png]


def _time_split(ax, xs, series, x_labels, s_labels, cells, width, positions, factor_name, shares=False):
    """Movement, computation and transmission per robot (min), stacked; with ``shares`` each part is
    labelled with its MTP / CTP / TTP."""
    def part(key, sv):
        return np.nan_to_num(_errors([cells[(x, sv)].metrics[key] if (x, sv) in cells else None for x in xs])[0])

    # A share is written inside its part only where the part is tall enough to hold the text.
    tallest = max([float(sum(part(key, sv) for key, _, _ in TIME_PARTS).max(initial=0.0)) for sv in series],
                  default=0.0)
    for j, sv in enumerate(series):
        bottom = np.zeros(len(xs))
        for (key, name, share_key), colour in zip(TIME_PARTS, PART_COLOURS):
            values = part(key, sv)
            ax.bar(positions[j], values, width, bottom=bottom, color=colour, hatch=HATCHES[j % len(HATCHES)],
                   edgecolor="white", label=name if j == 0 else None)
            if shares:
                for i, x in enumerate(xs):
                    share = cells[(x, sv)].metrics[share_key].value if (x, sv) in cells else None
                    if share is not None and values[i] > 0.06 * tallest:
                        ax.text(positions[j][i], bottom[i] + values[i] / 2, f"{share:.0f}%", ha="center",
                                va="center", fontsize=7, color="white")
            bottom += values
        if s_labels[j] is not None:
            for i in range(len(xs)):
                ax.text(positions[j][i], bottom[i], s_labels[j], ha="center", va="bottom", fontsize=7)
    ax.set_title("Time split per robot (min)")
    ax.set_xticks(np.arange(len(xs)), x_labels)
    ax.set_xlabel(factor_name)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
