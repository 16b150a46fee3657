"""PNG heatmaps of an envelope sweep (success rate; minimal deck radius), cells annotated. Off the airborne path."""

from __future__ import annotations

from pathlib import Path

from deckland.envelope_stats import CellStats


def heatmaps(out: Path, by_profile: dict[str, list[CellStats]], deck_radius_m: float) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    written: list[Path] = []
    for profile, cells in by_profile.items():
        winds = sorted({c.wind_mps for c in cells})
        seas = sorted({c.sea_state for c in cells})
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
        for ax, (title, getter, cmap, vmin, vmax, fmt) in zip(axes, (
            (f"success rate on a {deck_radius_m:g} m deck", lambda c: 100 * c.success_rate, "RdYlGn", 0, 100, "{:.0f}%"),
            ("minimal deck radius for 99 % (m)", lambda c: c.min_deck_radius_m, "viridis_r", 0,
             max([c.min_deck_radius_m or 0 for c in cells] + [deck_radius_m]), "{:.2f}"),
        ), strict=True):
            grid = np.full((len(seas), len(winds)), np.nan)
            for c in cells:
                v = getter(c)
                if v is not None:
                    grid[seas.index(c.sea_state), winds.index(c.wind_mps)] = v
            im = ax.imshow(grid, origin="lower", cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto")
            ax.set_xticks(range(len(winds)), [f"{w:g}" for w in winds])
            ax.set_yticks(range(len(seas)), [str(s) for s in seas])
            ax.set_xlabel("mean wind (m/s)")
            ax.set_ylabel("sea state")
            ax.set_title(f"{profile}: {title}")
            for i in range(len(seas)):
                for j in range(len(winds)):
                    v = grid[i, j]
                    ax.text(j, i, "none" if np.isnan(v) else fmt.format(v), ha="center", va="center", fontsize=9,
                            color="black")
            fig.colorbar(im, ax=ax)
        path = out / f"heatmap_{profile}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


# ------------------------------------------------------------------------------------------------ SHOL polar chart
def shol_limits(cells: list[CellStats]) -> dict[str, dict[str, float | None]]:
    """Per relative wind direction (one sea state's cells): the largest wind over the deck up to which every cell
    ``pass``es (``proven_mps``) and up to which none ``fail``s (``not_refuted_mps``); None when the calmest fails."""
    out: dict[str, dict[str, float | None]] = {}
    for rel in sorted({c.rel_wind_deg for c in cells if c.rel_wind_deg is not None}):
        row = sorted((c for c in cells if c.rel_wind_deg == rel), key=lambda c: c.wind_over_deck_mps or 0.0)
        lim: dict[str, float | None] = {}
        for name, ok in (("proven_mps", lambda c: c.decision == "pass"),
                         ("not_refuted_mps", lambda c: c.decision != "fail")):
            v = None
            for c in row:
                if not ok(c):
                    break
                v = c.wind_over_deck_mps
            lim[name] = v
        out[f"{rel:g}"] = lim
    return out


def shol_figure(profile: str, cells: list[CellStats], deck_motion: dict[str, dict]):
    """The figure: one polar chart per sea state, 0 deg = wind on the bow at the top, clockwise to starboard (as SHOL
    charts), radius = wind over the deck; dark: proven safe, light: no failure proven, markers per cell."""
    import matplotlib

    matplotlib.use("Agg")
    import math

    import matplotlib.pyplot as plt

    from deckland.envelope_deck import HEAVE_RATE_RMS_LIMIT_MPS, PITCH_RMS_LIMIT_DEG, ROLL_RMS_LIMIT_DEG

    seas = sorted({c.sea_state for c in cells})
    rmax = max((c.wind_over_deck_mps or 0.0) for c in cells) or 1.0
    fig, axes = plt.subplots(1, len(seas), subplot_kw={"projection": "polar"}, figsize=(max(6.4, 4.8 * len(seas)), 6.0),
                             squeeze=False)
    colors = {"pass": "tab:green", "undecided": "tab:orange", "fail": "tab:red"}
    c0 = cells[0]
    for ax, s in zip(axes[0], seas, strict=True):
        mine = [c for c in cells if c.sea_state == s]
        dirs = sorted({c.rel_wind_deg for c in mine if c.rel_wind_deg is not None})
        width = math.radians(min((b - a for a, b in zip(dirs, dirs[1:], strict=False)), default=30.0))
        ax.set_theta_zero_location("N")  # the bow at the top
        ax.set_theta_direction(-1)  # clockwise: starboard on the right
        lims = shol_limits(mine)
        for rel in dirs:
            lim = lims[f"{rel:g}"]
            for key, alpha in (("not_refuted_mps", 0.18), ("proven_mps", 0.55)):
                v = lim[key]
                if v is not None:
                    # half a step of the grid beyond the last good speed would claim unflown winds: shade to it
                    ax.bar(math.radians(rel), max(v, 0.15 * rmax), width=width, bottom=0.0, color="tab:green",
                           alpha=alpha, edgecolor="none", gid=f"safe-{key}-{rel:g}")
        for c in mine:
            ax.plot(math.radians(c.rel_wind_deg or 0.0), c.wind_over_deck_mps or 0.0, "o", ms=4,
                    color=colors.get(c.decision, "black"), gid=f"cell-{c.rel_wind_deg:g}-{c.wind_over_deck_mps:g}")
        ax.set_rlim(0.0, rmax * 1.1)
        ax.set_thetagrids(range(0, 360, 30), ["bow"] + [f"{d}" for d in range(30, 90, 30)] + ["stbd 90"]
                          + [f"{d}" for d in range(120, 180, 30)] + ["stern"] + [f"{d}" for d in range(210, 270, 30)]
                          + ["port 270"] + [f"{d}" for d in range(300, 360, 30)])
        m = deck_motion.get(str(s), {})
        ok = "within" if m.get("within_stanag_4154") else "outside"
        ax.set_title(f"{profile}, sea state {s}\nwind over deck (m/s) from the bow", fontsize=10)
        if m:
            ax.text(0.5, -0.16, (f"deck, 10 min: heave rate RMS {m['heave_rate_rms_mps']:.2f} m/s "
                                 f"(<= {HEAVE_RATE_RMS_LIMIT_MPS:g}), max {m['heave_rate_max_mps']:.2f}\n"
                                 f"roll RMS {m['roll_rms_deg']:.2f} deg (<= {ROLL_RMS_LIMIT_DEG:g}), pitch RMS "
                                 f"{m['pitch_rms_deg']:.2f} deg (<= {PITCH_RMS_LIMIT_DEG:g})\n"
                                 f"heave peak-to-peak {m['heave_peak_to_peak_m']:.2f} m; {ok} STANAG 4154"),
                    transform=ax.transAxes, ha="center", va="top", fontsize=8)
    n_min = min(c.n for c in cells)
    fig.suptitle(f"dark: >= {100 * c0.target:g}% shown at {100 * c0.confidence:g}% confidence; light: not refuted "
                 f"(no cell failed)\ncells: pass (green), undecided (orange), fail (red); >= {n_min} landings per cell",
                 fontsize=9, y=0.99)
    fig.subplots_adjust(left=0.05, right=0.95, top=0.82, bottom=0.2, wspace=0.35)
    return fig


def shol_charts(out: Path, profile: str, cells: list[CellStats], deck_motion: dict[str, dict]) -> list[Path]:
    """``shol_<profile>.svg`` and ``.png`` in ``out``."""
    import matplotlib.pyplot as plt

    fig = shol_figure(profile, cells, deck_motion)
    paths = [out / f"shol_{profile}.svg", out / f"shol_{profile}.png"]
    fig.savefig(paths[0])
    fig.savefig(paths[1], dpi=90)
    plt.close(fig)
    return paths
