"""The Markdown table of a results.json: every figure with its spread, targets met or missed."""

from __future__ import annotations

from typing import Any

from benchmarks.synthesis import LAYERS
from maglev_lpv.metadata import environment_line

Row = tuple[str, str, str, str, str, str]


def _t(d: dict[str, Any] | None, unit: str = "s", digits: int = 2) -> tuple[str, str, str]:
    """(median, 'min–max (spread %)', n) of a timing.Stat dict."""
    if not d:
        return "—", "", ""
    fmt = f"{{:.{digits}f}}"
    med = fmt.format(d["median"]) + (f" {unit}" if unit else "")
    spread = (
        f"{fmt.format(d['min'])}–{fmt.format(d['max'])} ({d['spread_pct']:.0f} %)"
        if d["n"] > 1
        else ""
    )
    return med, spread, str(d["n"])


def _met(flag: bool | None) -> str:
    return "" if flag is None else ("**met**" if flag else "**missed**")


def target_rows(res: dict[str, Any]) -> list[Row]:
    """The targets of benchmarks.targets: each with its baseline and the speed-up in one run."""
    tg = res.get("targets") or {}
    out: list[Row] = []
    d = tg.get("design")
    if d:
        g = d["guarantee"]
        med, spread, n = _t(d["new_s"], "s", 1)
        out.append(
            (
                "target: design",
                "`maglev-lpv design` process",
                med,
                f"{spread}; baseline (one process, one step after the other) "
                f"{d['baseline_s']['median']:.1f} s, speed-up {d['speedup']['median']:.2f}×; "
                f"certificate {g['certificate']:.5g} vs 1.05 γ = {1.05 * g['gamma']:.5g}; "
                f"controllers identical: {d['controllers_identical']}",
                n,
                f"≤ {d['target_s']:g} s {_met(d['met'])}",
            )
        )
    for kind in ("pythonfmu", "native"):
        p = tg.get(f"paper_{kind}")
        if not p:
            continue
        med, spread, n = _t(p["new_s"], "s", 1)
        st = p.get("stages_s", {}).get("new", {})
        out.append(
            (
                f"target: paper ({kind})",
                "run_paper (design, FMUs, 68 runs, report)",
                med,
                f"{spread}; baseline (workers=1, one-process design) "
                f"{p['baseline_s']['median']:.1f} s, speed-up {p['speedup']['median']:.2f}×; "
                f"results identical: {p['results_identical']}, step-sensitivity table "
                f"identical: {p.get('fine_step_table_identical')}; stages "
                + ", ".join(f"{k} {v:.1f}" for k, v in st.items()),
                n,
                f"≤ {p['target_s']:g} s {_met(p['met'])}",
            )
        )
    sim = tg.get("simulate")
    if sim:
        med, spread, n = _t(sim["beyond_start_s"], "s", 2)
        out.append(
            (
                "target: simulate (native)",
                f"LPV ramp 600 s at 10 ms ({sim['steps']} steps), beyond process start",
                med,
                f"{spread}; RTF {sim['rtf_beyond_start']:.0f}; process "
                f"{sim['process_s']['median']:.2f} s, start {sim['startup_s']['median']:.2f} s; "
                f"baseline (Python loop, np.savetxt) {sim['baseline_beyond_start_s']['median']:.2f}"
                f" s, speed-up {sim['speedup']['median']:.2f}×, results identical: "
                f"{sim['results_identical']}; "
                "split " + ", ".join(f"{k} {v:.2f}" for k, v in sim["split_s"].items()),
                n,
                f"RTF ≥ {sim['target_rtf']:g} {_met(sim['met'])}",
            )
        )
    return out


