"""`deckland report FILE [--out DIR]`: landing attempts, outcomes and thesis-ready figures from an MCAP log.

For each landing attempt (FsmState ``attempt`` counter; the land command on fsm/command starts it):
outcome (from the ContactEvent on deckland/sim/contact when present, else from the FSM reaching LANDED or aborting),
touchdown error, closing speed, time to land (land command to contact), time in each FSM state, largest horizontal
error per state, land-permission decisions and aborts. Times are log (receive) times of the recorder, one clock.

Writes ``report.json`` (per attempt the SIL report's field names: ``outcome``, ``touchdown_error_m``,
``touchdown_rel_vz_mps``, ``time_to_land_s``) and PNG figures beside it, and prints a summary table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from .reader import LogError, decoded, read_logs

Series = list[tuple[float, dict]]
STATES = ["IDLE", "TAKEOFF", "HOVER", "DESCENT", "FINAL", "TOUCHDOWN", "LANDED", "ABORT", "FAILSAFE"]
ABORT_STATES = ("ABORT", "FAILSAFE")


def _find_vehicle(series: dict[str, Series], vehicle: str | None) -> str | None:
    if vehicle:
        return vehicle
    for topic in sorted(series):
        parts = topic.split("/")
        if len(parts) == 4 and parts[0] == "deckland" and parts[2:] == ["fsm", "state"]:
            return parts[1]
    for topic in sorted(series):
        parts = topic.split("/")
        if len(parts) == 4 and parts[2:] == ["controller", "command"]:
            return parts[1]
    return None


def _between(s: Series, a: float, b: float) -> Series:
    return [(t, m) for t, m in s if a <= t < b]


def _truth_touchdown(truth: Series, a: float, b: float) -> tuple[float | None, float | None, float | None]:
    """(time, horizontal error, closing speed) at the first SimTruth sample on the deck in [a, b)."""
    prev = None
    for t, m in _between(truth, a, b):
        if m.get("on_deck"):
            ref = prev or m
            err = math.hypot(m["vehicle_north_m"] - m["deck_north_m"], m["vehicle_east_m"] - m["deck_east_m"])
            rel_vz = ref["vehicle_vd_mps"] - ref["deck_vd_mps"]
            return t, err, rel_vz
        prev = m
    return None, None, None


def analyse(series: dict[str, Series], vehicle: str | None = None) -> dict[str, Any]:
    """The report (a JSON-able dict) from decoded topic series {topic: [(log time s, message dict)]}."""
    v = _find_vehicle(series, vehicle)
    t_all = [t for s in series.values() for t, _ in s[:1]] + [t for s in series.values() for t, _ in s[-1:]]
    t0 = min(t_all) if t_all else 0.0
    t_end = max(t_all) if t_all else 0.0
    fsm = series.get(f"deckland/{v}/fsm/state", []) if v else []
    cmds = [(t, m) for t, m in series.get(f"deckland/{v}/fsm/command", []) if m.get("command") == "land"] if v \
        else []
    contacts = series.get("deckland/sim/contact", [])
    truth = series.get("deckland/sim/truth", [])

    # attempt starts: the land command, else the first FsmState carrying the new attempt number
    starts: list[tuple[int, float, str]] = []  # (attempt, start time, what started it)
    seen: set[int] = set()
    prev_start = -math.inf
    for t, m in fsm:
        n = int(m.get("attempt", 0))
        if n > 0 and n not in seen:
            seen.add(n)
            cands = [tc for tc, _ in cmds if prev_start < tc <= t + 0.5]
            start, how = (cands[-1], "land command") if cands else (t, "fsm attempt counter")
            starts.append((n, start, how))
            prev_start = start
    if not fsm:
        starts = [(i + 1, t, "land command") for i, (t, _) in enumerate(cmds)]

    attempts = []
    for i, (n, a, how) in enumerate(starts):
        b = starts[i + 1][1] if i + 1 < len(starts) else t_end + 1e-6
        f = _between(fsm, a, b)
        # transitions, time in state, max errors
        transitions = []
        time_in: dict[str, float] = {}
        max_err: dict[str, float] = {}
        prev_state = None
        for j, (t, m) in enumerate(f):
            st = m["state"]
            if st != prev_state:
                transitions.append({"t_s": round(t - t0, 3), "from": prev_state, "to": st,
                                    "reason": m.get("reason", "")})
                prev_state = st
            if j + 1 < len(f):
                time_in[st] = time_in.get(st, 0.0) + (f[j + 1][0] - t)
            max_err[st] = max(max_err.get(st, 0.0), float(m.get("horizontal_error_m", 0.0)))
        truth_err: dict[str, float] = {}
        if truth and f:
            k = 0
            for t, m in _between(truth, a, b):
                while k + 1 < len(f) and f[k + 1][0] <= t:
                    k += 1
                if f[k][0] > t:
                    continue
                st = f[k][1]["state"]
                e = math.hypot(m["vehicle_north_m"] - m["deck_north_m"], m["vehicle_east_m"] - m["deck_east_m"])
                truth_err[st] = max(truth_err.get(st, 0.0), e)
        # permission decisions and aborts
        perm_changes = []
        last_perm = None
        permitted_time = 0.0
        for j, (t, m) in enumerate(f):
            p = bool(m.get("land_permission"))
            if p != last_perm:
                perm_changes.append({"t_s": round(t - t0, 3), "permitted": p,
                                     "policy": m.get("permission_policy", ""), "state": m["state"]})
                last_perm = p
            if p and j + 1 < len(f):
                permitted_time += f[j + 1][0] - t
        aborts = [{"t_s": tr["t_s"], "state": tr["to"], "reason": tr["reason"]}
                  for tr in transitions if tr["to"] in ABORT_STATES]
        landed_t = next((t for t, m in f if m["state"] == "LANDED"), None)
        contact = next(((t, m) for t, m in contacts if a <= t < b), None)
        td_t, td_err, td_vz = _truth_touchdown(truth, a, b)
        rec: dict[str, Any] = {"attempt": n, "started_by": how, "land_command_s": round(a - t0, 3),
                               "end_s": round(min(b, t_end) - t0, 3)}
        if contact is not None:
            ct, cm = contact
            rec.update(outcome=cm["outcome"], touchdown_error_m=cm["touchdown_error_m"],
                       touchdown_rel_vz_mps=cm["touchdown_rel_vz_mps"], time_to_land_s=round(ct - a, 3),
                       touchdown_source="contact_event", contact_s=round(ct - t0, 3),
                       deck_tilt_rad=cm.get("deck_tilt_rad"), vehicle_tilt_rad=cm.get("vehicle_tilt_rad"))
        else:
            if landed_t is not None:
                outcome = "landed"
            elif aborts:
                outcome = "aborted"
            else:
                outcome = "incomplete"
            rec["outcome"] = outcome
            if td_t is not None and td_err is not None and td_vz is not None:  # all or none
                rec.update(touchdown_error_m=round(td_err, 4), touchdown_rel_vz_mps=round(td_vz, 4),
                           time_to_land_s=round(td_t - a, 3), touchdown_source="sim_truth",
                           contact_s=round(td_t - t0, 3))
            elif landed_t is not None:
                m = next(m for t, m in f if m["state"] == "LANDED")
                rec.update(touchdown_error_m=m.get("horizontal_error_m"), touchdown_rel_vz_mps=None,
                           time_to_land_s=round(landed_t - a, 3), touchdown_source="fsm",
                           contact_s=round(landed_t - t0, 3))
            else:
                rec.update(touchdown_error_m=None, touchdown_rel_vz_mps=None, time_to_land_s=None,
                           touchdown_source="none")
        rec.update(
            retries=max((int(m.get("retries", 0)) for _, m in f), default=0),
            aborts=aborts,
            time_in_state_s={s: round(time_in[s], 3) for s in STATES if s in time_in},
            max_horizontal_error_m_by_state={s: round(max_err[s], 4) for s in STATES if s in max_err},
            permission={"changes": perm_changes, "permitted_time_s": round(permitted_time, 3),
                        "first_granted_s": next((c["t_s"] for c in perm_changes if c["permitted"]), None)},
            transitions=transitions,
        )
        if truth_err:
            rec["max_truth_horizontal_error_m_by_state"] = {s: round(truth_err[s], 4) for s in STATES
                                                            if s in truth_err}
        attempts.append(rec)
    return {"vehicle": v, "log_start_unix_s": t0, "duration_s": round(t_end - t0, 3), "attempts": attempts}


# ------------------------------------------------------------------------------------------------ figures

def _col(s: Series, name: str, t0: float, valid: str | None = None) -> tuple[list[float], list[float]]:
    """(times since t0, values) of one numeric field; NaN (a gap in the line) where ``valid`` is false."""
    ts, vs = [], []
    for t, m in s:
        v = m.get(name)
        if isinstance(v, int | float):
            ts.append(t - t0)
            vs.append(float(v) if valid is None or m.get(valid) else math.nan)
    return ts, vs


def figures(series: dict[str, Series], rep: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 10, "axes.grid": True, "grid.alpha": 0.3, "figure.dpi": 150,
                         "savefig.bbox": "tight", "legend.fontsize": 9})
    v = rep["vehicle"]
    t0 = rep["log_start_unix_s"]
    fsm = series.get(f"deckland/{v}/fsm/state", [])
    vel = series.get(f"deckland/{v}/controller/command", [])
    truth = series.get("deckland/sim/truth", [])
    deck = series.get("deckland/platform/state", [])
    rtk = series.get(f"deckland/{v}/rtk/solution", [])
    paths: list[Path] = []

    def decorate(ax) -> None:
        for att in rep["attempts"]:
            ax.axvline(att["land_command_s"], color="k", ls="--", lw=0.8)
            if att.get("contact_s") is not None:
                ax.axvline(att["contact_s"], color="tab:red", ls=":", lw=1.0)

    def save(fig, name: str) -> None:
        p = out / name
        fig.savefig(p)
        plt.close(fig)
        paths.append(p)

    # horizontal error
    if fsm or vel or truth:
        fig, ax = plt.subplots(figsize=(7, 3.2))
        if fsm:
            ax.plot(*_col(fsm, "horizontal_error_m", t0, valid="data_ok"), label="FSM estimate (data ok)")
        elif vel:
            ax.plot(*_col(vel, "horizontal_error_m", t0), label="controller estimate")
        if truth:
            tt = [t - t0 for t, _ in truth]
            ee = [math.hypot(m["vehicle_north_m"] - m["deck_north_m"], m["vehicle_east_m"] - m["deck_east_m"])
                  for _, m in truth]
            ax.plot(tt, ee, label="truth (sim)", alpha=0.8)
        if truth:
            ax.axhline(truth[0][1].get("deck_radius_m", 0.0), color="gray", lw=0.8, label="deck radius")
        decorate(ax)
        ax.set_xlabel("time since log start [s]")
        ax.set_ylabel("horizontal error [m]")
        ax.set_title("Horizontal distance vehicle - deck centre")
        ax.legend(loc="upper right")
        save(fig, "horizontal_error.png")

    # altitude vs deck height (up positive, NED about the RTK origin)
    if truth or (deck and rtk) or fsm:
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        if truth:
            tt = [t - t0 for t, _ in truth]
            ax1.plot(tt, [-m["vehicle_down_m"] for _, m in truth], label="vehicle (truth)")
            ax1.plot(tt, [-m["deck_down_m"] for _, m in truth], label="deck (truth)")
        if deck:
            td, dd = _col(deck, "down_m", t0, valid="valid")
            ax1.plot(td, [-x for x in dd], label="deck (estimate)", ls="--")
        if rtk:
            tr, dr = _col(rtk, "down_m", t0)
            ax1.plot(tr, [-x for x in dr], label="vehicle (RTK)", ls="--")
        ax1.set_ylabel("height above origin [m]")
        ax1.set_title("Altitude and deck height (up positive)")
        ax1.legend(loc="upper right")
        if fsm:
            ax2.plot(*_col(fsm, "height_above_deck_m", t0, valid="data_ok"), label="height above deck")
            ax2.plot(*_col(fsm, "height_ref_m", t0), label="reference", ls="--")
            ax2.legend(loc="upper right")
        ax2.set_ylabel("height above deck [m]")
        ax2.set_xlabel("time since log start [s]")
        decorate(ax1)
        decorate(ax2)
        save(fig, "altitude.png")

    # control outputs
    if vel:
        fig, ax = plt.subplots(figsize=(7, 3.2))
        for name, lab in (("vn_mps", "$v_N$"), ("ve_mps", "$v_E$"), ("vd_mps", "$v_D$ (down +)")):
            ax.plot(*_col(vel, name, t0), label=lab)
        decorate(ax)
        ax.set_xlabel("time since log start [s]")
        ax.set_ylabel("velocity setpoint [m/s]")
        ax.set_title("Controller output (NED)")
        ax.legend(loc="upper right")
        save(fig, "control.png")

    # FSM state timeline
    if fsm:
        fig, ax = plt.subplots(figsize=(7, 2.6))
        used = [s for s in STATES if any(m["state"] == s for _, m in fsm)]
        y = {s: i for i, s in enumerate(used)}
        cmap = plt.get_cmap("tab10")
        seg_start = fsm[0][0]
        cur = fsm[0][1]["state"]
        for t, m in fsm[1:] + [(fsm[-1][0], {"state": None})]:
            if m["state"] != cur or m["state"] is None:
                ax.broken_barh([(seg_start - t0, max(t - seg_start, 1e-3))], (y[cur] - 0.4, 0.8),
                               color=cmap(STATES.index(cur) % 10))
                seg_start, cur = t, m["state"]
        ax.set_yticks(range(len(used)), used)
        decorate(ax)
        ax.set_xlabel("time since log start [s]")
        ax.set_title("Landing state machine")
        save(fig, "fsm_timeline.png")

        fig, ax = plt.subplots(figsize=(7, 2.6))
        tt = [t - t0 for t, _ in fsm]
        ax.step(tt, [1.0 if m.get("land_permission") else 0.0 for _, m in fsm], where="post", label="permission")
        ax.step(tt, [1.05 if m.get("land_requested") else 0.05 for _, m in fsm], where="post",
                label="land requested", ls="--")
        ax.step(tt, [0.95 if m.get("data_ok") else -0.05 for _, m in fsm], where="post", label="data ok", ls=":")
        ax.set_yticks([0, 1], ["no", "yes"])
        decorate(ax)
        ax.set_xlabel("time since log start [s]")
        ax.set_title("Land permission (policy: " + str(fsm[-1][1].get("permission_policy", "")) + ")")
        ax.legend(loc="center right")
        save(fig, "land_permission.png")
    # one close-up per attempt: from the land command to its end, states shaded
    cmap = plt.get_cmap("tab10")
    for att in rep["attempts"]:
        a_s, b_s = att["land_command_s"], att["end_s"]
        if att.get("contact_s") is not None:
            b_s = min(b_s, att["contact_s"] + 3.0)
        win = [(t, m) for t, m in fsm if a_s - 1.0 <= t - t0 <= b_s]
        if not win:
            continue
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        ta = t0 + a_s
        for ax in (ax1, ax2):
            seg_start, cur = win[0][0], win[0][1]["state"]
            for t, m in win[1:] + [(win[-1][0], {"state": None})]:
                if m["state"] != cur:
                    ax.axvspan(seg_start - ta, t - ta, color=cmap(STATES.index(cur) % 10), alpha=0.12, lw=0)
                    if ax is ax1 and t - seg_start > 0.04 * (b_s - a_s + 1.0):
                        ax.text((seg_start + t) / 2 - ta, 1.0, cur, transform=ax.get_xaxis_transform(),
                                ha="center", va="bottom", fontsize=7)
                    seg_start, cur = t, m["state"]
            if att.get("contact_s") is not None:
                ax.axvline(att["contact_s"] - a_s, color="tab:red", ls=":", lw=1.0)
        ax1.plot([t - ta for t, _ in win], [m.get("horizontal_error_m", math.nan) if m.get("data_ok") else math.nan
                                            for _, m in win], label="FSM estimate")
        tw = [(t, m) for t, m in truth if a_s - 1.0 <= t - t0 <= b_s]
        if tw:
            ax1.plot([t - ta for t, _ in tw], [math.hypot(m["vehicle_north_m"] - m["deck_north_m"],
                                                          m["vehicle_east_m"] - m["deck_east_m"]) for _, m in tw],
                     label="truth (sim)")
        ax1.set_ylabel("horizontal error [m]")
        ax1.legend(loc="upper right")
        ax2.plot([t - ta for t, _ in win], [m.get("height_above_deck_m", math.nan) if m.get("data_ok") else math.nan
                                            for _, m in win], label="height above deck")
        ax2.plot([t - ta for t, _ in win], [m.get("height_ref_m", math.nan) for _, m in win], ls="--",
                 label="reference")
        ax2.set_ylabel("height above deck [m]")
        ax2.set_xlabel("time since the land command [s]")
        ax2.legend(loc="upper right")
        td = att.get("touchdown_error_m")
        fig.suptitle(f"Attempt {att['attempt']}: {att['outcome']}"
                     + (f", touchdown error {td:.2f} m" if isinstance(td, int | float) else ""), y=1.02)
        save(fig, f"attempt{att['attempt']}_landing.png")
    return paths


# ------------------------------------------------------------------------------------------------ CLI

def _fmt(x: Any, spec: str) -> str:
    if x is None:
        width = int(spec.split(".")[0] or 0)
        return "-".rjust(width)
    return format(x, spec)


def summary_table(rep: dict[str, Any]) -> str:
    head = (f"{'attempt':>7s}  {'outcome':12s}  {'td error m':>10s}  {'rel vz m/s':>10s}  {'to land s':>9s}  "
            f"{'retries':>7s}  {'aborts':>6s}  {'max err FINAL m':>15s}  source")
    lines = [head, "-" * len(head)]
    for a in rep["attempts"]:
        lines.append(f"{a['attempt']:7d}  {a['outcome']:12s}  {_fmt(a['touchdown_error_m'], '10.3f')}  "
                     f"{_fmt(a['touchdown_rel_vz_mps'], '10.3f')}  {_fmt(a['time_to_land_s'], '9.2f')}  "
                     f"{a['retries']:7d}  {len(a['aborts']):6d}  "
                     f"{_fmt(a['max_horizontal_error_m_by_state'].get('FINAL'), '15.3f')}  {a['touchdown_source']}")
    if not rep["attempts"]:
        lines.append("(no landing attempt in this log)")
    return "\n".join(lines)


def make_report(path: Path | list[Path], out: Path, vehicle: str | None = None,
                with_figures: bool = True) -> dict[str, Any]:
    """Analyse one log (or a rotated chain of files, given as a list), write figures + report.json into out."""
    paths = path if isinstance(path, list) else [path]
    log = read_logs(paths)
    series = {topic: decoded(msgs) for topic, msgs in log.by_topic().items()}
    rep = analyse(series, vehicle)
    rep["log"] = str(paths[0]) if len(paths) == 1 else [str(p) for p in paths]
    rep["log_state"] = "complete" if log.walk.has_footer else f"truncated: {log.walk.reason}"
    out.mkdir(parents=True, exist_ok=True)
    figs = figures(series, rep, out) if with_figures else []
    rep["figures"] = [p.name for p in figs]
    (out / "report.json").write_text(json.dumps(rep, indent=2))
    return rep


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="deckland report", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("file", type=Path, nargs="+", help="MCAP log (several: a rotated chain, read as one log)")
    p.add_argument("--out", type=Path, default=None, help="output directory (default FILE without .mcap + _report)")
    p.add_argument("--vehicle", default=None, help="vehicle id (default: the one with an fsm/state topic)")
    p.add_argument("--no-figures", action="store_true", help="only report.json and the table")
    args = p.parse_args(argv)
    missing = [f for f in args.file if not f.is_file()]
    if missing:
        print(f"deckland report: no such file: {missing[0]}", file=sys.stderr)
        return 2
    first = args.file[0]
    out = args.out or first.with_name(first.stem + "_report")
    try:
        rep = make_report(args.file, out, args.vehicle, not args.no_figures)
    except LogError as exc:
        print(f"deckland report: {exc}", file=sys.stderr)
        return 2
    print(f"log: {' '.join(map(str, args.file))} ({rep['log_state']}), vehicle {rep['vehicle']}, {rep['duration_s']:.1f} s")
    print(summary_table(rep))
    print(f"\nwrote {out / 'report.json'} and {len(rep['figures'])} figures in {out}")
    return 0
