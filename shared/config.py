"""The deckland config file (TOML): vehicle id, zenoh settings and one table per service.

    vehicle = "hexa1"

    [zenoh]
    mode = "peer"
    connect = ["tcp/192.168.1.10:7447"]
    multicast = false

    [controller]          # parameters of the controller (live values: `deckland params get controller`)
    kp_alt = 0.4

    [controller.hexa2]    # per-instance table (by the service's scope), used instead of [controller] there
    kp_alt = 0.5

    [rtk-relay.platform]  # options of one rtk-relay instance, by rover name
    source = "tcpcli://127.0.0.1:52001"

Unknown sections and keys are refused (`check_config`), naming the closest valid one.
"""

from __future__ import annotations

import difflib
import tomllib
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any

from .zenoh_config import FILE_KEYS

DEFAULT_VEHICLE = "hexa1"


class ConfigError(ValueError):
    pass


def load_config(path: str | None) -> dict[str, Any]:
    if not path:
        return {}
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from exc
    return data


#: keys of the [zenoh] table
ZENOH_KEYS: tuple[str, ...] = FILE_KEYS
#: top-level keys that are not tables
TOP_LEVEL_KEYS: tuple[str, ...] = ("vehicle",)


def _unknown(what: str, name: str, valid: Collection[str]) -> str:
    close = difflib.get_close_matches(name, list(valid), n=1)
    if close:
        return f"unknown {what} {name!r} (did you mean {close[0]!r}?)"
    return f"unknown {what} {name!r} (valid: {', '.join(sorted(valid))})"


def check_config(data: Mapping[str, Any], sections: Mapping[str, Collection[str]], source: str = "config file") -> None:
    """Refuse unknown sections and keys, naming the closest valid one. ``sections``: service name -> the keys its
    table takes. In a service's table, a table-valued key that is not one of its keys is a per-instance table
    (``[rtk-relay.platform]``), checked against the same keys. Raises ConfigError listing every problem."""
    problems: list[str] = []
    top = [*TOP_LEVEL_KEYS, "zenoh", *sections]
    for name, value in data.items():
        if name == "vehicle":
            if not isinstance(value, str):
                problems.append(f"vehicle must be a string, got {value!r}")
        elif name == "zenoh" or name in sections:
            valid = ZENOH_KEYS if name == "zenoh" else sections[name]
            if not isinstance(value, dict):
                problems.append(f"[{name}] must be a table, got {value!r}")
                continue
            for key, sub in value.items():
                if key in valid:
                    continue
                if name != "zenoh" and isinstance(sub, dict):  # per-instance table
                    problems += [_unknown(f"key in [{name}.{key}]:", k, valid) for k in sub if k not in valid]
                else:
                    problems.append(_unknown(f"key in [{name}]:", key, valid))
        elif isinstance(value, dict):
            problems.append(_unknown("section", f"[{name}]", [f"[{t}]" for t in top if t not in TOP_LEVEL_KEYS]))
        else:
            problems.append(_unknown("top-level key", name, top))
    if problems:
        raise ConfigError(f"{source}: " + "; ".join(problems))


def parse_param_overrides(items: list[str] | None) -> dict[str, Any]:
    """``["kp_alt=0.4", "policy=thesis"]`` -> {"kp_alt": 0.4, "policy": "thesis"} (numbers and booleans parsed)."""
    out: dict[str, Any] = {}
    for item in items or []:
        name, sep, raw = item.partition("=")
        if not sep or not name:
            raise ConfigError(f"--param expects NAME=VALUE, got {item!r}")
        value: Any = raw
        low = raw.strip().lower()
        if low in ("true", "false"):
            value = low == "true"
        else:
            try:
                value = int(raw)
            except ValueError:
                try:
                    value = float(raw)
                except ValueError:
                    value = raw
        out[name.strip()] = value
    return out
