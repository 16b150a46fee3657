"""A zenoh router: the meeting point of the services (SIL on a laptop, or the ground computer in the field)."""

from __future__ import annotations

import argparse

from deckland.shared.service import Service, ServiceContext


def add_arguments(p: argparse.ArgumentParser) -> None:
    pass


def scope(args: argparse.Namespace, vehicle: str) -> str:
    return "ground"


def run(ctx: ServiceContext) -> int:
    ctx.zenoh.mode = "router"
    if not ctx.zenoh.listen:
        ctx.zenoh.listen = ["tcp/127.0.0.1:7447"]
    if ctx.zenoh.connect == ["tcp/127.0.0.1:7447"]:
        ctx.zenoh.connect = []
    svc = Service(ctx)
    svc.log.info("zenoh router listening on %s", ", ".join(ctx.zenoh.listen))
    return svc.run(None, rate_hz=2.0)