def rows(res: dict[str, Any]) -> list[Row]:
    out: list[Row] = target_rows(res)
    syn = res.get("synthesis") or {}
    for name, d in (syn.get("lti") or {}).items():
        out.append(
            ("LTI " + name, "LMI synthesize_lti (2 SDPs + check)", *_t(d["lmi_s"], "s", 3), "")
        )
        out.append(("LTI " + name, "slycot hinfsyn", *_t(d["slycot_s"], "s", 4), ""))
        out.append(
            ("LTI " + name, "time ratio LMI / slycot", *_t(d["time_ratio_lmi_slycot"], "", 1), "")
        )
        out.append(
            (
                "LTI " + name,
                "γ ratio LMI / slycot",
                f"{d['gamma_ratio_lmi_slycot']:.5f}",
                f"γ LMI {d['gamma_opt_lmi']:.5g}, slycot {d['gamma_slycot']:.5g}",
                "",
                "",
            )
        )
    for r in syn.get("lpv_grid") or []:
        med, spread, n = _t(r["synthesis_s"], "s", 2)
        extra = (
            f"; γ_opt {r['gamma_opt']:.4g}, lower bound {r['gamma_lower_bound']:.4g}, "
            f"{r['iterations']} it."
            if r.get("gamma_opt") is not None
            else ""
        )
        parts = r.get("parts_s") or {}
        split = ", ".join(f"{k.removesuffix('_s')} {v:.2f}" for k, v in parts.items())
        out.append(
            (
                f"LPV {r['grid_points']} pts, ν {r['nu_deg_s']:g} °/s",
                "synthesize_lpv",
                med,
                (spread + "; " if spread else "")
                + split
                + extra
                + (f" ERROR {r['error']}" if r.get("error") else ""),
                n,
                "",
            )
        )
    pd = syn.get("paper_design")
    if pd:
        med, spread, n = _t(pd["design_plus_certificate_s"], "s", 2)
        out.append(
            (
                f"LPV paper design ({pd['grid_points']} pts, ν {pd['nu_deg_s']:g} °/s)",
                "design + certificate",
                med,
                spread,
                n,
                f"< {pd['target_s']:g} s {_met(pd['target_met'])}",
            )
        )
        canon = pd["layer_totals_s"]["canonicalization"]
        out.append(
            (
                "  what-if",
                "design + certificate without cvxpy canonicalization",
                f"{pd['design_plus_certificate_s']['median'] - canon:.2f} s",
                f"canonicalization {canon:.2f} s of the total",
                "",
                "",
            )
        )
        split = pd["split_s"]
        for stage in dict.fromkeys(key.split("/")[0] for key in split):
            tot = split.get(f"{stage}/total", 0.0)
            parts = ", ".join(
                f"{layer} {split.get(f'{stage}/{layer}', 0.0):.2f}"
                for layer in ("build_and_other", *LAYERS)
            )
            out.append(("  stage " + stage, "wall [s]; split [s]", f"{tot:.2f} s", parts, "", ""))
        lt = pd["layer_totals_s"]
        out.append(
            (
                "  all stages",
                "by layer [s]",
                f"{sum(lt[k] for k in lt if k != 'clarabel_internal'):.2f} s",
                ", ".join(f"{k} {v:.2f}" for k, v in lt.items()),
                "",
                "",
            )
        )
        out.append(
            (
                "  dense checks (run_lpv)",
                "frozen norms + margins, 10× grid",
                *_t(pd["dense_checks_s"], "s", 2),
                "",
            )
        )
    meta = res.get("meta") or {}
    if meta.get("design_s"):
        out.append(
            (
                "controller data",
                "maglev_lpv.design_controllers() (20 pts, ν 0.1 °/s), once",
                f"{meta['design_s']:.1f} s",
                "",
                "1",
                "",
            )
        )
    if meta.get("fmus_build_s"):
        out.append(
            (
                "controller data",
                "maglev_lpv.build_fmus, once",
                f"{meta['fmus_build_s']:.2f} s",
                "",
                "1",
                "",
            )
        )
    cs = res.get("cosim") or {}
    for c, d in (cs.get("fmu_path") or {}).items():
        med, spread, n = _t(d, "s", 2)
        tgt = ""
        if c == "lpv":
            tgt = f"RTF ≥ 500 {_met(cs['targets']['rtf_lpv']['met'])}"
        out.append(
            (
                f"FMU path {c}",
                f"{d['stop_s']:g} s ramp, {d['steps']} steps",
                med,
                f"{spread}; {d['us_per_step']:.0f} µs/step; RTF {d['rtf']:.1f} "
                f"({d['rtf_min']:.1f}–{d['rtf_max']:.1f})",
                n,
                tgt,
            )
        )
    for c, d in (cs.get("vs_inprocess") or {}).items():
        med, spread, n = _t(d["ratio_fmu_inprocess"], "", 3)
        out.append(
            (
                f"FMU vs in-process {c}",
                f"wall ratio FMU / in-process, {d['stop_s']:g} s",
                med,
                f"{spread}; FMU {d['fmu']['median']:.2f} s, in-process "
                f"{d['inprocess']['median']:.2f} s ({d['inprocess']['us_per_step']:.0f} "
                f"µs/step); max |Δθ| {d['max_theta_difference_rad']:.2g} rad",
                n,
                f"≤ 3 {_met(d['ratio_fmu_inprocess']['median'] <= 3.0)}",
            )
        )
    for m, d in (cs.get("vs_simulate_fmu") or {}).items():
        med, spread, n = _t(d["ratio_master_fmpy"], "", 3)
        out.append(
            (
                f"{m} alone",
                "wall ratio cosim.fmi.Slave / fmpy.simulate_fmu",
                med,
                f"{spread}; Slave {d['master_slave']['median']:.2f} s, simulate_fmu "
                f"{d['fmpy_simulate_fmu']['median']:.2f} s, {d['steps']} steps",
                n,
                "",
            )
        )
    ssp = cs.get("vs_simulate_ssp") or {}
    if "ratio_master_fmpy_ssp" in ssp:
        med, spread, n = _t(ssp["ratio_master_fmpy_ssp"], "", 3)
        out.append(
            (
                f"closed loop {ssp['controller']}",
                "wall ratio master / fmpy.ssp.simulate_ssp",
                med,
                f"{spread}; master {ssp['master']['median']:.2f} s, simulate_ssp "
                f"{ssp['fmpy_simulate_ssp']['median']:.2f} s, {ssp['steps']} steps",
                n,
                "",
            )
        )
    elif ssp:
        out.append(("closed loop", "fmpy.ssp.simulate_ssp", "—", str(ssp), "", ""))
    for c, d in (cs.get("split") or {}).items():
        g = d["group_fractions"]
        us = d.get("group_us_per_step") or {}
        out.append(
            (
                f"per-step split {c}",
                "cProfile shares (µs/step scaled)",
                f"{d['us_per_step_unprofiled']:.0f} µs/step"
                if d.get("us_per_step_unprofiled")
                else "—",
                ", ".join(
                    f"{k} {100 * v:.0f} % ({us.get(k, 0):.0f} µs)"
                    for k, v in sorted(g.items(), key=lambda kv: -kv[1])
                ),
                "",
                "",
            )
        )
    out += pystep_rows(res.get("pystep") or {})
    out += campaign_rows(res.get("campaign") or {})
    out += _native_rows(res.get("native") or {})
    pj = res.get("paper") or {}
    if pj:
        med, spread, n = _t(pj["total_s"], "s", 1)
        out.append(("main job", "`maglev-lpv paper` end to end", med, spread, n, ""))
        for k, d in pj["stages_s"].items():
            out.append(("  paper stage", k, *_t(d, "s", 1), ""))
        ds = pj.get("design_steps_s") or {}
        if ds:
            out.append(
                (
                    "  design stage split",
                    "run_design times_s [s]",
                    f"{ds.get('total', 0):.1f} s",
                    ", ".join(f"{k} {v:.1f}" for k, v in ds.items() if k != "total"),
                    "",
                    "",
                )
            )
        rs = pj.get("runs_s") or {}
        if rs:
            out.append(
                (
                    "  simulation split",
                    "per run [s]",
                    f"{sum(rs.values()):.1f} s",
                    ", ".join(f"{k} {v:.1f}" for k, v in rs.items()),
                    "",
                    "",
                )
            )
    return out


