"""The `deckland` command line as a new user meets it: config files with typos, negative coordinates, a busy router
port, `deckland params`, `--version` and shell completion."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import REPO, free_port, wait_for
from deckland.shared.config import ConfigError, check_config, load_config

from deckland import cli


def deckland(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deckland", *args], capture_output=True, text=True, timeout=timeout)


# ------------------------------------------------------------------------------------------------ config files
@pytest.mark.parametrize("text,expect", [
    ("[controler]\nkp_alt = 0.4\n", "unknown section '[controler]' (did you mean '[controller]'?)"),
    ("[zenoh]\nconect = [\"tcp/127.0.0.1:7447\"]\n", "unknown key in [zenoh]: 'conect' (did you mean 'connect'?)"),
    ("vehicel = \"hexa2\"\n", "unknown top-level key 'vehicel' (did you mean 'vehicle'?)"),
    ("[controller]\nkp_altt = 0.5\n", "unknown key in [controller]: 'kp_altt' (did you mean 'kp_alt'?)"),
    ("[rtk-relay.platform]\nsorce = \"tcpcli://127.0.0.1:1\"\n",
     "unknown key in [rtk-relay.platform]: 'sorce' (did you mean 'source'?)"),
    ("[sim]\nwind = 3\n", "unknown key in [sim]: 'wind' (did you mean 'wind_mps'?)"),
    ("[recorder]\noutput_dri = \"x\"\n", "did you mean 'output_dir'?"),
    ("vehicle = 3\n", "vehicle must be a string"),
    ("zenoh = 1\n", "[zenoh] must be a table"),
])
def test_unknown_sections_and_keys_are_refused_naming_the_closest(tmp_path: Path, text: str, expect: str):
    path = tmp_path / "deckland.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        cli.check_config_file(load_config(str(path)), str(path))
    assert expect in str(err.value)


def test_every_problem_is_listed_and_far_names_list_the_valid_ones():
    with pytest.raises(ConfigError) as err:
        check_config({"zzz": {}, "zenoh": {"qqqq": 1}}, {"controller": {"kp_alt"}})
    msg = str(err.value)
    assert "unknown section '[zzz]' (valid: [controller], [zenoh])" in msg
    from deckland.shared.zenoh_config import FILE_KEYS

    assert f"'qqqq' (valid: {', '.join(sorted(FILE_KEYS))})" in msg


def test_valid_configs_pass(tmp_path: Path):
    keys = cli.config_keys()
    assert set(keys) == set(cli.SERVICES)
    check_config({"vehicle": "h", "zenoh": {"mode": "peer", "connect": []},
                  "controller": {"kp_alt": 0.5, "rover": "h", "h2": {"kp_alt": 0.7}},
                  "rtk-relay": {"platform": {"source": "tcpcli://127.0.0.1:1", "origin": "-35.3,149.1,584"}},
                  "groundstation": {"port": 8080, "ground_image": {"file": "x.png"}},
                  "sim": {"seed": 3, "wind_mps": 2.0}, "router": {}}, keys)


@pytest.mark.parametrize("path", sorted((REPO / "deploy" / "config").glob("*.toml")), ids=lambda p: p.name)
def test_deploy_configs_load(path: Path):
    cli.check_config_file(load_config(str(path)), str(path))


def test_config_keys_come_from_the_adapters():
    """A config table takes a service's parameters and its adapter's CONFIG_OPTIONS, both read from the adapter."""
    from deckland.services.gateway.params import GatewayParams
    from deckland.services.gateway.service import LINK_OPTIONS
    from deckland.shared.params import Params

    k = cli.config_keys()
    assert set(LINK_OPTIONS) | set(GatewayParams.__struct_fields__) == k["mavlink-gateway"]
    assert "forward" in k["mavlink-gateway"] and "kp_alt" in k["controller"] and "origin" in k["rtk-relay"]
    for name in cli.SERVICES:
        params = getattr(cli._load_service(name), "PARAMS", None)
        assert params is None or issubclass(params, Params), name


def test_run_with_a_misspelt_section_exits_2_before_starting(tmp_path: Path):
    path = tmp_path / "deckland.toml"
    path.write_text("[controler]\nkp_alt = 0.4\n")
    r = deckland("run", "controller", "--config", str(path), "--connect", f"tcp/127.0.0.1:{free_port()}")
    assert r.returncode == 2, r.stderr
    assert "did you mean '[controller]'?" in r.stderr and "Traceback" not in r.stderr


def test_config_docstring_names_real_things():
    from deckland.services.controller.params import ControllerParams
    from deckland.shared import config

    doc = config.__doc__ or ""
    assert "kp_z" not in doc and "kp_alt" in doc and "kp_alt" in ControllerParams.__struct_fields__
    assert "deckland params" in doc and "params" in cli.COMMANDS


# ------------------------------------------------------------------------------------------------ coordinates
@pytest.mark.parametrize("origin,lat,lon", [("-35.36,149.16,584", -35.36, 149.16),     # Canberra (south, east)
                                            ("-34.6,-58.38,25", -34.6, -58.38),        # Buenos Aires (south, west)
                                            ("-.5,-1e-3,-12.5", -0.5, -0.001),
                                            ("53.28,-8.98,60", 53.28, -8.98)])         # Galway (north, west)
def test_negative_origin_parses_and_converts(origin: str, lat: float, lon: float):
    from deckland.services.rtk_relay.service import _origin_from_config

    p = cli.service_parser("rtk-relay")
    for argv in (["--origin", origin], [f"--origin={origin}"]):
        args = p.parse_args(cli.join_negative_values(["--rover", "r", *argv, "--format", "llh"]))
        assert args.origin == origin and args.rover == "r" and args.format == "llh"
        frame = _origin_from_config(args.origin)
        assert (frame.lat_deg, frame.lon_deg) == pytest.approx((lat, lon))


def test_join_negative_values_only_touches_position_values():
    j = cli.join_negative_values
    assert j(["--origin", "-1,2,3", "--wind", "-5"]) == ["--origin=-1,2,3", "--wind", "-5"]
    assert j(["--origin", "--format", "llh"]) == ["--origin", "--format", "llh"]  # no value: argparse says so
    assert j(["--origin", "-x"]) == ["--origin", "-x"]
    assert j(["--", "--origin", "-1,2,3"]) == ["--", "--origin", "-1,2,3"]


def test_relay_process_takes_a_southern_western_origin(procs, zenoh_router, tmp_path: Path):
    p = procs.deckland("run", "rtk-relay", "--connect", zenoh_router, "--rover", "r", "--format", "llh",
                       "--source", f"tcpcli://127.0.0.1:{free_port()}", "--origin", "-34.6,-58.38,25", text=True)
    lines: list[str] = []

    def origin_logged() -> bool:
        line = p.stdout.readline()
        lines.append(line)
        return "origin -34.600000000,-58.380000000,25.0000" in line or p.poll() is not None

    wait_for(origin_logged, 20, what="the relay's start line")
    assert p.poll() is None, "".join(lines)


def test_sil_passes_the_origin_as_one_argument():
    from deckland.sil import Launcher, build_parser

    plan = Launcher(build_parser().parse_args(["--free-ports", "--headless"])).plan()
    relays = [c for c in plan if c.name.startswith("rtk-relay")]
    assert len(relays) == 2
    for c in relays:
        assert "--origin" not in c.args
        (arg,) = [a for a in c.args if a.startswith("--origin=")]
        assert len(arg.split("=", 1)[1].split(",")) == 3


def _sim_args(*flags: str) -> list[str]:
    from deckland.sil import Launcher, build_parser

    (sim,) = [c for c in Launcher(build_parser().parse_args(["--free-ports", "--headless", *flags])).plan()
              if c.name == "sim"]
    return sim.args


def _flag(args: list[str], flag: str) -> str:
    return args[args.index(flag) + 1]


def test_sil_wind_off_bow_steers_the_ship_as_the_envelope_does():
    """--wind-off-bow 135: the wind from 135 deg off the bow of a ship on a straight course, the compass direction
    resolved for the heading the sim is given; without it the defaults are as before (wind from 0, turning)."""
    steered = _sim_args("--wind-off-bow", "135", "--wind", "8")
    assert _flag(steered, "--route") == "straight" and float(_flag(steered, "--wind-dir")) == 135.0
    assert "ship_heading_deg=0.0" in steered
    plain = _sim_args("--wind", "8")
    assert _flag(plain, "--route") == "turning" and float(_flag(plain, "--wind-dir")) == 0.0
    assert not any(a.startswith("ship_heading_deg=") for a in plain)


@pytest.mark.parametrize("flags, says", [
    (["--wind-off-bow", "90", "--wind-dir", "10"], "--wind-off-bow and --wind-dir both set"),
    (["--wind-off-bow", "90", "--route", "turning"], "needs the ship on a steady course"),
    (["--wind-off-bow", "400"], "--wind-off-bow 400: give the relative wind in [0, 360)"),
])
def test_sil_contradicting_wind_options_stop_before_anything_starts(flags, says, caplog):
    from deckland.sil import main

    assert main(["--headless", "--free-ports", *flags]) == 2
    assert says in caplog.text and "nothing started" in caplog.text


# ------------------------------------------------------------------------------------------------ router
@pytest.mark.process
def test_router_on_a_busy_port_says_so_and_exits_2():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = deckland("run", "router", "--listen", f"tcp/127.0.0.1:{port}")
    assert r.returncode == 2, r.stderr
    assert f"cannot listen on tcp/127.0.0.1:{port}: the address is already in use" in r.stderr
    assert "Traceback" not in r.stderr and ".rs:" not in r.stderr


# ------------------------------------------------------------------------------------------------ params
@pytest.mark.process
def test_params_list_get_set_over_zenoh(procs, zenoh_router):
    z = ["--connect", zenoh_router, "--timeout", "2"]
    procs.deckland("run", "controller", "--connect", zenoh_router, "--vehicle", "hexa7")
    listed = wait_for(lambda: (r := deckland("params", *z, "list")).returncode == 0 and "hexa7/controller" in r.stdout
                      and r, 30, period_s=0.5, what="the controller in `deckland params list`")
    assert "revision 0" in listed.stdout

    r = deckland("params", "get", "controller", *z)  # options after the subcommand too
    assert r.returncode == 0, r.stderr
    assert "hexa7/controller (revision 0)" in r.stdout
    assert any(ln.split()[:3] == ["kp_alt", "=", "0.6"] and "1/s [0.0, 10.0]" in ln for ln in r.stdout.splitlines())

    r = deckland("params", *z, "set", "hexa7/controller", "kp_alt=1.5", "antiwindup=false")
    assert r.returncode == 0, r.stderr
    assert "accepted" in r.stdout and "kp_alt = 1.5" in r.stdout and "antiwindup = false" in r.stdout
    r = deckland("params", *z, "get", "controller")
    assert "revision 1" in r.stdout and "= 1.5" in r.stdout

    r = deckland("params", *z, "set", "controller", "kp_alt=99", "max_ascent_mps=2")
    assert r.returncode == 1 and "refused, nothing changed" in r.stderr and "kp_alt: 99" in r.stderr
    assert "revision 1" in deckland("params", *z, "get", "controller").stdout

    r = deckland("params", *z, "get", "fms")
    assert r.returncode == 1 and "no live service 'fms'" in r.stderr and "hexa7/controller" in r.stderr
    r = deckland("params", *z, "set", "controller", "kp_alt")
    assert r.returncode == 2 and "NAME=VALUE" in r.stderr


def test_params_with_nothing_alive_says_so():
    r = deckland("params", "--connect", f"tcp/127.0.0.1:{free_port()}", "--timeout", "0.5")
    assert r.returncode == 1 and "no live service answered" in r.stderr


# ------------------------------------------------------------------------------------------------ version, completion
def test_version():
    from importlib.metadata import version

    for flag in ("--version", "-V"):
        r = deckland(flag)
        assert r.returncode == 0 and r.stdout.strip() == f"deckland {version('deckland')}"
    assert "--version" in deckland("--help").stdout


@pytest.mark.parametrize("shell", ["bash", "zsh"])
def test_completion_scripts(shell: str, tmp_path: Path):
    t = time.monotonic()
    r = deckland("completion", shell)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    for word in ("run", "rtk-relay", "--origin", "params", "completion", "envelope"):
        assert word in out, word
    script = tmp_path / f"deckland.{shell}"
    script.write_text(out)
    if shell == "bash":
        check = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True)
        assert check.returncode == 0, check.stderr
        words = subprocess.run(["bash", "-c", f"source {script}; COMP_WORDS=(deckland ru); COMP_CWORD=1; "
                                "_shtab_deckland; printf '%s\\n' \"${COMPREPLY[@]}\""],
                               capture_output=True, text=True)
        assert words.stdout.split() == ["run"], words
    else:
        assert out.startswith("#compdef deckland")
    assert time.monotonic() - t < 30


def test_completion_usage():
    assert deckland("completion").returncode == 2
    assert deckland("completion", "fish").returncode == 2


# ------------------------------------------------------------------------------------------------ cross-service facts
@pytest.mark.parametrize("text,expect", [
    ("[fsm]\nvehicle_response_model = true\npush_heave_lead_s = 0.5\n",
     "[fsm] push_heave_lead_s (0.5 s) must equal [controller] heave_lead_s (0.3 s)"),
    ("[fsm]\nvehicle_response_model = true\n[controller.hexa2]\nheave_lead_s = 0.2\n",
     "push_heave_lead_s (0.3 s) must equal [controller] heave_lead_s (0.2 s): the push model flies the "
     "controller's lead (vehicle 'hexa2')"),
    ("[controller]\ntouchdown_flare_height_m = 0.6\n",
     "[fsm] push_flare_height_m (1 m) must equal [controller] touchdown_flare_height_m (0.6 m): the fsm times the "
     "push with the controller's flare"),
    ("[fsm.hexa2]\npush_flare_rate_mps = 0.3\n",
     "[fsm] push_flare_rate_mps (0.3 m/s) must equal [controller] touchdown_flare_rate_mps (0.2 m/s)"),
    ("[fsm]\npermission_policy = \"thesis\"\npush_flare_height_m = 0.0\nvehicle_height_offset_m = 0.3\n",
     "[fsm] vehicle_height_offset_m (0.3 m) must equal [controller] vehicle_height_offset_m (0.15 m): the "
     "controller flies the fsm's heights above the deck"),
])
def test_a_config_that_sets_the_heave_leads_apart_is_refused(tmp_path: Path, text: str, expect: str):
    """The fsm's push model and the controller's feed-forward use one heave lead: a config file that sets them
    apart (with the model that uses the fsm's copy on) is refused at every service's start, as a profile is."""
    path = tmp_path / "deckland.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        cli.check_config_file(load_config(str(path)), str(path))
    assert expect in str(err.value)


@pytest.mark.parametrize("text", [
    "[fsm]\npush_heave_lead_s = 0.5\n",  # the model that reads it is off: nothing to agree on
    "[fsm]\nvehicle_response_model = true\npush_heave_lead_s = 0.5\n[controller]\nheave_lead_s = 0.5\n",
    "[fsm.hexa2]\nvehicle_response_model = true\npush_heave_lead_s = 0.5\n[controller.hexa2]\nheave_lead_s = 0.5\n",
    "[fsm]\npush_flare_height_m = 0.0\n[controller]\ntouchdown_flare_height_m = 0.0\n",  # no flare, both
    "[fsm]\npermission_policy = \"thesis\"\npush_flare_height_m = 0.0\n",  # the thesis policy times no push
    "[fsm]\nvehicle_height_offset_m = 0.0\n[controller]\nvehicle_height_offset_m = 0.0\n",  # heights at the antenna
])
def test_configs_whose_heave_leads_agree_pass(tmp_path: Path, text: str):
    path = tmp_path / "deckland.toml"
    path.write_text(text)
    cli.check_config_file(load_config(str(path)), str(path))


def test_a_service_started_with_leads_apart_exits_2_before_it_starts(tmp_path: Path):
    path = tmp_path / "deckland.toml"
    path.write_text("[fsm]\nvehicle_response_model = true\npush_heave_lead_s = 0.5\n")
    r = deckland("run", "controller", "--config", str(path), timeout=120.0)
    assert r.returncode == 2, r.stderr
    assert "must equal [controller] heave_lead_s" in r.stderr
