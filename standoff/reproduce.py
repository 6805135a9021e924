"""`standoff reproduce`: the paper's scenarios with every law, side by side with the paper.

Writes docs/REPRODUCTION.md and PNG figures in docs/figures/. Runs are spread over the
machine's cores (separate processes, one scenario x law each).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from agents.guidance import orbits
from standoff import envelope, figures
from standoff.bound import DEFAULT_SPEEDS
from configs.scenario import load_scenario
from standoff.metrics import summarize
from standoff.montecarlo import histograms, montecarlo, statistics, stats_table
from standoff.report import scenario_figures
from standoff.runner import run_scenario
from standoff.tables import Progress, fmt
from standoff.trace import Trace

SCENARIOS = ("s1_stationary", "s2_manoeuvring", "s2_fast", "s3_occlusion", "s4_noisy")
LAWS = ("vvf", "lvf", "paper_literal")


BEYOND: tuple[tuple[str, ...], ...] = (  # (scenario, law[, target filter: labelled law+filter])
    ("s4_noisy", "vvf", "cv"), ("s5_dual_occlusion", "vvf", "cv"), ("s5_dual_occlusion", "vvf", "raw"),
    ("s5_dual_occlusion", "vvf", "imm"),
    ("s6_three_uavs", "vvf"), ("s7_four_uavs_ring", "vvf"))
MC_RUNS = 200  # Monte Carlo runs per law in the report


def _run(job: tuple[str, str, str] | tuple[str, str, str, str]) -> tuple[str, str, dict[str, Any], Trace]:
    folder, name, law = job[:3]
    sc = load_scenario(Path(folder) / f"{name}.toml").with_law(law)
    if len(job) == 4:
        sc = sc.with_filter(job[3])  # type: ignore[misc]
        law = f"{law}+{job[3]}"
    tr = run_scenario(sc)
    return name, law, summarize(sc, tr), tr


WIND_RUNS = (("vvf", True), ("lvf", True), ("vvf", False), ("lvf", False))  # S8: law, wind compensation
WIND_SCENARIOS = ("s8_wind", "s8_wind_jsbsim")  # the unicycle and the JSBSim airframe in the same air
JSBSIM_RUNS = (("s1_jsbsim", "vvf"), ("s1_jsbsim", "lvf"), ("s3_jsbsim", "vvf"), ("s3_jsbsim", "lvf"))


def _run_wind(job: tuple[str, str, str, bool]) -> tuple[str, str, dict[str, Any], Trace]:
    """An S8 file with one law, wind compensation on or off (labelled law, or law-nocomp)."""
    folder, name, law, on = job
    sc = load_scenario(Path(folder) / f"{name}.toml").with_law(law).with_wind_compensation(on)
    tr = run_scenario(sc)
    return name, law if on else f"{law}-nocomp", summarize(sc, tr), tr


def _window_max(tr: Trace, radius: float, a: float, b: float) -> float:
    m = (tr.t >= a) & (tr.t <= b)
    return float(np.max(np.abs(tr.range_and_los()[0][:, m] - radius)))


def beyond(w: Any, sc: dict[str, Any], S: Any, T: Any, R: float, mc: dict[str, list[dict[str, Any]]], figdir: Path) -> None:
    """The sections past the paper: the target filter, dual occlusion, n UAVs, Monte Carlo."""
    f = figures
    w("# Beyond the paper\n")
    w("## S4 with the target filter\n")
    s4r, s4c = S("s4_noisy", "vvf"), S("s4_noisy", "vvf+cv")
    p4 = sc["s4_noisy"].paper
    w("Same run, same noise, same dropouts; `vvf` steers on raw measurements (the paper), `vvf+cv` on each agent's "
      "constant-velocity filter fused with the peer's shared estimate by covariance intersection "
      "(`standoff sim configs/s4_noisy.toml --filter cv`). Goal: <= 24 m over 250-350 s and <= 8 m over 800-1000 s.\n")
    w("| | UAV | raw (paper's method) | filter | paper (HIL) | goal |")
    w("|---|---|---|---|---|---|")
    for win, paper, goal in (("250-350", f"~{p4['max_error_250_350_m']}", "<= 24"),
                             ("800-1000", f"{p4['error_800_1000_m'][0]}-{p4['error_800_1000_m'][1]}", "<= 8")):
        for u in s4r["uav"]:
            w(f"| max \\|r-R\\| over {win} s [m] | {u} | {s4r['uav'][u]['window_error_m'][win]:.1f} | "
              f"{s4c['uav'][u]['window_error_m'][win]:.1f} | {paper} | {goal} |")
    for u in s4r["uav"]:
        w(f"| mean \\|estimate - truth\\| [m] | {u} | {s4r['uav'][u]['estimate_error_mean_m']:.2f} | "
          f"{s4c['uav'][u]['estimate_error_mean_m']:.2f} | | |")
    w(f"| role changes at [s] | | {', '.join(f'{x:g}' for x in s4r['role_change_times_s'])} | "
      f"{', '.join(f'{x:g}' for x in s4c['role_change_times_s'])} | {', '.join(str(x) for x in p4['role_swaps_at_s'])} | |")
    w("")
    f.distance_errors([("raw", T("s4_noisy", "vvf")), ("filter", T("s4_noisy", "vvf+cv"))], R,
                      figdir / "s4_filter_distance_error.png", "S4: r - R, raw measurements vs filter", ylim=30)
    w("![S4 filter vs raw](figures/s4_filter_distance_error.png)\n")

    w("## S5 — the target hidden from both UAVs at once\n")
    w("The paper's method needs one UAV to see the target. In S5 the target drives under three canopies (from inside "
      "a disc every line of sight is blocked), with S4's noise. Each row is one stretch where no UAV sees it; the "
      "range error is the worst of both UAVs from its start to 30 s after it ends.\n")
    w("| all occluded [s] | max \\|r-R\\| raw [m] | max \\|r-R\\| filter [m] | max estimate error raw [m] | filter [m] | "
      "estimate error at re-acquisition raw [m] | filter [m] |")
    w("|---|---|---|---|---|---|---|")
    raw5, cv5 = S("s5_dual_occlusion", "vvf+raw")["blind_tracking"], S("s5_dual_occlusion", "vvf+cv")["blind_tracking"]
    for b in cv5:
        r = min(raw5, key=lambda x: abs(x["span_s"][0] - b["span_s"][0]))
        w(f"| {b['span_s'][0]:.1f}-{b['span_s'][1]:.1f} | {r['max_range_error_m']:.1f} | {b['max_range_error_m']:.1f} | "
          f"{r['max_estimate_error_m']:.1f} | {b['max_estimate_error_m']:.1f} | {r['estimate_error_at_reacquisition_m']:.1f} | "
          f"{b['estimate_error_at_reacquisition_m']:.1f} |")
    w("")
    w("On straight stretches the filter's velocity (from the track, not the sensor's noisy speed and heading) carries "
      "the orbit through the blind stretch and the UAVs stay on the circle. Under canopy C the target turns right "
      "at 1.5 deg/s while hidden: a constant-velocity model cannot predict that, and neither can the raw state.")
    imm5 = S("s5_dual_occlusion", "vvf+imm")["blind_tracking"]
    c_cv, c_imm = max(cv5, key=lambda b: b["span_s"][0]), max(imm5, key=lambda b: b["span_s"][0])
    w(f"The IMM filter (`--filter imm`: constant-velocity and coordinated-turn modes, docs/DESIGN.md) sees the turn "
      f"start in the 5 s before the canopy and carries it: under canopy C ({c_imm['span_s'][0]:.1f}-{c_imm['span_s'][1]:.1f} s) "
      f"max estimate error {c_imm['max_estimate_error_m']:.1f} m and max |r - R| {c_imm['max_range_error_m']:.1f} m, "
      f"against {c_cv['max_estimate_error_m']:.1f} m and {c_cv['max_range_error_m']:.1f} m with the constant-velocity filter.\n")
    f.estimates([("filter", T("s5_dual_occlusion", "vvf+cv")), ("imm", T("s5_dual_occlusion", "vvf+imm")),
                 ("raw", T("s5_dual_occlusion", "vvf+raw"))],
                figdir / "s5_estimate_error.png", "S5: UAV 1's target estimate error; grey: no UAV sees the target")
    f.distance_errors([("raw", T("s5_dual_occlusion", "vvf+raw")), ("filter", T("s5_dual_occlusion", "vvf+cv"))], R,
                      figdir / "s5_distance_error.png", "S5: r - R through three dual occlusions", ylim=60)
    f.trajectories(sc["s5_dual_occlusion"], T("s5_dual_occlusion", "vvf+cv"), figdir / "s5_trajectory.png", "S5 trajectories (filter)")
    w("![S5 estimate error](figures/s5_estimate_error.png)\n")
    w("![S5 distance error](figures/s5_distance_error.png)\n")
    w("![S5 trajectories](figures/s5_trajectory.png)\n")

    w("## n UAVs: S6 (three, complete graph) and S7 (four, ring graph)\n")
    w("Spacing 2 pi / n; the Master is chosen by the priority rule (longest continuous observation, then lowest id; "
      "exactly D(Phi) for two UAVs). Spacing converged: the time after which the worst pair stays within 10 deg.\n")
    w("| | UAVs | spacing converged [s] | mean \\|spacing error\\| after [deg] | role changes | tau_decision [s] | bound [s] | "
      "continuity | max \\|r-R\\| after convergence [m] |")
    w("|---|---|---|---|---|---|---|---|---|")
    for name in ("s3_occlusion", "s6_three_uavs", "s7_four_uavs_ring"):
        s = S(name, "vvf")
        taus = [x for x in s["tau_decision_s"] if x is not None]
        w(f"| {name} | {len(s['uav'])} | {fmt(s['spacing_converged_s'], 1)} | {fmt(s['mean_spacing_error_after_deg'], 2)} | "
          f"{s['role_changes']} | {fmt(min(taus), 2) if taus else '—'}-{fmt(max(taus), 2) if taus else '—'} | {s['tau_bound_s']:.2f} | "
          f"{min(m['continuity'] for m in s['uav'].values()) * 100:.1f} % | "
          f"{max(m['max_error_after_convergence_m'] for m in s['uav'].values()):.2f} |")
    w("")
    f.phase_errors([("S3", T("s3_occlusion", "vvf")), ("S6", T("s6_three_uavs", "vvf")), ("S7 ring", T("s7_four_uavs_ring", "vvf"))],
                     figdir / "n_uav_spacing.png", "Phase-spacing error, 2, 3 and 4 UAVs")
    f.trajectories(sc["s7_four_uavs_ring"], T("s7_four_uavs_ring", "vvf"), figdir / "s7_trajectory.png", "S7: four UAVs, ring graph")
    f.roles(T("s6_three_uavs", "vvf"), figdir / "s6_roles.png", "S6: Master held by each of three UAVs")
    w("![spacing](figures/n_uav_spacing.png)\n")
    w("![S6 roles](figures/s6_roles.png)\n")
    w("![S7 trajectories](figures/s7_trajectory.png)\n")

    w(f"## Monte Carlo: S3, {MC_RUNS} randomised runs, VVF vs Frew on identical seeds\n")
    w("`standoff montecarlo configs/s3_occlusion.toml --runs 200 --guidance vvf,lvf`: UAV starts drawn in a 100 m disc "
      "around the configured ones, headings uniform; the runs are vectorised in numpy (standoff/batch.py).\n")
    w("```")
    w(stats_table({law: statistics(pr) for law, pr in mc.items()}))
    w("```\n")
    w("Convergence (SPEC's definition) is the last time a UAV leaves a ±2 m band around its *final* range: Frew's field "
      "settles ~14 m outside R and stays there, while the VVF holds R to ~2 m, so a late manoeuvre excursion just past "
      "2 m (S3's acceleration at 650 s) re-opens its band and pushes its 'convergence' late in some runs. The approach "
      "row (SPEC sect. 5: the first time after which every UAV stays within 5 m of R; Frew's 14 m offset keeps every "
      "run out of it) and the error rows show the two laws as they fly.\n")
    histograms(mc, figdir / "montecarlo_s3.png", f"S3: {MC_RUNS} runs per law")
    w("![Monte Carlo S3](figures/montecarlo_s3.png)\n")


def wind_section(w: Any, sc: dict[str, Any], S: Any, T: Any, R: float, mc: dict[str, list[dict[str, Any]]], figdir: Path) -> None:
    """S8: S3 in a steady wind with light turbulence, both laws, wind compensation on and off; Monte Carlo."""
    s8 = sc["s8_wind"]
    wp = s8.wind
    w("## S8 — wind: S3 in a 6 m/s wind with light turbulence\n")
    w(f"`configs/s8_wind.toml`: S3's target, obstacles and starts, {wp.speed:g} m/s from {wp.from_deg:g} deg with "
      f"{wp.turbulence} MIL-F-8785C turbulence (Dryden gusts at {wp.altitude:g} m, simworld/wind.py), airframe "
      f"{s8.uavs[0].limits.v_min:g}-{s8.uavs[0].limits.v_max:g} m/s airspeed at "
      f"{np.degrees(s8.uavs[0].limits.omega_max):g} deg/s (5 deg/s cannot hold R = 200 m in this wind: the file says why). "
      "With compensation each agent estimates the wind (GPS ground velocity minus pitot airspeed along the compass "
      f"heading, low-pass tau {s8.uavs[0].guidance.wind_tau:g} s) and flies the field's ground velocity as an airspeed "
      "(the wind triangle) and a heading rate (the course rate asked, scaled by v_g / (v_a cos crab)); the course "
      "loop itself closes on the measured GPS course. Without compensation the same law commands its ground speed "
      "and course rate as if they were airspeed and heading rate. Same seeds and gusts in every column. Goal "
      "(issue 14): continuity >= 99.9 %, VVF max |r - R| after convergence <= 8 m, VVF's mean below Frew's. "
      "(SPEC's convergence time is when |r - r_final| last leaves 2 m; gusts push it late, so the row after 100 s, "
      "the end of the approach, is the stricter figure.)\n")
    cols = wind_table(w, S, T, R, "s8_wind", s8.duration)
    figures.distance_errors([(c, T("s8_wind", k)) for k, c in cols], R, figdir / "s8_wind_distance_error.png",
                            "S8 (6 m/s wind, light turbulence): r - R, compensation on and off", ylim=40)
    w("![S8 distance error](figures/s8_wind_distance_error.png)\n")
    w("The same four runs on the 6-DOF airframe (`configs/s8_wind_jsbsim.toml`: JSBSim's atmosphere gets the same "
      "steady wind and the same gusts; see the JSBSim section):\n")
    wind_table(w, S, T, R, "s8_wind_jsbsim", s8.duration)
    w(f"### Monte Carlo: S8, {MC_RUNS} randomised runs per law\n")
    w("`standoff montecarlo configs/s8_wind.toml --runs 200 --guidance vvf,lvf` (compensation on; every run its own gusts):\n")
    w("```")
    w(stats_table({law: statistics(pr) for law, pr in mc.items()}))
    w("```\n")
    histograms(mc, figdir / "montecarlo_s8.png", f"S8 (wind): {MC_RUNS} runs per law")
    w("![Monte Carlo S8](figures/montecarlo_s8.png)\n")


def jsbsim_section(w: Any, sc: dict[str, Any], S: Any, T: Any, R: float, figdir: Path) -> None:
    """S1 and S3 on the 6-DOF airframe beside the unicycle: the same guidance, a real airframe's inner loops."""
    w("## The 6-DOF airframe: S1 and S3 on JSBSim\n")
    w("`configs/s1_jsbsim.toml` and `configs/s3_jsbsim.toml` are S1 and S3 with `[vehicle] model = \"jsbsim\"`: every "
      "UAV is a JSBSim aircraft (simworld/jsbsim/aircraft/standoff_uav: the Aerosonde's geometry and coefficients "
      "from Beard & McLain, App. E, at 2 kg so it flies 7-23 m/s), stepped at 120 Hz under the 20 Hz guidance, "
      "flown by inner loops built from JSBSim's own flight-control components (airspeed by throttle, the commanded "
      "heading rate as a coordinated-turn bank limited to the airframe's turn rate, altitude hold). The agents are "
      "unchanged: they see the pose and command airspeed and heading rate, as on the unicycle. Goals (issue 14): S1 in "
      "the +-2 m band within 35 s with steady error <= 0.5 m; S3 continuity 100 %, max |r - R| after convergence "
      "<= 5 m, role changes within 2 of the unicycle run.\n")
    w("| scenario | law | airframe | convergence time [s] | steady error [m] | max \\|r-R\\| after convergence [m] | "
      "continuity | role changes |")
    w("|---|---|---|---|---|---|---|---|")
    for n_j, n_u in (("s1_jsbsim", "s1_stationary"), ("s3_jsbsim", "s3_occlusion")):
        for law in ("vvf", "lvf"):
            for name, airframe in ((n_u, "unicycle"), (n_j, "JSBSim")):
                m = S(name, law)
                us = sorted(m["uav"])
                per = lambda key, d: " / ".join(fmt(m["uav"][u][key], d) for u in us)  # noqa: E731
                cont = " / ".join(f"{m['uav'][u]['continuity'] * 100:.2f} %" for u in us)
                w(f"| {n_u} | {law} | {airframe} | {per('convergence_time_s', 1)} | {per('steady_state_error_m', 3)} | "
                  f"{per('max_error_after_convergence_m', 2)} | {cont} | "
                  f"{m.get('role_changes', 0)} |")
    w("")
    figures.distance_errors([("VVF, unicycle", T("s3_occlusion", "vvf")), ("VVF, JSBSim", T("s3_jsbsim", "vvf"))], R,
                            figdir / "s3_jsbsim_distance_error.png", "S3: r - R, unicycle vs JSBSim airframe", ylim=30)
    w("![S3 on JSBSim](figures/s3_jsbsim_distance_error.png)\n")
    w("The JSBSim world's speed in lockstep, beside the unicycle's, is in docs/BENCHMARKS.md (`make bench`).\n")