def pystep_rows(ps: dict[str, Any]) -> list[Row]:
    """Rows of benchmarks.pystep: µs per step of the pythonfmu loop, this runtime against the
    baseline runtime, and their ratio per repeat."""
    out: list[Row] = []
    for key, r in (ps.get("runs") or {}).items():
        med, spread, n = _t(r["ratio"], "×")
        what = (
            f"{key}: {r['current_us_per_step']:.0f} µs/step vs {r['baseline_us_per_step']:.0f}"
            f" ({ps['baseline_ref']}), {'identical' if r['identical'] else '**DIFFERENT**'}"
        )
        out.append(("pythonfmu per step", what, med, spread, n, ""))
    return out


def campaign_rows(cp: dict[str, Any]) -> list[Row]:
    """Rows of the campaign benchmark: runs/s with 1 and 2 workers, their ratio, the plain loop
    and the Dask overhead per run."""
    if not cp:
        return []
    what = f"{cp['runs']} runs of the {cp['stop_s']:g} s ramp ({cp['steps']} steps)"
    out: list[Row] = [("campaign plain loop", what + ", one process", *_t(cp["plain_s"]), "")]
    for w in (1, 2):
        d = cp[f"workers_{w}"]
        med, spread, n = _t(d["wall_s"])
        detail = (
            f"{spread}; {d['runs_per_s']:.2f} runs/s; cluster start {d['cluster_start_s']:.1f} s"
        )
        out.append((f"campaign {w} worker{'s' * (w > 1)}", what, med, detail, n, ""))
    t = cp["targets"]
    med, spread, n = _t(cp["throughput_ratio_2_1"], "", 2)
    out.append(
        (
            "campaign throughput",
            "runs/s ratio 2 workers / 1 worker, per repeat",
            med,
            spread,
            n,
            f"≥ {t['throughput_ratio']['target']:g} {_met(t['throughput_ratio']['met'])}",
        )
    )
    share = cp["overhead_share_of_run"]
    outside = cp["outside_task_per_run_s"]
    out.append(
        (
            "campaign Dask overhead",
            "(1 worker − plain loop) / plain loop, per repeat",
            f"{100 * share['median']:.1f} %",
            f"{100 * share['min']:.1f}–{100 * share['max']:.1f} %; "
            f"{1e3 * cp['overhead_per_run_s']:.1f} ms per run; outside the task "
            f"{1e3 * outside['median']:.1f} ms per run; runs in a worker take "
            f"{cp['in_task_vs_plain']:.3f}× the plain loop's time",
            str(share["n"]),
            f"< {100 * t['overhead_share']['target']:g} % {_met(t['overhead_share']['met'])}",
        )
    )
    return out


