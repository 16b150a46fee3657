"""The deckland config file (TOML): vehicle id, zenoh settings and one table per service.

    vehicle = "hexa1"

    [zenoh]
    mode = "peer"
    connect = ["tcp/192.168.1.10:7447"]
    multicast = false

    [controller]          # parameters of the controller (see `deckland params controller`)
    kp_z = 0.4

    [rtk-relay.platform]  # options of one rtk-relay instance, by rover name
    source = "tcpcli://127.0.0.1:52001"
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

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


def parse_param_overrides(items: list[str] | None) -> dict[str, Any]:
    """``["kp_z=0.4", "policy=thesis"]`` -> {"kp_z": 0.4, "policy": "thesis"} (numbers and booleans parsed)."""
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
