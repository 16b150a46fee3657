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