def wind_table(w: Any, S: Any, T: Any, R: float, name: str, duration: float) -> list[tuple[str, str]]:
    """One S8 file's table: both laws, compensation on and off; the columns (key, label)."""
    cols = [("vvf", "VVF"), ("lvf", "Frew"), ("vvf-nocomp", "VVF, no compensation"), ("lvf-nocomp", "Frew, no compensation")]
    w("| | " + " | ".join(c for _, c in cols) + " |")
    w("|---|" + "---|" * len(cols))
    rows: list[tuple[str, Any]] = [
        ("continuity UAV1 / UAV2", lambda s, t: " / ".join(f"{s['uav'][u]['continuity'] * 100:.2f} %" for u in ("1", "2"))),
        ("role changes", lambda s, t: str(s["role_changes"])),
        ("convergence time UAV1 / UAV2 [s]", lambda s, t: " / ".join(fmt(s["uav"][u]["convergence_time_s"], 1) for u in ("1", "2"))),
        ("max \\|r-R\\| after convergence UAV1 / UAV2 [m]",
         lambda s, t: " / ".join(f"{s['uav'][u]['max_error_after_convergence_m']:.2f}" for u in ("1", "2"))),
        ("mean \\|r-R\\| after convergence UAV1 / UAV2 [m]",
         lambda s, t: " / ".join(fmt(s["uav"][u]["steady_state_error_m"], 2) for u in ("1", "2"))),
        ("max \\|r-R\\| after 100 s [m]", lambda s, t: f"{_window_max(t, R, 100.0, duration):.2f}"),
        ("final phase error [deg]", lambda s, t: f"{s['final_phase_error_deg']:.2f}"),
    ]
    for label, cell in rows:
        w(f"| {label} | " + " | ".join(cell(S(name, k), T(name, k)) for k, _ in cols) + " |")
    w("")
    return cols


