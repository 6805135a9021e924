"""The command line's changes to a scenario file, one set of flags for every command that loads one:
`--duration`, `--set KEY=VALUE`, `--filter`, `--phasing` (and `--adapter`, `--mavlink-command` where UAVs fly),
read into a configs.scenario.Overrides."""
from __future__ import annotations

import argparse

from agents.estimation.cv import MODELS as FILTER_MODELS
from agents.guidance.phasing import PHASINGS
from configs.scenario import Overrides


def positive_float(v: str) -> float:
    x = float(v)
    if not x > 0:  # (also refuses nan)
        raise argparse.ArgumentTypeError(f"must be a positive number, got {v}")
    return x


def add_scenario_args(p: argparse.ArgumentParser, flight: bool = False, duration: bool = True) -> None:
    """The command line's changes to the scenario file (configs.scenario.Overrides); `flight`: also how the UAVs
    are flown (--adapter, --mavlink-command)."""
    if duration:
        p.add_argument("--duration", type=positive_float, metavar="S", help="[s] the run's length, overriding [run] duration")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="change one value of the file, validated like the file: guidance.radius=250, uav[1].speed=14, "
                        "guidance.law=lvf (repeatable; recorded with the run)")
    p.add_argument("--filter", choices=FILTER_MODELS, help="every agent's target filter: raw (the paper), cv, ct (coordinated "
                                                           "turn) or imm (both), overriding [target_filter] model")
    p.add_argument("--phasing", choices=PHASINGS, help="the formation's phasing, overriding [formation] phasing: paper "
                                                       "(2 pi / n always) or occlusion_aware (bent to keep a line of sight)")
    if flight:
        p.add_argument("--adapter", choices=("zenoh", "mavlink"),
                       help="fly every UAV through this adapter, overriding the config ('mavlink' enables the world's vehicles)")
        p.add_argument("--mavlink-command", choices=("guided", "setpoint"),
                       help="MAVLink command form: ArduPlane GUIDED_CHANGE_SPEED/HEADING or SET_POSITION_TARGET_LOCAL_NED")


def overrides_of(args: argparse.Namespace) -> Overrides:
    """What this command line changes in the scenario file (add_scenario_args; a montecarlo's --guidance is a list
    of laws to compare, not one)."""
    law = None if getattr(args, "command", None) == "montecarlo" else getattr(args, "guidance", None)
    return Overrides(sets=tuple(getattr(args, "sets", None) or ()), duration=getattr(args, "duration", None), law=law,
                     target_filter=getattr(args, "filter", None), phasing=getattr(args, "phasing", None),
                     adapter=getattr(args, "adapter", None), mavlink_command=getattr(args, "mavlink_command", None))
