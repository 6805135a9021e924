"""The command line's changes to a scenario file, one set of flags for every command that loads one:
`--duration`, `--set KEY=VALUE`, `--filter`, `--phasing` (and `--adapter`, `--mavlink-command` where UAVs fly),
read into a configs.scenario.Overrides."""
from __future__ import annotations

import argparse
from typing import Any, Callable

from agents.estimation.cv import MODELS as FILTER_MODELS
from agents.guidance.phasing import PHASINGS
from configs.scenario import Overrides


def positive_float(v: str) -> float:
    x = float(v)
    if not x > 0:  # (also refuses nan)
        raise argparse.ArgumentTypeError(f"must be a positive number, got {v}")
    return x


def choice_list(flag: str, choices: tuple[str, ...], noun: str = "") -> Callable[[str], tuple[str, ...]]:
    """An argparse type: one of `choices`, or several comma-separated (variants to compare), each checked; `noun`
    names what a bad one is in the message ("unknown law 'warp'")."""
    def parse(v: str) -> tuple[str, ...]:
        items = tuple(x.strip() for x in v.split(","))
        for x in items:
            if x not in choices:
                what = f"{noun} " if noun else ""
                raise argparse.ArgumentTypeError(f"unknown {what}{x!r}; one of {', '.join(choices)} (comma-separated to compare)")
        if len(set(items)) != len(items):
            raise argparse.ArgumentTypeError(f"{v!r} names a value twice")
        return items
    parse.__name__ = flag  # argparse names the type in its messages
    return parse


def add_scenario_args(p: argparse.ArgumentParser, flight: bool = False, duration: bool = True, compare: bool = False) -> None:
    """The command line's changes to the scenario file (configs.scenario.Overrides); `flight`: also how the UAVs
    are flown (--adapter, --mavlink-command); `compare`: --filter and --phasing may name several values, compared
    on the same runs (a tuple each; `overrides_of` then leaves them out)."""
    if duration:
        p.add_argument("--duration", type=positive_float, metavar="S", help="[s] the run's length, overriding [run] duration")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="change one value of the file, validated like the file: guidance.radius=250, uav[1].speed=14, "
                        "guidance.law=lvf (repeatable; recorded with the run)")
    several = " (or several, comma-separated, compared on the same runs)" if compare else ""
    typed: dict[str, Any] = {"type": choice_list("filter", FILTER_MODELS)} if compare else {"choices": FILTER_MODELS}
    p.add_argument("--filter", **typed, help="every agent's target filter: raw (the paper), cv, ct (coordinated "
                                             f"turn) or imm (both), overriding [target_filter] model{several}")
    typed = {"type": choice_list("phasing", PHASINGS)} if compare else {"choices": PHASINGS}
    p.add_argument("--phasing", **typed, help="the formation's phasing, overriding [formation] phasing: paper "
                                              f"(2 pi / n always) or occlusion_aware (bent to keep a line of sight){several}")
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
                     target_filter=_one(getattr(args, "filter", None)), phasing=_one(getattr(args, "phasing", None)),
                     adapter=getattr(args, "adapter", None), mavlink_command=getattr(args, "mavlink_command", None))


def _one(v: str | tuple[str, ...] | None) -> str | None:
    """A flag's value for Overrides: a tuple (add_scenario_args' compare) is variants, which the command runs itself."""
    return v if isinstance(v, str) else None
