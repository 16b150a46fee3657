"""Live uPlot charts over the last minutes: horizontal error, height above deck and deck heave, velocity
commands, FSM state. Fed from :class:`.state.History` by the UI thread."""

from __future__ import annotations

import numpy as np
import viser
import viser.uplot as uplot

from .state import FSM_STATES, History


def _series(label: str, colour: str) -> uplot.Series:
    return uplot.Series(label=label, stroke=colour, width=1.5)


_EMPTY = (np.zeros(2), np.full(2, np.nan))


class PlotsPanel:
    """The x axis is fixed at [-window_s, 0] s (now at the right edge). Not uPlot's auto x range: viser's client keeps
    an auto x range *relative* to the data's extent across updates, and a chart that first got data while its tab was
    hidden stayed on a range that showed only the newest sample (seen in a browser during a SIL landing)."""

    def __init__(self, gui: viser.GuiApi, window_s: float = 180.0) -> None:
        t = uplot.Series(label="t [s]")
        self.window_s = float(window_s)
        scales = x_scale(self.window_s)
        common: dict = dict(aspect=1.9, scales=scales)
        self.err: viser.GuiUplotHandle = gui.add_uplot(
            (*_EMPTY,), (t, _series("horizontal error [m]", "#c62828")), title="Horizontal error to deck centre [m]",
            **common)
        self.height: viser.GuiUplotHandle = gui.add_uplot(
            (_EMPTY[0], _EMPTY[1], _EMPTY[1]),
            (t, _series("height above deck [m]", "#1e5ac8"), _series("deck heave [m]", "#f0a01e")),
            title="Height above deck, deck heave [m]", **common)
        self.vel: viser.GuiUplotHandle = gui.add_uplot(
            (_EMPTY[0], _EMPTY[1], _EMPTY[1], _EMPTY[1]),
            (t, _series("vn [m/s]", "#c62828"), _series("ve [m/s]", "#1b7f3b"), _series("vd [m/s]", "#1e5ac8")),
            title="Velocity command, NED [m/s]", **common)
        # the FSM state with the states' names on the y axis (fixed splits, one per state)
        self.fsm: viser.GuiUplotHandle = gui.add_uplot(
            (*_EMPTY,), (t, uplot.Series(label="state", stroke="#6a1b9a", width=2)),
            title="FSM state",
            axes=fsm_axes(),
            **{**common, "scales": {**scales, "y": uplot.Scale(auto=False, range=(-0.5, len(FSM_STATES) - 0.5))}})

    @property
    def handles(self) -> tuple[viser.GuiUplotHandle, ...]:
        return (self.err, self.height, self.vel, self.fsm)

    def set_window(self, window_s: float) -> None:
        """A new ``plot_window_s``: the x axes follow."""
        if float(window_s) == self.window_s:
            return
        self.window_s = float(window_s)
        for h in self.handles:
            h.scales = {**dict(h.scales or {}), **x_scale(self.window_s)}

    def update(self, history: History, now: float, window_s: float) -> None:
        self.set_window(window_s)
        cols = history.columns(since_t=now - window_s)
        t = cols["t"] - now
        for handle, names in ((self.err, ("horizontal_error_m",)), (self.height, ("height_above_deck_m", "heave_up_m")),
                              (self.vel, ("vn_cmd_mps", "ve_cmd_mps", "vd_cmd_mps")), (self.fsm, ("fsm_state",))):
            data = finite_rows(t, *(cols[n] for n in names))
            if data is not None:
                handle.data = data


def x_scale(window_s: float) -> dict[str, uplot.Scale]:
    return {"x": uplot.Scale(time=False, auto=False, range=(-float(window_s), 0.0))}


def fsm_axes() -> tuple[uplot.Axis, uplot.Axis]:
    """x: time; y: one tick per FSM state, labelled with its name (uPlot takes static splits and values)."""
    return (uplot.Axis(),
            uplot.Axis(splits=tuple(float(i) for i in range(len(FSM_STATES))), values=tuple(FSM_STATES), size=84,
                       font="10px sans-serif"))


def finite_rows(t: np.ndarray, *ys: np.ndarray) -> tuple[np.ndarray, ...] | None:
    """Keep the samples where every series is finite (a NaN makes uPlot draw nothing); None if < 2 remain."""
    ok = np.isfinite(t)
    for y in ys:
        ok &= np.isfinite(y)
    if ok.sum() < 2:
        return None
    return (t[ok], *(y[ok] for y in ys))
