"""Typed, validated parameters: one structure per service, editable live.

Declare a service's parameters as a ``Params`` subclass whose fields are ``Annotated`` with :func:`Float`,
:func:`Int`, :func:`Bool`, :func:`Text` or :func:`Choice` (unit, range, description), with the default as the field's
value; the type inside ``Annotated`` is the field's Python type (``Literal[...]`` of the choices for a ``Choice``)::

    class ControllerParams(Params, kw_only=True):
        kp_z: Annotated[float, Float("1/s", 0.0, 10.0, "Altitude PID proportional gain")] = 1.3
        yaw_mode: Annotated[Literal["fixed", "ship"], Choice("Heading to hold")] = "ship"

Each helper returns the ``msgspec.Meta`` that msgspec validates against (and :func:`definitions` reads), so mypy
sees an ordinary typed field.

Values outside their range are refused with a message naming the parameter, its range and unit.
"""

from __future__ import annotations

from typing import Any, TypeVar

import msgspec

from .messages import ParamDefinition

P = TypeVar("P", bound="Params")


class ParamError(ValueError):
    """Refused parameter values. ``errors`` maps each parameter name to the reason."""

    def __init__(self, errors: dict[str, str]):
        self.errors = errors
        super().__init__("; ".join(f"{k}: {v}" for k, v in errors.items()))


class Params(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """Base class of every service's parameter structure."""


def Float(unit: str, lo: float | None, hi: float | None, description: str) -> msgspec.Meta:  # noqa: N802
    """A float parameter in ``[lo, hi]`` (None: unbounded), in ``unit``: ``Annotated[float, Float(...)]``."""
    return msgspec.Meta(ge=lo, le=hi, description=description, extra={"unit": unit})


def Int(unit: str, lo: int | None, hi: int | None, description: str) -> msgspec.Meta:  # noqa: N802
    """An int parameter in ``[lo, hi]`` (None: unbounded), in ``unit``: ``Annotated[int, Int(...)]``."""
    return msgspec.Meta(ge=lo, le=hi, description=description, extra={"unit": unit})


def Bool(description: str) -> msgspec.Meta:  # noqa: N802
    """A bool parameter: ``Annotated[bool, Bool(...)]``."""
    return msgspec.Meta(description=description)


def Choice(description: str) -> msgspec.Meta:  # noqa: N802
    """One of the strings of the ``Literal``: ``Annotated[Literal["a", "b"], Choice(...)]``."""
    return msgspec.Meta(description=description)


def Text(description: str) -> msgspec.Meta:  # noqa: N802
    """A free string parameter: ``Annotated[str, Text(...)]``."""
    return msgspec.Meta(description=description)


def definitions(cls: type[Params]) -> list[ParamDefinition]:
    info = msgspec.inspect.type_info(cls)
    out: list[ParamDefinition] = []
    for fld in info.fields:  # type: ignore[attr-defined]
        t = fld.type
        extra: dict[str, Any] = {}
        desc = ""
        lo = hi = None
        if isinstance(t, msgspec.inspect.Metadata):
            extra = t.extra or {}
            desc = (t.extra_json_schema or {}).get("description", "")
            t = t.type
        choices: list[str] = []
        if isinstance(t, msgspec.inspect.FloatType):
            kind = "float"
            lo, hi = t.ge, t.le
        elif isinstance(t, msgspec.inspect.IntType):
            kind = "int"
            lo, hi = t.ge, t.le
        elif isinstance(t, msgspec.inspect.BoolType):
            kind = "bool"
        elif isinstance(t, msgspec.inspect.LiteralType):
            kind = "str"
            choices = [str(v) for v in t.values]
        else:
            kind = "str"
        out.append(
            ParamDefinition(
                name=fld.name,
                type=kind,  # type: ignore[arg-type]
                default=fld.default if fld.default is not msgspec.NODEFAULT else "",
                unit=str(extra.get("unit", "")),
                min=lo,
                max=hi,
                choices=choices,
                description=desc,
            )
        )
    return out


def _describe(d: ParamDefinition) -> str:
    rng = ""
    if d.min is not None or d.max is not None:
        rng = f" in [{'-inf' if d.min is None else d.min}, {'inf' if d.max is None else d.max}]"
    unit = f" {d.unit}" if d.unit else ""
    if d.choices:
        return f"must be one of {', '.join(d.choices)}"
    return f"must be a {d.type}{rng}{unit}"


def load(cls: type[P], values: dict[str, Any] | None = None) -> P:
    """Build a parameter structure from defaults plus ``values``; raises ParamError with every problem."""
    return update(cls(), values or {})


def update(current: P, changes: dict[str, Any]) -> P:
    """Return ``current`` with ``changes`` applied, all-or-nothing. Raises ParamError naming each refused key."""
    cls = type(current)
    defs = {d.name: d for d in definitions(cls)}
    errors: dict[str, str] = {}
    merged = msgspec.structs.asdict(current)
    for name, value in changes.items():
        if name not in defs:
            errors[name] = f"unknown parameter of {cls.__name__} (known: {', '.join(defs)})"
            continue
        d = defs[name]
        if d.type == "float" and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        elif d.type == "int" and isinstance(value, float) and value.is_integer():
            value = int(value)  # a whole float for an integer (MAVLink's PARAM_SET carries floats)
        trial = dict(merged)
        trial[name] = value
        try:
            msgspec.convert(trial, cls)
        except msgspec.ValidationError:
            unit = f" {d.unit}" if d.unit else ""
            errors[name] = f"{value!r}{unit} refused: {_describe(d)}"
            continue
        merged[name] = value
    if errors:
        raise ParamError(errors)
    try:
        return msgspec.convert(merged, cls)
    except msgspec.ValidationError as exc:  # a cross-field check in __post_init__
        raise ParamError({"*": str(exc)}) from exc


def as_dict(p: Params) -> dict[str, Any]:
    return msgspec.structs.asdict(p)