def _goal(label: str, target: dict[str, Any]) -> str:
    """'<label> ≥ <target> **met**' (or missed) of a {"target", "met"} dict."""
    return f"{label} ≥ {target['target']:g} {_met(target['met'])}"


def _native_rows(na: dict[str, Any]) -> list[Row]:
    """benchmarks.native: both FMU kinds through the fmpy master, the split, ecos."""
    if not na:
        return []
    out: list[Row] = []
    for kind in ("native", "pythonfmu"):
        d = na[kind]
        med, spread, n = _t(d, "s", 3)
        tgt = _goal("RTF", na["targets"]["rtf_fmpy"]) if kind == "native" else ""
        out.append(
            (
                f"fmpy master, {kind} FMUs",
                f"LPV {na['stop_s']:g} s ramp, {na['n_steps']} steps",
                med,
                f"{spread}; {d['us_per_step']:.2f} µs/step; RTF {d['rtf']:.0f} "
                f"({d['rtf_min']:.0f}–{d['rtf_max']:.0f})",
                n,
                tgt,
            )
        )
    out.append(
        (
            "native vs pythonfmu",
            "wall ratio pythonfmu / native, same run",
            *_t(na["ratio_pythonfmu_over_native"], "", 1),
            "",
        )
    )
    split = na["native_split_us_per_step"]
    out.append(
        (
            "  native per-step split",
            "µs/step",
            f"{sum(split.values()):.2f} µs",
            ", ".join(f"{k.replace('_', ' ')} {v:.2f}" for k, v in split.items()),
            "",
            "",
        )
    )
    ecos = na.get("ecos_cli") or {}
    if "error" in ecos:
        out.append(("ecos command line", "native FMUs", "—", ecos["error"], "", ""))
    for key, label in (("no_csv", "--noCsv"), ("csv", "CSV of every variable")):
        d = ecos.get(key)
        if not d:
            continue
        rtf = d["rtf_stepping"]
        details = f"stepping RTF {rtf:.0f}" if rtf else "stepping RTF —"
        details += f"; start-up {d['startup_s']:.3f} s; RTF incl. start {d['rtf_incl_start']:.0f}"
        tgt = _goal("stepping RTF", na["targets"]["rtf_ecos_cli"]) if key == "no_csv" else ""
        out.append(
            (
                f"ecos command line, {label}",
                f"marginal cost per step ({d['steps'][1]} − {d['steps'][0]} steps)",
                f"{d['us_per_step']:.2f} µs",
                details,
                str(d["seconds"][1]["n"]),
                tgt,
            )
        )
    return out


def markdown(res: dict[str, Any]) -> str:
    """The whole table (header with machine and load)."""
    meta = res.get("meta", {})
    head = (
        f"Benchmarks {meta.get('date', '')}, {meta.get('cpus', '?')} CPUs, load average "
        f"{meta.get('load_start', '?')} → {meta.get('load_end', '?')}, "
        f"{'quick' if meta.get('quick') else 'full'} run, {meta.get('wall_s', 0):.0f} s. "
        "Medians over n runs; spread = (max − min)/median."
    )
    if meta.get("environment"):
        head += f" Environment: {environment_line(meta['environment'])}."
    lines = [
        head,
        "",
        "| area | quantity | median | spread / details | n | target |",
        "|---|---|---|---|---|---|",
    ]
    lines += ["| " + " | ".join(c.removeprefix("; ") for c in r) + " |" for r in rows(res)]
    return "\n".join(lines) + "\n"