def main(args: argparse.Namespace) -> int:
    folder, docs = str(args.configs), Path(args.docs)
    figdir = docs / "figures"
    jobs: list[Any] = ([(folder, n, law) for n in SCENARIOS for law in LAWS] + [(folder, *b) for b in BEYOND]
                       + [(folder, *j) for j in JSBSIM_RUNS])
    wind_jobs = [(folder, n, law, on) for n in WIND_SCENARIOS for law, on in WIND_RUNS]
    env_sc = load_scenario(Path(folder) / "s2_manoeuvring.toml")
    env_jobs = envelope.jobs(env_sc, DEFAULT_SPEEDS, workers=max(1, os.cpu_count() or 1))
    t0 = time.monotonic()
    res: dict[tuple[str, str], tuple[dict[str, Any], Trace]] = {}
    progress = Progress("reproduce")
    total = len(jobs) + len(wind_jobs) + len(env_jobs)
    with ProcessPoolExecutor(max_workers=max(1, os.cpu_count() or 1)) as pool:
        done = 0
        for name, law, summary, tr in pool.map(_run, jobs):
            res[(name, law)] = (summary, tr)
            done += 1
            progress(done, total)
        for name, law, summary, tr in pool.map(_run_wind, wind_jobs):
            res[(name, law)] = (summary, tr)
            done += 1
            progress(done, total)
        env_results = []
        for rows in pool.map(envelope.run_job, env_jobs):
            env_results.extend(rows)
            done += 1
            progress(done, total)
    env_rows = envelope.rows_of(env_results, DEFAULT_SPEEDS)
    mc_sc = load_scenario(Path(folder) / "s3_occlusion.toml")
    mc = {law: montecarlo(mc_sc, MC_RUNS, 0, law) for law in ("vvf", "lvf")}
    wind_sc = load_scenario(Path(folder) / "s8_wind.toml")
    mc_wind = {law: montecarlo(wind_sc, MC_RUNS, 0, law) for law in ("vvf", "lvf")}
    elapsed = time.monotonic() - t0

    sc = {n: load_scenario(Path(folder) / f"{n}.toml")
          for n in SCENARIOS + tuple(b[0] for b in BEYOND) + WIND_SCENARIOS + tuple(j[0] for j in JSBSIM_RUNS)}
    R = sc["s1_stationary"].uavs[0].guidance.radius
    S = lambda n, law: res[(n, law)][0]  # noqa: E731
    T = lambda n, law: res[(n, law)][1]  # noqa: E731

    # ---- figures (the same set `standoff report` draws for a recording)
    f = figures
    f.distance_errors([(law, T("s1_stationary", law)) for law in LAWS], R, figdir / "s1_distance_error.png",
                      "S1 stationary target: r - R", ylim=60)
    f.trajectories(sc["s1_stationary"], T("s1_stationary", "vvf"), figdir / "s1_trajectory_vvf.png", "S1 trajectory (VVF)")
    for n in ("s2_manoeuvring", "s2_fast", "s3_occlusion", "s4_noisy"):
        scenario_figures(sc[n], [(law, T(n, law)) for law in ("vvf", "lvf")], figdir, n, ylim=None if n == "s2_fast" else 30)
    f.trajectories(sc["s3_occlusion"], T("s3_occlusion", "lvf"), figdir / "s3_occlusion_trajectory_lvf.png", "S3 trajectories (Frew LVF)")
    hold = envelope.holdable(env_sc)
    envelope.figure(env_rows, envelope.LAWS, figdir / "speed_envelope.png", hold)

    # ---- the report
    L: list[str] = []
    w = L.append
    w("# Reproduction of Chen et al. 2025 under the paper's own airframe limits\n")
    w(f"Generated by `standoff reproduce` (= `make reproduce`) on {_dt.date.today().isoformat()}, "
      f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; {elapsed:.0f} s wall. "
      "Every figure below comes from that one command; nothing is typed in by hand except the paper's numbers, "
      "which the scenario files carry under `[paper]`.\n")
    w("All runs enforce Table 3 in the simulated vehicle: speed 7..23 m/s, |accel| <= 2 m/s^2, |yaw rate| <= 5 deg/s. "
      "`vvf` is our flyable VVF (SPEC sect. 2; the changes to the printed law are listed in `docs/DESIGN.md`), "
      "`lvf` is Frew's Lyapunov vector field with speed-based phase keeping (k = 1, heading gain 1, no feed-forward), "
      "`paper_literal` is the law exactly as printed. Metric definitions: SPEC sect. 4, implemented once in "
      "`standoff/metrics.py`.\n")

    w("## S1 — stationary target\n")
    p1 = sc["s1_stationary"].paper
    w("| law | convergence time [s] | steady-state error [m] | paper: time [s] | paper: error [m] |")
    w("|---|---|---|---|---|")
    for law, key in (("vvf", "vvf"), ("lvf", "lvf"), ("paper_literal", None)):
        m = S("s1_stationary", law)["uav"]["1"]
        pt = p1.get("convergence_time_s", {}).get(key, "—") if key else "— (printed law: 20.1 claimed)"
        pe = p1.get("steady_state_error_m", {}).get(key, "—") if key else "—"
        conv = fmt(m["convergence_time_s"], 2)
        if law == "paper_literal":
            conv += f" (never settles: max error in the last 60 s {_window_max(T('s1_stationary', law), R, 140, 200):.0f} m)"
        w(f"| {law} | {conv} | {fmt(m['steady_state_error_m'], 3)} | {pt} | {pe} |")
    w("")
    v1 = S("s1_stationary", "vvf")["uav"]["1"]["convergence_time_s"]
    l1 = S("s1_stationary", "lvf")["uav"]["1"]["convergence_time_s"]
    w(f"Physical lower bound (SPEC): ~22.5 s to the +-2 m band with heading, >= 16.2 s ignoring heading. "
      f"The paper's 20.1 s is below it. VVF reaches {v1:.2f} s, i.e. {v1 / 22.5:.2f} x the bound; "
      f"Frew is {l1 / v1:.1f} x slower.\n")
    w("![S1 distance error](figures/s1_distance_error.png)\n")

    w("## S2 — manoeuvring target, two UAVs\n")
    p2 = sc["s2_manoeuvring"].paper
    pv, pl = S("s2_manoeuvring", "vvf"), S("s2_manoeuvring", "lvf")
    w("| | VVF (ours) | Frew (ours) | VVF (paper) | Frew (paper) |")
    w("|---|---|---|---|---|")
    w(f"| phase convergence time [s] (to 5% of the initial {pv['initial_phase_error_deg']:.1f} deg) | "
      f"{fmt(pv['phase_convergence_time_s'], 1)} | {fmt(pl['phase_convergence_time_s'], 1)} | "
      f"{p2['phase_convergence_time_s']['vvf']} | {p2['phase_convergence_time_s']['lvf']} |")
    w(f"| final phase error [deg] | {pv['final_phase_error_deg']:.2f} | {pl['final_phase_error_deg']:.2f} | | |")
    for at in ("150", "350", "550", "650"):
        label = next((m.label for m in sc["s2_manoeuvring"].target.manoeuvres if f"{m.at:g}" == at), "")
        ours_v = " / ".join(f"{pv['uav'][u]['manoeuvre_error_m'][at]:.2f}" for u in ("1", "2"))
        ours_l = " / ".join(f"{pl['uav'][u]['manoeuvre_error_m'][at]:.2f}" for u in ("1", "2"))
        pp = p2["manoeuvre_error_m"][at]
        w(f"| max error UAV1 / UAV2 [m], {at} s {label} (window {sc['s2_manoeuvring'].metrics.window_after:g} s) | {ours_v} | {ours_l} | "
          f"{' / '.join(str(x) for x in pp['vvf'])} | {' / '.join(str(x) for x in pp['lvf'])} |")
    w("")
    w("Frew's LVF with a plain heading loop settles ~14 m outside R (the offset the paper reports for S1), which is why its "
      "manoeuvre errors are large in absolute terms. The paper's Table 4 values are at a single instant; ours are maxima "
      "over the window after each manoeuvre, a stricter measure.\n")
    w("![S2 trajectories](figures/s2_manoeuvring_trajectory_vvf.png)\n")
    w("![S2 distance error](figures/s2_manoeuvring_distance_error.png)\n")
    w("![S2 phase error](figures/s2_manoeuvring_phase_error.png)\n")
    w("![S2 speeds](figures/s2_manoeuvring_speeds_vvf.png)\n")

    w("## Fast targets — the speed envelope and its bound\n")
    g0, v_min = env_sc.uavs[0].guidance, env_sc.uavs[0].limits.v_min
    w(f"A {R:.0f} m circle can be flown exactly around a target moving straight at w only while "
      f"w <= sqrt(v_min R omega_max) - v_min = **{hold:.2f} m/s** (where the UAV flies against the target its ground "
      f"speed must stay >= v_min while its turn rate u^2 / (R (u - w)) stays <= omega_max). From v_min ({v_min:g} m/s) on, a UAV "
      "can instead fly beside the target on the circle, exactly. Between the two neither is possible.\n")
    w("The **bound** (`make bound`, standoff/bound.py, cached in agents/guidance/data/bound.json) is the least steady "
      "error of any periodic motion under the limits that the optimiser (CasADi/IPOPT, direct multiple shooting, several "
      "starts per speed in the circling and non-circling families, plus the exact escort) found; every solution is re-flown on a "
      "20x finer grid and those figures are what it holds. The laws fly `standoff envelope` (S2's limits, gains and "
      "starts, a target moving straight from t = 0, 900 s, error after 400 s, the worse UAV):\n")
    w("| target speed [m/s] | VVF mean / max [m] | Frew mean / max [m] | bound mean / max [m] | VVF spacing rule | "
      "VVF spacing error [deg] |")
    w("|---|---|---|---|---|---|")
    for r in env_rows:
        b = "—" if r["bound_mean_m"] is None else f"{r['bound_mean_m']:.2f} / {r['bound_max_m']:.2f}"
        w(f"| {r['target_speed_mps']:g} | {r['vvf_mean_m']:.2f} / {r['vvf_max_m']:.2f} | {r['lvf_mean_m']:.2f} / "
          f"{r['lvf_max_m']:.2f} | {b} | {r.get('vvf_spacing_rule', '—')} | {r.get('vvf_spacing_rule_err_deg', 0.0):.1f} |")
    w("")
    lib = orbits.library_for(g0)
    if lib:
        w(f"From {lib[0].w:g} to {g0.fast_hi:g} m/s the VVF follows the bound's orbits (`make orbits`, "
          "agents/guidance/orbits.py, solved with the VVF's turn margin): it crawls along the circle at v_min where it moves "
          "with the target and loops round the rest at the yaw limit, two UAVs half a period apart (the spacing error there "
          "is in degrees of a period). Outside that range, as before.\n")
    w(f"Up to {g0.fast_lo:g} m/s the VVF circles (at the relative speed the yaw limit can hold, `holdable_circling_speed`; "
      "beyond the holdable speed it loops out a little on the side where it flies against the target). From there it "
      "stops circling: the UAVs keep stations on the target's track, one behind and one ahead (180 deg apart, the "
      "consensus offsets); up to v_min they weave across the track there, from v_min + 0.2 m/s on they fly beside the target "
      "where they are.\n")
    below = [f"{r['target_speed_mps']:g} m/s: {', '.join(r['below_bound'])}" for r in env_rows if r["below_bound"]]
    w("A law below the bound would mean the search missed a motion: " + ("none is, at any speed.\n" if not below
      else "**" + "; ".join(below) + "** (the bound must be improved there).\n"))
    w("![speed envelope](figures/speed_envelope.png)\n")
    tr_f = T("s2_fast", "vvf")
    err_f = np.abs(tr_f.range_and_los()[0] - R)
    w("### S2-fast (6 -> 2 -> 7 m/s)\n")
    w("Range error after the approach (t > 120 s), binned by the target's speed at that moment (VVF / Frew):\n")
    w("| target speed [m/s] | time in bin [s] | VVF mean UAV1 / UAV2 [m] | VVF max UAV1 / UAV2 [m] | Frew mean UAV1 / UAV2 [m] | Frew max UAV1 / UAV2 [m] |")
    w("|---|---|---|---|---|---|")
    tr_fl = T("s2_fast", "lvf")
    err_fl = np.abs(tr_fl.range_and_los()[0] - R)
    for lo, hi in ((0.0, 2.1), (2.1, 5.0), (5.0, 6.5), (6.5, 8.1)):
        m = (tr_f.t > 120.0) & (tr_f.target[:, 3] >= lo) & (tr_f.target[:, 3] < hi)
        if m.any():
            cells = [f"{' / '.join(f'{fn(e[i, m]):.1f}' for i in range(2))}" for e in (err_f, err_fl) for fn in (np.mean, np.max)]
            w(f"| {lo:g}-{hi:g} | {m.sum() * sc['s2_fast'].dt:.0f} | {cells[0]} | {cells[1]} | {cells[2]} | {cells[3]} |")
    w("")
    w("![S2-fast distance error](figures/s2_fast_distance_error.png)\n")

    w("## S3 — occlusion, role transition\n")
    p3 = sc["s3_occlusion"].paper
    s3 = S("s3_occlusion", "vvf")
    w("| | UAV 1 | UAV 2 |")
    w("|---|---|---|")
    w(f"| occlusion episodes (ours, VVF) | {s3['uav']['1']['occlusions']} | {s3['uav']['2']['occlusions']} |")
    w(f"| occluded [s] (ours) | {', '.join(f'{a:.1f}-{b:.1f}' for a, b in s3['uav']['1']['occlusion_episodes_s'])} | "
      f"{', '.join(f'{a:.1f}-{b:.1f}' for a, b in s3['uav']['2']['occlusion_episodes_s'])} |")
    w(f"| occluded [s] (paper) | {', '.join(f'{a}-{b}' for a, b in p3['uav1_occluded_s'])} | {', '.join(f'{a}-{b}' for a, b in p3['uav2_occluded_s'])} |")
    w(f"| continuity (steering on a state <= 0.5 s old) | {100 * s3['uav']['1']['continuity']:.1f}% | {100 * s3['uav']['2']['continuity']:.1f}% |")
    w(f"| max range error after convergence [m] | {s3['uav']['1']['max_error_after_convergence_m']:.2f} | {s3['uav']['2']['max_error_after_convergence_m']:.2f} |")
    w("")
    w(f"Both UAVs occluded at once: {s3['both_occluded_s']:.2f} s. Role changes: {s3['role_changes']} at "
      f"{', '.join(f'{x:g}' for x in s3['role_change_times_s'])} s; tau_decision = {', '.join(fmt(x, 2) for x in s3['tau_decision_s'])} s "
      f"(bound 2 T_pub + dt_sync = {s3['tau_bound_s']:.2f} s; in-process links deliver on the next tick). "
      f"Our target profile is not the paper's (its Figure 8 is only a picture), so the episode times differ; the pattern "
      "— several alternating episodes per UAV, never both at once — is the paper's.\n")
    w("![S3 trajectories](figures/s3_occlusion_trajectory_vvf.png)\n")
    w("![S3 roles](figures/s3_occlusion_roles_vvf.png)\n")
    w("![S3 distance error](figures/s3_occlusion_distance_error.png)\n")

    w("## S4 — noisy target state and sensor dropouts\n")
    p4 = sc["s4_noisy"].paper
    s4v, tr4 = S("s4_noisy", "vvf"), T("s4_noisy", "vvf")
    s4l, tr4l = S("s4_noisy", "lvf"), T("s4_noisy", "lvf")
    w("| | VVF (ours) | Frew (ours) | paper (HIL) |")
    w("|---|---|---|---|")
    w(f"| max \\|r-R\\| over 250-350 s [m] | {_window_max(tr4, R, 250, 350):.1f} | {_window_max(tr4l, R, 250, 350):.1f} | ~{p4['max_error_250_350_m']} |")
    w(f"| max \\|r-R\\| over 800-1000 s [m] | {_window_max(tr4, R, 800, 1000):.1f} | {_window_max(tr4l, R, 800, 1000):.1f} | {p4['error_800_1000_m'][0]}-{p4['error_800_1000_m'][1]} |")
    w(f"| role changes at [s] | {', '.join(f'{x:g}' for x in s4v['role_change_times_s'])} | {', '.join(f'{x:g}' for x in s4l['role_change_times_s'])} | "
      f"{', '.join(str(x) for x in p4['role_swaps_at_s'])} (dropout starts) |")
    w(f"| tau_decision [s] | {', '.join(fmt(x, 2) for x in s4v['tau_decision_s'])} | {', '.join(fmt(x, 2) for x in s4l['tau_decision_s'])} | |")
    w("")
    w("The role swaps follow the Master's dropouts by the 0.5 s observability timeout plus tau; a dropout of the Slave "
      "(UAV 2 at 325.6 s while UAV 1 is Master) changes nothing, as in the paper. Guidance steers on the raw noisy "
      "measurements here, as in the paper; the filter is compared below.\n")
    w("![S4 distance error](figures/s4_noisy_distance_error.png)\n")
    w("![S4 roles](figures/s4_noisy_roles_vvf.png)\n")

    beyond(w, sc, S, T, R, mc, figdir)
    wind_section(w, sc, S, T, R, mc_wind, figdir)
    jsbsim_section(w, sc, S, T, R, figdir)

    w("## paper_literal on every scenario\n")
    w("| scenario | max \\|r-R\\| in the last 20% of the run [m] |")
    w("|---|---|")
    for n in SCENARIOS:
        tr = T(n, "paper_literal")
        w(f"| {n} | {_window_max(tr, R, 0.8 * tr.t[-1], tr.t[-1]):.0f} |")
    w("")
    w("As printed (unsaturated PI, the printed lambda, omega = heading error / dt) the law dives at the target at the "
      "speed limit, cannot turn inside 264 m at 23 m/s and 5 deg/s, and loops without settling.\n")
    docs.mkdir(parents=True, exist_ok=True)
    (docs / "REPRODUCTION.md").write_text("\n".join(L))
    print(f"wrote {docs / 'REPRODUCTION.md'} and {len(list(figdir.glob('*.png')))} figures in {figdir} ({elapsed:.0f} s)")
    return 0
