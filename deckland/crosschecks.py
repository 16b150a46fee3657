"""Facts two services must agree on, checked wherever both services' parameters are known together: a lockstep or
envelope profile (:func:`deckland.lockstep.validate_profile`) and a config file, which every `deckland run`, the SIL
launcher and the deployed units load before anything starts (:func:`deckland.cli.check_config_file`).

Each service checks its own parameters (its Params class); what one service assumes of another is checked here, once.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from deckland.services.controller.params import ControllerParams
from deckland.services.fsm.params import FsmParams
from deckland.shared.params import ParamError, load


def cross_checks(fsm: FsmParams | None, ctl: ControllerParams | None) -> list[str]:
    """With the predictive policy: the fsm's push model takes the deck's heave rate as far ahead as the controller
    feeds it forward (``HEAVE_LEAD_S``, when it models the vehicle's response), and times the push with the
    controller's flare (``FLARE_HEIGHT_M``, ``FLARE_RATE_MPS``). With every policy: the two measure heights above
    the deck from the same point of the vehicle (``vehicle_height_offset_m``: the fsm's height references are flown
    by the controller). One message per problem."""
    if fsm is None or ctl is None:
        return []
    problems = []
    if abs(fsm.vehicle_height_offset_m - ctl.vehicle_height_offset_m) > 1e-9:
        problems.append(f"[fsm] vehicle_height_offset_m ({fsm.vehicle_height_offset_m:g} m) must equal [controller] "
                        f"vehicle_height_offset_m ({ctl.vehicle_height_offset_m:g} m): the controller flies the "
                        "fsm's heights above the deck")
    if fsm.permission_policy != "predictive":
        return problems
    if fsm.vehicle_response_model and abs(fsm.push_heave_lead_s - ctl.heave_lead_s) > 1e-9:
        problems.append(f"[fsm] push_heave_lead_s ({fsm.push_heave_lead_s:g} s) must equal [controller] heave_lead_s "
                        f"({ctl.heave_lead_s:g} s): the push model flies the controller's lead")
    for fsm_name, ctl_name, unit in (("push_flare_height_m", "touchdown_flare_height_m", "m"),
                                     ("push_flare_rate_mps", "touchdown_flare_rate_mps", "m/s")):
        a, b = getattr(fsm, fsm_name), getattr(ctl, ctl_name)
        if abs(a - b) > 1e-9:
            problems.append(f"[fsm] {fsm_name} ({a:g} {unit}) must equal [controller] {ctl_name} ({b:g} {unit}): "
                            "the fsm times the push with the controller's flare")
    return problems


def _table(section: Any, scope: str | None) -> dict[str, Any]:
    """The values a service of ``scope`` reads from its config section: its per-instance table when there is one
    (used instead of the section, as `deckland run` does), else the section without the per-instance tables."""
    if not isinstance(section, dict):
        return {}
    if scope is not None and isinstance(section.get(scope), dict):
        return dict(section[scope])
    return {k: v for k, v in section.items() if not isinstance(v, dict)}


def config_cross_checks(cfg: Mapping[str, Any]) -> list[str]:
    """:func:`cross_checks` for the fsm and controller a config file configures: the shared tables and every
    vehicle with a per-instance table of either. Values a service refuses are left to that service's own start."""
    fsm_s, ctl_s = cfg.get("fsm", {}), cfg.get("controller", {})
    scopes: set[str | None] = {None}
    for s in (fsm_s, ctl_s):
        if isinstance(s, dict):
            scopes |= {k for k, v in s.items() if isinstance(v, dict)}
    problems: list[str] = []
    for scope in sorted(scopes, key=lambda s: s or ""):
        try:
            fsm, ctl = load(FsmParams, _table(fsm_s, scope)), load(ControllerParams, _table(ctl_s, scope))
        except ParamError:
            continue
        where = f" (vehicle {scope!r})" if scope is not None else ""
        problems += [p + where for p in cross_checks(fsm, ctl)]
    return problems
