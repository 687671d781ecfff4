"""REPORT.md of ``flexctl reproduce``: our numbers beside the paper's, table by table, differences explained."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from flexctl import paper

__all__ = ["md_table", "kinematics_section", "table6_section", "baselines_section", "strategy_table", "cases_section", "sweep_section",
           "integrator_section", "study_section", "robustness_section", "header_section", "model_notes_section",
           "generalisation_section"]


PAPER_ONLY = ("*Paper scenario only: measured on the paper's trajectory, the one the controllers were "
              "developed on; section 6d judges every strategy on held-out scenarios.*\n\n")


def _f(x: Any, digits: int = 4) -> str:
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    x = float(x)
    if x == 0:
        return "0"
    if abs(x) >= 1e5 or abs(x) < 1e-3:
        return f"{x:.{digits - 1}e}"
    return f"{x:.{digits}g}" if abs(x) < 1000 else f"{x:,.1f}"


def md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(_f(v) for v in r) + " |" for r in rows]
    return "\n".join(out) + "\n"


def header_section(meta: dict) -> str:
    return f"""# Reproduction report

Paper: *A Hierarchical Structure Control Strategy Based on MPC for a Six-DOF Flexible Joint
Manipulator*. Everything below was produced by

    flexctl reproduce --out results/paper

from `configs/paper.yaml` (simulation study) and `configs/learm.yaml` (bench), flexctl
{meta.get('flexctl_version')}, commit `{meta.get('git_commit')}`. `flexctl reproduce --check` regenerates
it into a temporary folder and compares every JSON number with this folder (tolerances in
`flexctl/io/check.py`: 1e-6 relative for the deterministic simulations, coarse for the real-time
bench run). Figures are in `figures/`.

**Reading guide.** The paper states no SSE units. Ours are stated everywhere: joint SSE in deg^2 on
the *link* angles q (where the arm really is), terminal SSE in mm^2 of the *wrist centre* (the
origin of frame 6 of the paper's DH table: it depends on joints 1-3 only, so wrist errors never
show in it). The paper feeds the motor angles theta to FK; the `*_motor_*` variants of every
table reproduce that choice.
"""


def model_notes_section() -> str:
    return """## Model choices (what the paper leaves open)

* **Kinematics**: Table 2's a2 = 431 mm does not reproduce Table 3; the classic PUMA a2 = 431.8 mm
  with d4 = 431 mm and a +90 deg offset on joint 2 does (section 1 below).
* **Dynamics**: classic PUMA 560 link masses, centres of mass and inertias (Armstrong / Corke).
  Rotor inertia J = Jm G^2 enters the motor equation only (never H(q), the Robotics Toolbox's
  double-counting trap); K = 1e4 N m/rad on every joint; no friction, no spring damping.
* **PD bottom layer** (eq. 14, no gravity compensation): the paper gives no gains. We use
  Kp = Jeff w^2, Kd = 2 zeta Jeff w with Jeff = J + H_ii(q0), w = 30 rad/s, zeta = 1, identical for
  both strategies, updated 30 times per T with the torque held in between. The PD-gain sweep
  (section 6) shows how the comparison depends on that choice.
* **MPC layer** (eq. 13): the paper's eq. 5 is garbled. Our prediction model is the closed loop of
  the plant under the discrete PD, linearised at the current state (H and C q' + G frozen over the
  horizon) and discretised exactly (modal zero-order hold over each PD sub-step, 30 sub-steps per
  T); Np = 30, Nc = 5, set points within +-180 deg, solved by Clarabel. Two departures, both
  documented and switchable in `control.mpc`:
  1. **Move blocking holds the set point's offset from the target** (`move_blocking: offset`) rather
     than the set point itself (eq. 13d, `move_blocking: setpoint`). With the literal eq. 13d the
     predicted arm stops after Nc samples while the target moves on, and the QP trades early
     tracking for that phantom error; the table in section 3 gives both.
  2. **A Kalman filter with measurement-offset states** feeds the MPC (`estimator.kind: kalman`),
     so that a noisy or offset angle measurement is not "corrected" by moving the arm.
* **Integration**: trapezoidal rule per PD sub-step with the rigid-body terms Picard-iterated over
  each sample (flexctl.core.integrator); checked against `solve_ivp` (DOP853, rtol 1e-10) in
  section 7.
"""


def kinematics_section(fk_mm: np.ndarray) -> str:
    rows = []
    for i, (ours, theirs) in enumerate(zip(fk_mm, paper.TABLE3_MM)):
        d = float(np.linalg.norm(np.asarray(ours) - np.asarray(theirs)))
        rows.append([["start", "via 1", "via 2", "end"][i], *theirs, *np.round(ours, 2).tolist(), d])
    return ("## 1. Kinematics: Table 4 through our FK against Table 3\n\n"
            + md_table(["point", "paper x", "paper y", "paper z", "FK x", "FK y", "FK z", "distance (mm)"], rows)
            + "\nAll within 0.5 mm: the paper's Table 3 values are rounded to 0.1 mm and its Table 4 to 1e-4 deg.\n")


def _pair_rows(d: dict, with_paper: bool = True) -> list[list]:
    """PD against the hierarchy per location (the paper's Table 6 layout), ours and optionally the paper's."""
    t6 = paper.TABLE6
    pd, hi = d["strategies"]["pd"], d["strategies"]["hierarchical"]
    imp = hi["improvement_pct"]
    rows = [["terminal", pd["terminal_sse_mm2"], hi["terminal_sse_mm2"], f"{imp['terminal']:.3f} %"]
            + ([t6["pd"]["terminal"], t6["hierarchical"]["terminal"], f"{t6['improvement_pct']['terminal']:.2f} %"]
               if with_paper else [])]
    for i in range(len(pd["joint_sse_deg2"])):
        rows.append([f"joint {i + 1}", pd["joint_sse_deg2"][i], hi["joint_sse_deg2"][i], f"{imp['joints'][i]:.3f} %"]
                    + ([t6["pd"]["joints"][i], t6["hierarchical"]["joints"][i],
                        f"{t6['improvement_pct']['joints'][i]:.2f} %"] if with_paper else []))
    return rows


HEAD = ["", "PD (ours)", "hierarchical (ours)", "improvement (ours)"]
HEAD_PAPER = HEAD + ["PD (paper)", "hierarchical (paper)", "improvement (paper)"]


def strategy_table(d: dict, spread: dict | None = None) -> str:
    """Every strategy of a comparison: terminal SSE, improvement over the baseline, joint SSEs."""
    base = d["baseline"]
    names = list(d["strategies"])
    n = len(d["strategies"][base]["joint_sse_deg2"])
    head = ["strategy", "terminal SSE (mm^2)", f"vs {base}", *[f"joint {i + 1} (deg^2)" for i in range(n)]]
    if spread is not None:
        head.insert(2, "terminal min .. max")
    rows = []
    for name in names:
        e = d["strategies"][name]
        row = [f"`{name}`", e["terminal_sse_mm2"],
               "baseline" if name == base else f"{e['improvement_pct']['terminal']:.3f} %", *e["joint_sse_deg2"]]
        if spread is not None:
            sp = spread[name]["terminal_sse_mm2"]
            row.insert(2, f"{_f(sp['min'])} .. {_f(sp['max'])}")
        rows.append(row)
    return md_table(head, rows)


def _ranking(d: dict) -> str:
    """Who leads on terminal SSE, and where each hierarchy stands against the best baseline."""
    terms = {k: v["terminal_sse_mm2"] for k, v in d["strategies"].items()}
    order = sorted(terms, key=terms.get)
    text = "Terminal SSE, best first: " + ", ".join(f"`{k}` {_f(terms[k])}" for k in order) + " mm^2."
    found = _best_baseline(terms)
    if found is None:
        return text
    best, b = found
    for h in (k for k in terms if _is_hierarchy(k)):
        ratio = terms[h] / b if b > 0 else np.inf
        if terms[h] <= b:
            text += f" `{h}` is at least as good as the best baseline, `{best}` ({_f(ratio)}x its SSE)."
        else:
            text += f" **`{h}` does not lead**: {_f(ratio)}x the SSE of the best baseline, `{best}`."
    return text


def table6_section(d: dict, literal: dict | None = None) -> str:
    text = ("## 3. Table 6: SSE, PD against the hierarchy (nominal run)\n\n"
            "The paper's run: its own GA segment times (7.3008, 2.5050, 4.2507) s, k_max = 705, T = 0.02 s. "
            "Units: ours terminal mm^2, joints deg^2 (link angles); the paper's unstated. The paper's "
            "baseline is its plain PD; section 4 compares the hierarchy with stronger baselines.\n\n"
            + md_table(HEAD_PAPER, _pair_rows(d)))
    pd, hi = d["strategies"]["pd"], d["strategies"]["hierarchical"]
    imp = hi["improvement_pct"]
    motor = [["terminal (FK of theta)", pd["terminal_sse_motor_mm2"], hi["terminal_sse_motor_mm2"],
              f"{imp['terminal_motor']:.3f} %"]]
    motor += [[f"joint {i + 1} (theta)", a, b, f"{c:.3f} %"] for i, (a, b, c) in enumerate(
        zip(pd["joint_sse_motor_deg2"], hi["joint_sse_motor_deg2"], imp["joints_motor"]))]
    text += ("\nThe same with the motor angles theta (the paper's choice for FK). The hierarchy puts the *link* "
             "on target, so on joints 2-3 its theta sits a spring deflection K^-1 G(q) (about 0.1 deg) away "
             "from it: that, not a tracking error, is what these numbers measure.\n\n" + md_table(HEAD, motor))
    if literal is not None:
        text += ("\nWith the literal eq. 13d (`move_blocking: setpoint`, the set point itself held from Nc on):\n\n"
                 + md_table(HEAD, _pair_rows(literal, with_paper=False)))
    text += """
**Why our numbers differ from the paper's.** Our PD SSE is far larger than the paper's and our
improvement far larger than its 33.7 %. The paper gives no PD gains; with ours (bandwidth 30 rad/s,
no gravity compensation, as eq. 14 prescribes) the PD lags the ramps by about 2 zeta / w times the
speed (about 4 deg on joint 4 at 1 rad/s) and sags under gravity on joints 2-3, and the
flexible joints add their static deflection. The hierarchy's MPC predicts exactly that lag and sag
(its model *is* the PD closed loop) and pre-shapes the set points, so what remains is the model's
linearisation error over one sample. The paper's hierarchy improves by only 21-42 %, which
suggests a much weaker MPC model (its eq. 5) or a different cost; its SSE magnitudes (0.1 for
joints 1-3, 59 for joints 4 and 6) are not reproducible without its gains and units. **The ~100 %
improvement measures the plain PD's lag and sag, not the MPC**: section 4 sets the hierarchy
against PD with gravity compensation and against a flatness-based feed-forward PD.
"""
    return text


def baselines_section(nominal: dict, noise: dict | None, dist: dict | None) -> str:
    """Every strategy in the nominal, noise and disturbance cases, with what each result says."""
    text = ("## 4. Against standard baselines\n\n"
            + PAPER_ONLY +
            "The paper measures the hierarchy against a PD without any model. A control engineer would deploy "
            "a model-based PD instead; both baselines below drive the same PD bottom layer with the same gains "
            "(docs/control.md, \"Baselines\"):\n\n"
            "* `pd-gravity`: set point q_d + K^-1 G(q_d) and feed-forward torque G(q_d);\n"
            "* `feedforward`: the flatness-based inverse dynamics of the flexible-joint model along the planned "
            "3-5-3 (set point theta_d, feed-forward tau_d + Kd theta_d'), both held over the sample and "
            "evaluated at mid-sample, where the zero-order hold makes them count.\n\n"
            "Improvements are over the paper's plain `pd`.\n\n### Nominal run\n\n"
            + strategy_table(nominal) + "\n" + _ranking(nominal) + "\n")
    if noise is not None:
        text += (f"\n### Case 1: noise, mean over {len(noise['seeds'])} seeds\n\n"
                 + strategy_table(noise, noise["spread"]) + "\n" + _ranking(noise) + "\n")
    if dist is not None:
        text += ("\n### Case 2: offset on the measured angles\n\n"
                 + strategy_table(dist) + "\n" + _ranking(dist) + "\n")
    text += _BASELINES_SAY.format(noise_text=_ratio_text(noise, "hierarchical-ff", "feedforward", "under noise"))
    return text


def _ratio_text(d: dict | None, a: str, b: str, where: str) -> str:
    """``where`` its mean terminal SSE is r x ``b``'s (from the data), or a pointer when not run."""
    if d is None or a not in d["strategies"] or b not in d["strategies"]:
        return f"{where} see section 5"
    ra, rb = d["strategies"][a]["terminal_sse_mm2"], d["strategies"][b]["terminal_sse_mm2"]
    return f"{where} its mean terminal SSE is {_f(ra / rb if rb > 0 else np.inf, 3)}x the `{b}` baseline's"


_BASELINES_SAY = """
**What this says.** With an exact model and clean measurements, the flatness feed-forward puts the
arm on the trajectory up to the zero-order hold, so the PD has nothing left to correct: it is the
strongest nominal baseline, and the paper's MPC (`hierarchical`), which re-derives the motion from a
model linearised once per sample, does not reach it. Its margin over plain PD is mostly what any
model-based controller gains over a model-free PD. `hierarchical-ff` (docs/control.md) lets the MPC
correct the feed-forward instead: nominally it is the feed-forward exactly; {noise_text} (its filter
assumes the sensor's noise and lets the torque states move fast only when the innovations show a jump
or a persistent bias: docs/control.md); its advantage is under model error, measured in section 6c.
The measurement-offset case is different in kind:
every PD-type strategy moves the arm by the offset (it cannot tell it from a real error), the
paper's hierarchy attributes it to the sensor, and `hierarchical-ff`'s default prior (a torque or a
real displacement) treats most of it as real. Where gravity does not couple, a real displacement of
the arm and a sensor offset look the same, so which one to assume is a prior
(`control.mpc_ff.disturbance`), not something an estimator can learn (both choices: section 6c).
"""


def cases_section(noise: dict, dist: dict) -> str:
    sp = noise["spread"]["hierarchical"]
    n_seeds = len(noise["seeds"])
    text = ("## 5. Robustness cases of the paper\n\n### Case 1: white noise on the measured angles\n\n"
            f"Uniform in [-0.001, 0.001] rad on every measured angle (theta and q), drawn fresh at every PD "
            f"update; mean over {n_seeds} seeds (the paper shows one run, Fig. 17).\n\n"
            + md_table(HEAD, _pair_rows(noise, with_paper=False)))
    rows = [["terminal improvement (%)", sp["improvement_terminal_pct"]["mean"], sp["improvement_terminal_pct"]["std"],
             sp["improvement_terminal_pct"]["min"], sp["improvement_terminal_pct"]["max"]]]
    for i in range(len(sp["improvement_joints_pct"]["mean"])):
        rows.append([f"joint {i + 1} improvement (%)", sp["improvement_joints_pct"]["mean"][i],
                     sp["improvement_joints_pct"]["std"][i], sp["improvement_joints_pct"]["min"][i],
                     sp["improvement_joints_pct"]["max"][i]])
    text += "\nSpread over seeds of the hierarchy's improvement over PD:\n\n" + md_table(["", "mean", "std", "min", "max"], rows)
    c = dist["case"]
    text += ("\n### Case 2: disturbance on the measured angles\n\n"
             f"+{c['amplitude_rad']} rad on the measured angles of joints {c['joints']} from t = {c['start_s']} s "
             f"for {c['duration_s']} s (Fig. 18).\n\n" + md_table(HEAD, _pair_rows(dist, with_paper=False)))
    text += """
The PD reacts to the offset measurement by moving the arm by the offset (it cannot tell); the
hierarchy's Kalman filter attributes a jump of the measured angles without a matching velocity
to a measurement offset and the MPC pre-compensates what the PD will do with it, so the true arm
stays on the target. Under noise, what is left of the hierarchy's SSE is estimation error, not
the PD's own reaction to the noisy motor angle: in a one-off diagnostic (seed 0) that handed the
MPC the true state while the PD still saw the noise, the terminal SSE was 0.54 mm^2 (nominal
0.43 mm^2) instead of 17 mm^2 with the filter. The filter's offset random walk
(`estimator.bias_walk_std_rad`) trades the two cases: a smaller walk averages the noise better
but follows a step offset more slowly.
"""
    return text


def sweep_section(sweep: dict) -> str:
    names = list(sweep["entries"][0]["strategies"])
    rows = [[e["w_rad_s"], *(e["strategies"][n]["terminal_sse_mm2"] for n in names)] for e in sweep["entries"]]
    hier = ""
    if "hierarchical" in names and "pd" in names:
        imps = [e["strategies"]["hierarchical"]["improvement_pct"] for e in sweep["entries"]] \
            if sweep["baseline"] == "pd" else None
        if imps:
            hier = (" The hierarchy's terminal improvement over `pd` ranges "
                    f"{_f(min(i['terminal'] for i in imps))}-{_f(max(i['terminal'] for i in imps))} %, worst joint "
                    f"{_f(min(min(i['joints']) for i in imps))} %.")
    return ("## 6. PD-gain sweep (same MPC settings)\n\n"
            "Whether the comparison hinges on the PD tuning: the nominal run repeated for PD bandwidths from 15 "
            "to 120 rad/s (Kp and Kd by the same rule, the same gains under every strategy), MPC unchanged. "
            "Terminal SSE (mm^2):\n\n"
            + md_table(["PD bandwidth w (rad/s)", *(f"`{n}`" for n in names)], rows)
            + "\nA stiffer PD shrinks its own lag and sag, and every strategy's error with it (figure "
              f"`pd_gain_sweep.png`).{hier}\n")


def study_section(study: dict) -> str:
    """PD bandwidth x MPC horizon for every strategy: one table of terminal SSE per strategy."""
    kw, kn = study["keys"]
    ws, nps = study["grid"][kw], study["grid"][kn]
    text = ("## 6b. Two-parameter study: PD bandwidth x MPC horizon (not in the paper)\n\n"
            + PAPER_ONLY +
            "The nominal run at every combination of the PD bandwidth w (Kp, Kd by the same rule) and the MPC "
            "horizon np (nc = 5), every strategy; terminal SSE in mm^2 (`flexctl sweep` with "
            f"`--grid {kw}=...` `--grid {kn}=...` gives the same table for any keys). Strategies without an MPC "
            "do not depend on np.\n")
    best = {}
    for name in study["strategies"]:
        cell = {(r[kw], r[kn]): (r["terminal_sse_mm2"] if r["status"] == "ok" else r["status"])
                for r in study["rows"] if r["strategy"] == name}
        rows = [[w, *(cell.get((w, n)) for n in nps)] for w in ws]
        text += f"\n`{name}`:\n\n" + md_table(["w (rad/s) \\ np", *map(str, nps)], rows)
        ok = {k: v for k, v in cell.items() if not isinstance(v, str)}
        if ok:
            best[name] = min(ok, key=ok.get)
    text += "\nBest point per strategy: " + ", ".join(f"`{k}` w = {v[0]}, np = {v[1]}" for k, v in best.items()) + "."
    for name in study["strategies"]:
        cell = {(r[kw], r[kn]): r["terminal_sse_mm2"] for r in study["rows"]
                if r["strategy"] == name and r["status"] == "ok"}
        lines = [[cell.get((w, n)) for n in nps] for w in ws]
        if any(v is None for line in lines for v in line) or all(len(set(line)) == 1 for line in lines):
            continue
        grows = all(all(a < b for a, b in zip(line, line[1:])) for line in lines)
        shrinks = all(all(a > b for a, b in zip(line, line[1:])) for line in lines)
        trend = "grows with np at every w" if grows else "falls with np at every w" if shrinks else \
            "is not monotone in np"
        text += f" `{name}`'s error {trend}."
    text += "\n"
    return text


def _is_hierarchy(name: str) -> bool:
    return name.startswith("hierarchical")


def _ok_sse(r: dict) -> float | None:
    return r["terminal_sse_mm2"] if r["status"] == "ok" else None


def _best_baseline(sse: dict[str, float | None]) -> tuple[str, float] | None:
    """The lowest SSE among the strategies that are not a hierarchy (None entries skipped), or None."""
    base = {s: v for s, v in sse.items() if v is not None and not _is_hierarchy(s)}
    if not base:
        return None
    best = min(base, key=base.get)
    return best, base[best]


def _case_verdict(case: dict, strategies: Sequence[str]) -> str:
    """Best strategy of a fixed case and where each hierarchy stands against the best baseline."""
    res = case["results"]
    ok = {s: _ok_sse(res[s]) for s in strategies if _ok_sse(res[s]) is not None}
    failed = [f"`{s}` {res[s]['status']}" for s in strategies if s not in ok]
    text = f"*{case['case']}*: "
    if ok:
        best = min(ok, key=ok.get)
        text += f"best `{best}` ({_f(ok[best])} mm^2)"
    found = _best_baseline(ok)
    if found is not None:
        b, sse_b = found
        for h in (s for s in strategies if _is_hierarchy(s)):
            if h in ok:
                ratio = ok[h] / sse_b if sse_b > 0 else np.inf
                text += f"; `{h}` {_f(ratio, 3)}x the best baseline (`{b}`)"
    if failed:
        text += "; " + ", ".join(failed)
    return text + "."


def _vec(v: Sequence[float]) -> str:
    return "(" + ", ".join(_f(x, 3) for x in v) + ")"


def _pulse_recovery_text(study: dict, aim_deg: float = 0.01) -> str:
    """The pulse case's recovery: each strategy's largest link error per joint 1 s after the pulse's end."""
    case = next((c for c in study["cases"] if "external_torque" in c["cases"]), None)
    if case is None:
        return ""
    res = {s: r for s, r in case["results"].items() if "after_pulse_max_deg" in r}
    if not res:
        return ""
    bound = next(iter(res.values()))["pulse_ringing_bound_deg"]
    text = ("\n\n**After the torque pulse.** Largest link error per joint from 1 s after the pulse's end (deg): "
            + "; ".join(f"`{s}` {_vec(r['after_pulse_max_deg'])}" for s, r in res.items())
            + f". An undamped spring mode of the model can keep ringing by up to 2 tau / K = {_vec(bound)} "
              "whatever the controller (a torque step on a link whose motor hardly moves leaves an oscillation of "
              "amplitude tau / K; the pulse has two edges).")
    for h in (s for s in res if _is_hierarchy(s)):
        miss = [i + 1 for i, x in enumerate(res[h]["after_pulse_max_deg"]) if not x < aim_deg]
        text += (f" `{h}` is below {_f(aim_deg)} deg on every joint." if not miss else
                 f" `{h}` is not below {_f(aim_deg)} deg on joint(s) {', '.join(map(str, miss))}.")
    return text


def robustness_section(study: dict, header: Sequence[str], rows: Sequence[Sequence[Any]],
                       prior_header: Sequence[str], prior_rows: Sequence[Sequence[Any]]) -> str:
    """Every strategy under plant mismatch, physical disturbances and a Monte-Carlo; the filter's prior.

    ``study`` is :meth:`RobustnessStudy.to_dict`; ``rows`` and ``prior_rows`` its tables.
    """
    names = study["strategies"]
    cs = study["case_settings"]
    mc = study["monte_carlo"]
    ext, step = cs.get("external_torque", {}), cs.get("state_step", {})
    text = ("## 6c. Robustness beyond the paper\n\n"
            + PAPER_ONLY +
            "The paper tests its hierarchy only on the very model it was designed with. Here the simulated arm "
            "differs from the model (`plant:`; the controllers, their models, filters and PD gains keep the "
            "nominal robot) or is pushed physically (`cases:`), one change at a time, then all at once in a "
            "Monte-Carlo. `flexctl robust`, `flexctl simulate --set plant.KEY=...` and `flexctl disturb --case ...` "
            "run any of these. Terminal SSE in mm^2; a run whose terminal error exceeds "
            f"{_f(mc['diverged_above_mm'])} mm (`robust.diverged_above_mm`) or whose state leaves the "
            "integrator's bounds counts as diverged.\n\n"
            f"* external torque pulse: {ext.get('torque_nm')} N m on the links of joints {ext.get('joints')} "
            f"from t = {ext.get('start_s')} s for {ext.get('duration_s')} s;\n"
            f"* true-state step: the arm itself (move: {step.get('move')}) displaced by {step.get('amplitude_rad')} rad "
            f"on joints {step.get('joints')} at t = {step.get('t_s')} s (not a sensor offset);\n"
            f"* Monte-Carlo: {mc['samples']} draws (seed {mc['seed']}, every strategy sees the same arms) of "
            + ", ".join(f"`{k}` {_dist_text(v)}" for k, v in mc["distributions"].items()) + ".\n\n"
            + md_table(header, rows) + "\n")
    text += "**What each case says.** " + " ".join(_case_verdict(c, names) for c in study["cases"])
    summ = mc["strategies"]
    div = {s: summ[s]["diverged"] + summ[s]["solver_failed"] for s in names}
    med = {s: (summ[s]["terminal_sse_mm2"] or {}).get("median") for s in names}
    ok_med = {s: v for s, v in med.items() if v is not None}
    if ok_med:
        best = min(ok_med, key=ok_med.get)
        text += (f" In the Monte-Carlo the lowest median is `{best}`'s ({_f(ok_med[best])} mm^2); diverged draws: "
                 + ", ".join(f"`{s}` {div[s]}" for s in names) + ". The parameter with the most influence on the "
                 f"SSE (mean absolute Spearman correlation over strategies) is `{mc['most_influential']}`.")
    text += _pulse_recovery_text(study)
    for h in (s for s in names if _is_hierarchy(s)):
        misses = []
        for c in study["cases"]:
            found = _best_baseline({s: _ok_sse(c["results"][s]) for s in names})
            mine = _ok_sse(c["results"][h])
            if found is not None and (mine is None or mine > 1.2 * found[1]):
                misses.append(c["case"])
        verdict = "within 1.2x of the best baseline in every case" if not misses else \
            "more than 1.2x the best baseline's SSE (or diverged) in: " + ", ".join(misses)
        text += f"\n\n`{h}`: {verdict}."
    pri = study.get("priors") or {}
    if pri.get("cases"):
        text += ("\n\n### The filter's prior: sensor offset or real displacement\n\n"
                 "`hierarchical-ff`'s filter has to decide what a persistent difference between the measured "
                 "and the predicted angles is (`control.mpc_ff.disturbance`): a torque on the links and motors "
                 "(`torque`: model error, a load, a real displacement that the arm must be brought back from) or "
                 "an offset of the sensors (`measurement_offset`, the paper's assumption). Where gravity does "
                 "not couple (joints 1 and 4-6) a displacement and an offset of the same size give identical "
                 "measurements, so this is a prior, not something the filter can learn. Both priors in both "
                 "situations (terminal SSE, mm^2):\n\n" + md_table(prior_header, prior_rows))
        default = pri["default"]
        for label, res in pri["cases"].items():
            ok = {p: _ok_sse(r) for p, r in res.items() if _ok_sse(r) is not None}
            if len(ok) == len(res):
                win = min(ok, key=ok.get)
                lose = max(ok, key=ok.get)
                text += (f"\nIn the {label.split(' (')[0]}, `{win}` does better ({_f(ok[win])} against "
                         f"{_f(ok[lose])} mm^2 for `{lose}`).")
            else:
                text += f"\nIn the {label.split(' (')[0]}: " + ", ".join(
                    f"`{p}` {_f(_ok_sse(r)) if _ok_sse(r) is not None else r['status']}" for p, r in res.items()) + "."
        other = ", ".join(f"`{p}`" for p in next(iter(pri["cases"].values())) if p != default)
        text += (f"\n\nThe default is `{default}`. A controller that takes a sensor offset for a real error "
                 "moves the arm by that offset and no further; one that takes a real displacement, a load or "
                 "any model error for a sensor fault leaves the arm off target for as long as it lasts, the worse "
                 f"failure on a real arm. Choose {other} only when the sensors are the known weak point.\n")
    return text + "\n"


def _dist_text(d: dict) -> str:
    if "uniform" in d:
        lo, hi = d["uniform"]
        text = f"uniform [{lo:g}, {hi:g}]"
    else:
        text = f"normal (mean {d['normal']['mean']:g}, std {d['normal']['std']:g})"
    return text + (" per joint" if d.get("per_joint") else "")


def integrator_section(acc: dict | None) -> str:
    if not acc:
        return ("## 7. Integrator accuracy\n\nThe stored solve_ivp reference (flexctl/resources/reference/paper_pd_reference.npz) "
                "was not available, so this section was skipped.\n")
    rows = [[f"joint {i + 1}", acc["max_abs_q_err_rad"][i], "1e-5" if i < 3 else "1e-4"] for i in range(6)]
    rows.append(["terminal (mm)", acc["max_terminal_err_mm"], "0.01"])
    return ("## 7. Integrator accuracy on the full paper PD run\n\n"
            f"Fast integrator against `solve_ivp` ({acc['method']}, rtol {acc['rtol']:g}, atol {acc['atol']:g}; "
            f"{acc['nfev']:,} right-hand-side evaluations), 705 samples:\n\n"
            + md_table(["", "max abs error (rad)", "target"], rows))


def bench_section(summaries: dict[str, dict], joints: Sequence[int] = (2, 3, 4)) -> str:
    """Paper 5.3 on the emulator: rise, overshoot, settling and SSE per strategy for the sensed joints."""
    rows = []
    for j in joints:
        row = [f"joint {j}"]
        for strat in ("pd", "hierarchical"):
            js = next(x for x in summaries[strat]["joints"] if x["joint"] == j)
            row += [js.get("rise_time_s_mean"), js.get("overshoot_pct_max"), js.get("settling_time_s_max"),
                    js.get("steady_state_error_deg_max_abs")]
        rows.append(row)
    head = ["", "PD rise (s)", "PD overshoot (%)", "PD settling (s)", "PD abs steady err (deg)",
            "hier rise (s)", "hier overshoot (%)", "hier settling (s)", "hier abs steady err (deg)"]
    status = ", ".join(f"{k}: {v['status']}, {v['periods']} periods, {v['overruns']} overruns"
                       for k, v in summaries.items())
    return ("## 8. Bench experiment (paper 5.3) on the emulator\n\n"
            "The paper drives a LeArm to given joint targets with PD and with the hierarchy, measures joints 2-4 "
            "with BWT901CL sensors and compares the curves (its Figures 20-22, no numbers). We run the same "
            "experiment through `flexctl hw` against `flexctl hw emulate` (real pyserial on pseudo-terminals; "
            "the emulator's servos deliberately differ from the controller's model, see docs/hardware.md). "
            "Overshoot is how far a joint goes past where it settles, in % of the step.\n\n"
            + md_table(head, rows)
            + f"\nRuns: {status}. The numbers come from a real-time loop and vary slightly from run to run; "
              "`--check` compares them coarsely. Not run on a real LeArm: the bench protocols and the safety "
              "paths are tested byte-exact and end to end, the physics only against the emulator.\n")


def planning_section(study: dict, ga_plan: dict) -> str:
    """Section 5.1 and Table 5."""
    opt = study["optimum"]
    runs = [r for r in study["runs"]]
    n = max(r["run"] for r in runs)
    rows = []
    for i in range(1, n + 1):
        get = {r["label"]: r for r in runs if r["run"] == i}
        rows.append([i, *(f"{get[k]['total_time_s']:.4f}" for k in ("ga_paper", "pso_paper", "ga_default")),
                     paper.TABLE5_GA_S[i - 1] if i <= 10 else None, paper.TABLE5_PSO_S[i - 1] if i <= 10 else None])
    s = study["summary"]
    gap_rows = [[k, f"{v['feasible']}/{v['runs']}", v["gap_to_optimum_pct"]["min"], v["gap_to_optimum_pct"]["mean"],
                 v["gap_to_optimum_pct"]["max"]] for k, v in s.items() if "feasible" in v]
    gap_rows += [[k.replace("paper_table5_", "paper Table 5 "), "-", v["gap_to_optimum_pct"]["min"],
                  v["gap_to_optimum_pct"]["mean"], v["gap_to_optimum_pct"]["max"]]
                 for k, v in s.items() if "feasible" not in v]
    pt = study["paper_times_evaluated"]
    prow = [[k.upper(), ", ".join(f"{t:.4f}" for t in v["times_s"]), v["total_time_s"],
             ", ".join(f"{x:.3f}" for x in v["peak_velocity_rad_s"]), v["respects_v_max"]] for k, v in pt.items()]
    return ("## 2. Planning (section 5.1, Table 5)\n\n"
            "The paper's problem: Table 4 waypoints, V_max = 1 rad/s on every joint. The **exact optimum** (scaling "
            f"argument, 2-D search over the segment-time ratios) is **{opt['total_time_s']:.6f} s** with times "
            f"({', '.join(f'{t:.4f}' for t in opt['times_s'])}) s; active constraint: {', '.join(opt['active'])}.\n\n"
            "The paper's own published times evaluated exactly:\n\n"
            + md_table(["", "times (s)", "total (s)", "peak abs velocity per joint (rad/s)", "respects V_max"], prow)
            + "\n**The paper's GA result breaks its own speed limit** (joint 4 reaches about 1.16 rad/s); its PSO "
              "result is feasible but almost three times the optimum.\n\n"
              "Table 5, total time (s) per run, ours (seeds plan.seed + run - 1) beside the paper's:\n\n"
            + md_table(["run", "GA, paper preset (per joint + Step 8)", "PSO, paper settings", "GA, our default",
                        "paper GA", "paper PSO"], rows)
            + "\nGap to the exact optimum (%):\n\n"
            + md_table(["configuration", "feasible", "min", "mean", "max"], gap_rows)
            + f"\nOur config's plan (`flexctl plan configs/paper.yaml`: {ga_plan['method']}, {ga_plan['mode']} mode) "
              f"is {ga_plan['total_time_s']:.6f} s ({ga_plan['gap_to_optimum_pct']:.2e} % above the optimum).\n\n"
              "**Why we differ.** With the paper's population, generations, crossover and mutation rates our GA lands "
              "within 0.4 % of the optimum on every seed, and PSO with the paper's settings within 0.7 %; the paper's "
              "Table 5 runs are 26-178 % above it. The paper does not give its search space, encoding or operators; "
              "ours are a real-coded GA with tournament selection, mask crossover, elitism and a multiplicative "
              "mutation (see flexctl.planning.search), evaluated with exact peaks. The default preset adds a "
              "scaling repair that puts every individual on the speed-limit boundary, which makes the GA a search "
              "over the two free time ratios and reaches the optimum to about 1e-8 %. Figures: `fig03-05` (the "
              "paper's PSO times), `fig06-08` (the paper's GA times: joint 4 above the V_max line) and "
              "`fig06-08_optimum` (the exact optimum); `convergence.png`.\n")


def _r(x: float | None) -> str:
    return "inf" if x is None else f"{x:.3g}"


def generalisation_section(study: dict) -> str:
    """Every strategy at its defaults and tuned on train, on each suite's test split (ratios to the best)."""
    text = ["## 6d. Generalisation: held-out scenarios\n",
            "Every verdict above is measured on the paper's own trajectory, the one the controllers were "
            "developed on; they hold for that scenario only. Here each strategy runs on generated scenarios it "
            "was never tuned on (`flexctl suite`, docs/suite.md): random reachable waypoints within a fraction "
            "of the joint limits, a random speed limit and the exact time-optimal segment times, then a 2 s "
            "hold; a simulated arm drawn from the design box; noise, encoder quantisation and a compute delay "
            "each in about a third of the scenarios; a torque pulse, a true-state step or a payload change in a "
            "third. `NAME+tuned` is the strategy with its declared settings tuned by `flexctl tune` on the "
            "train split (disjoint from the test split). The ratio is each strategy's terminal SSE over the "
            "best strategy's on the same scenario, with a floor eps added to both (a divergence is inf); "
            "\"vs best baseline\" divides by the best non-MPC strategy instead (defaults and tuned), "
            "\"vs feedforward\" by the plain feed-forward's.\n"]
    for label, res in study.items():
        summ = res["summary"]
        strategies = summ["strategies"]
        rows = []
        for name, e in strategies.items():
            r = e["ratio"]
            st = e["status"]
            vb = e.get("vs_best_baseline") or {}
            vf = e.get("vs_feedforward") or {}
            rows.append([f"`{name}`", f"{e['win_rate']:.2f}", f"{e['within_1_2']:.2f}", _r(r["median"]),
                         _r(r["p90"]), _r(r["worst"]), st["diverged"] + st["failed"] + st["error"],
                         _r(vb.get("median")), f"{vb.get('within_1_2', 0):.2f}", _r(vf.get("worst"))])
        tuned = {k: v["overrides"] for k, v in strategies.items() if v["overrides"]}
        text.append(f"### {label}: {summ['scenarios']} test scenarios (`{res['config'].split('/')[-1]}`, "
                    f"eps {summ['eps_mm2']:g} mm^2)\n")
        text.append(md_table(["strategy", "wins", "within 1.2x", "median ratio", "p90", "worst", "diverged",
                              "vs best baseline: median", "within 1.2x", "vs feedforward: worst"], rows))
        if tuned:
            text.append("Tuned values (train split): " + "; ".join(
                f"`{k}`: " + ", ".join(f"`{o}`" for o in v) for k, v in tuned.items()) + ".\n")
        text.append(f"Performance profiles: `figures/generalisation_{label}_suite_profiles.png`; median ratio by "
                    f"scenario family: `figures/generalisation_{label}_suite_families.png`.\n")
        text.append(_generalisation_verdict(strategies))
    return "\n".join(text) + "\n"


def _generalisation_verdict(strategies: dict) -> str:
    """What the table says, in words computed from it."""
    best = max(strategies, key=lambda k: (strategies[k]["win_rate"], -(strategies[k]["ratio"]["median"] or 1e300)))
    e = strategies[best]
    out = [f"**What it says.** The most frequent winner is `{best}` (best on {e['win_rate']:.0%} of the scenarios, "
           f"within 1.2x of the best on {e['within_1_2']:.0%}, median ratio {_r(e['ratio']['median'])})."]
    for name, m in strategies.items():
        if m["family"] != "mpc":
            continue
        vb = m.get("vs_best_baseline") or {}
        vf = m.get("vs_feedforward") or {}
        st = m["status"]
        div = st["diverged"] + st["failed"] + st["error"]
        lead = ("leads the best baseline" if (vb.get("median") or 1e300) < 1.0 else "does not lead the best baseline")
        harm = ""
        if vf:
            harm = (f"; against the plain feed-forward its worst ratio is {_r(vf.get('worst'))} "
                    f"({vf.get('within_1_2', 0):.0%} of scenarios within 1.2x)")
        out.append(f"`{name}` {lead} (median ratio to it {_r(vb.get('median'))}, within 1.2x on "
                   f"{vb.get('within_1_2', 0):.0%}){harm}; {div} runs diverged or failed.")
    return " ".join(out) + "\n"
