"""``reproduction.md``: the paper's claims, each beside what ``pvreplay reproduce`` measured.

Built from ``results.json`` alone (nothing here recomputes a number), so the page and the
JSON cannot disagree. One table, claim by claim, then each experiment's details, the
definitions the numbers follow, and the figures.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pvreplay.report.reproduction_readings import readings_section


def _n(v: Any, digits: int = 3) -> str:
    if v is None:
        return "not settled"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def _holds(ok: bool | None) -> str:
    return "-" if ok is None else ("yes" if ok else "**no**")


def _faster(ok: bool | None) -> str:
    return "-" if ok is None else _holds(ok) + " (faster than W = I)"


def _lt(a: Any, b: float) -> bool | None:
    return None if a is None else a < b


def _rate_note(fps: int) -> str:
    if fps == 30:
        return " (the paper's camera rate)"
    return (
        " (the paper ran at 30 fps; at 15 fps the servo's height loop, k2 = 10, limit-cycles by "
        "about 0.17 m under the NMPC's rate input cost)"
    )


def claims(r: Mapping[str, Any]) -> list[tuple[str, str, str, str]]:
    """``(claim, paper, pvreplay, holds)`` rows of the summary table."""
    w, ws, e, rt = r["w_selection"], r["workspace"], r["eight_flights"], r["runtime_ms"]
    st, pk = w["settling_s"], w["peak_abs_wxy"]
    wi, wp = st["W_identity"], st["W_paper"]
    faster = None if wp is None else (wi is None or wp < wi)
    sv = w["settling_vx_s"]
    vx_faster = (
        None if sv["W_paper"] is None else (sv["W_identity"] is None or sv["W_paper"] < sv["W_identity"])
    )
    rows = [
        ("W = I: r~, theta~ settle (s)", "about 30", _n(wi), "-"),
        (
            "W = diag(1,1,1,50,50,1): r~, theta~ settle (s)",
            "about 7",
            _n(wp),
            _holds(faster) + " (faster than W = I)",
        ),
        ("W = I: vx settles to vx_max (s)", "about 30", _n(sv["W_identity"]), "-"),
        (
            "W = diag(1,1,1,50,50,1): vx settles (s)",
            "about 7",
            _n(sv["W_paper"]),
            _faster(vx_faster),
        ),
        (
            "paper W keeps wx, wy commanded near 0 (peak, rad/s)",
            "W = I does not",
            f"W = I {_n(pk['W_identity'])}, paper W {_n(pk['W_paper'])}",
            _holds(pk["W_paper"] < pk["W_identity"]),
        ),
        (
            "eta_zd 5 m, VS alone climbs past 4.5 m (max height, m)",
            "> 4.5",
            _n(ws["vs"]["max_z"]),
            _holds(ws["claims"]["vs_exceeds_bound"]),
        ),
        (
            "VS alone loses features (share of no_lines frames)",
            "loses them",
            f"{_n(ws['vs']['no_lines_share'])}; eq. 6 as printed {_n(ws['vs_eq6']['no_lines_share'])}",
            f"{_holds(ws['vs']['no_lines_share'] > 0)}; eq. 6 as printed "
            f"{_holds(ws['claims']['eq6_vs_loses_lines'])}",
        ),
        (
            "VS + NMPC keeps z <= 4.5 m (max height, m)",
            "<= 4.5",
            f"{_n(ws['vs_nmpc']['max_z'])}; eq. 6 as printed {_n(ws['vs_nmpc_eq6']['max_z'])}",
            f"{_holds(ws['claims']['vs_nmpc_within_bound'])}; eq. 6 as printed "
            f"{_holds(ws['vs_nmpc_eq6']['max_z'] <= ws['paper']['z_max_bound_m'])}",
        ),
        (
            "VS + NMPC keeps tracking (share of no_lines frames)",
            "tracks",
            f"{_n(ws['vs_nmpc']['no_lines_share'])}; eq. 6 as printed "
            f"{_n(ws['vs_nmpc_eq6']['no_lines_share'])}",
            f"{_holds(ws['claims']['vs_nmpc_keeps_lines'])}; eq. 6 as printed "
            f"{_holds(not ws['claims']['eq6_vs_nmpc_loses_lines'])}",
        ),
        (
            f"{e['flights']} VS + NMPC flights: final max abs r~",
            "< 0.18 (real flights)",
            _n(e["final_abs_r_max"]),
            _holds(_lt(e["final_abs_r_max"], 0.18)),
        ),
        (
            f"{e['flights']} VS + NMPC flights: final max abs theta~ (rad)",
            "< 0.05 (real flights)",
            _n(e["final_abs_theta_max"]),
            _holds(_lt(e["final_abs_theta_max"], 0.05)),
        ),
        (
            f"{e['flights']} VS + NMPC flights: final max abs vx~ (m/s)",
            "vx -> vx_d",
            _n(e["final_abs_vx_max"]),
            "-",
        ),
    ]
    f = r.get("eight_flights_field")
    if f is not None:
        rows += [
            (
                f"the {f['flights']} flights in field conditions: final max abs {label}",
                f"< {bound:g} (real flights)",
                _n(f[key]) + (f" ({len(f['lost_array'])} lost the array)" if f["lost_array"] else ""),
                _holds(_lt(f[key], bound) and not f["lost_array"]),
            )
            for label, key, bound in (
                ("r~", "final_abs_r_max", 0.18),
                ("theta~ (rad)", "final_abs_theta_max", 0.05),
            )
        ]
    paper_rt = rt["paper"]
    for key, label in (
        ("extract", "feature extraction"),
        ("servo", "visual servoing"),
        ("nmpc", "NMPC"),
        ("total", "total"),
    ):
        rows.append((f"run time per frame, {label} (ms)", _n(paper_rt[key]), _n(rt[key]), "-"))
    return rows


def _table(header: tuple[str, ...], rows: Sequence[tuple[str, ...]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines


def _input_cost_section(ic: Mapping[str, Any]) -> list[str]:
    rows: list[tuple[str, ...]] = []
    for cost, entry in ic.items():
        if not isinstance(entry, dict):
            continue
        plants = {"nominal": entry, **entry.get("plant", {})}
        for plant, v in plants.items():
            rows.append(
                (
                    cost,
                    plant,
                    _n(v["settled_vx"]),
                    _n(v["settling_r_s"]),
                    _n(v["settling_theta_s"]),
                    _n(v["max_abs_u"]),
                    _n(v["max_abs_du"]),
                )
            )
    return [
        "## Beyond the paper: the NMPC's input cost",
        "",
        "`nmpc.input_cost` (DESIGN step 7) with `vx_max` 1 m/s, from the W-selection start; each "
        "cost also against a plant whose X10 (forward damping) is scaled by 0.8 and 1.25 while the "
        "NMPC keeps the nominal model (`flight.dynamics_scale`). DESIGN: `absolute` (the paper's "
        "printed cost) settles the forward speed at about 0.43 of the command.",
        "",
        *_table(
            (
                "input cost",
                "plant",
                "settled u (m/s)",
                "r~ settles (s)",
                "theta~ settles (s)",
                "max abs u",
                "max abs du",
            ),
            rows,
        ),
        "",
    ]


def _lost(value: Any) -> str:
    """A final-window value, or ``lost`` for a flight without a valid frame there."""
    return "lost" if value is None or (isinstance(value, float) and not math.isfinite(value)) else _n(value)


def _span(q: Mapping[str, Any], key: str) -> str:
    """``lo-hi`` of ``key`` over the flights and sides of a filter summary's ``per_flight``."""
    vals = [v[side][key] for v in q.get("per_flight", {}).values() for side in ("left", "right")]
    vals = [x for x in vals if isinstance(x, float) and math.isfinite(x)]
    return f"{_n(min(vals))}-{_n(max(vals))}" if vals else "-"


def _field_section(f: Mapping[str, Any] | None) -> list[str]:
    """The eight flights under field conditions, and what the Kalman filter does there."""
    if f is None:
        return []
    c, q = f["conditions"], f["filter"]
    return [
        "## Eight flights in field conditions",
        "",
        f"The same flights in wind {c['wind_mps']} m/s with {c['turbulence']} Dryden turbulence "
        f"(MIL-HDBK-1797, low altitude) and a camera latency of {c['camera_latency_s'] * 1000:g} ms: "
        f"final max abs r~ {_n(f['final_abs_r_max'])} (real flights < 0.18), theta~ "
        f"{_n(f['final_abs_theta_max'])} rad (< 0.05), vx~ {_n(f['final_abs_vx_max'])} m/s over the "
        f"flights that kept the array; lost it (no valid frame in the final window): "
        f"{', '.join(f['lost_array']) or 'none'}.",
        "",
        *_table(
            ("flight", "final max abs r~", "final max abs theta~", "final max abs vx~", "no_lines share"),
            [
                (
                    n,
                    _lost(v["final_abs_r_max"]),
                    _lost(v["final_abs_theta_max"]),
                    _n(v["final_abs_vx_max"]),
                    _n(v["no_lines_share"]),
                )
                for n, v in f["per_flight"].items()
            ],
        ),
        "",
        "The Kalman filter against the true edges, over flights and sides: mean jitter of the raw and "
        "filtered edges, and the mean (median) of the per-flight ratios filtered / raw. The median is "
        "the typical flight; the means are dominated by any flight that loses and regains the array "
        f"(per flight and side the raw jitter in the field spans {_span(q, 'raw_jitter_px')} px). "
        "Wind moves the image, and the truth with it: the extraction's own error barely grows, so "
        "the filter, tuned to smooth that error, has about as little to remove as on the clean simulator.",
        "",
        *_table(
            (
                "conditions",
                "raw jitter (px)",
                "filtered jitter (px)",
                "jitter ratio (median)",
                "rms ratio (median)",
            ),
            [
                (
                    name,
                    _n(v["raw_jitter_px"]),
                    _n(v["filtered_jitter_px"]),
                    f"{_n(v['jitter_ratio'])} ({_n(v['jitter_ratio_median'])})",
                    f"{_n(v['rms_ratio'])} ({_n(v['rms_ratio_median'])})",
                )
                for name, v in (("clean simulator", q["clean"]), ("field conditions", q))
            ],
        ),
        "",
    ]


def document(r: Mapping[str, Any], figures: Mapping[str, str]) -> str:
    """The whole page (Markdown)."""
    meta = r["meta"]
    w, ws, e, rt = r["w_selection"], r["workspace"], r["eight_flights"], r["runtime_ms"]
    bands = meta["settling_bands"]
    mode = "quick (shortened flights, for the tests)" if meta["quick"] else "full"
    lines = [
        "# Reproduction of the paper's experiments",
        "",
        "<!-- Written by `pvreplay reproduce` (`make reproduce`) from results.json; do not edit by hand. -->",
        "",
        f"pvreplay {meta['pvreplay_version']}, {mode} run: {meta['flights']} closed-loop flights of the "
        f"simulator at {meta['fps']} fps{_rate_note(meta['fps'])}, "
        f"{meta.get('wall_s', '?')} s wall time on {meta['workers']} worker process(es). Every number "
        "below is in `results.json`.",
        "",
        "## Claim by claim",
        "",
        *_table(("claim", "paper", "pvreplay", "holds"), claims(r)),
        "",
        "The paper's eight-flight bounds are from real flights; a simulated flight has neither "
        "wind nor the unmodelled dynamics the paper blames for them, so smaller values are expected. "
        "Run times are this machine's (a shared x86 CPU), the paper's a Jetson Orin NX.",
        "",
        *(readings_section(r, claims, _table) if "authors" in r else []),
        "## Definitions",
        "",
        f"- settling time: {meta['definitions']['settling_s']}; bands |r~| <= {bands['r']:g} "
        f"(r~ = r / r_max, r_max = 320 px), |theta~| <= {bands['theta']:g} rad, "
        f"|vx_max - u| <= {bands['vx']:g} m/s; the error vector's time is the later of r~ and theta~.",
        f"- vx~: {meta['definitions']['vx_tilde']}.",
        f"- final window: the last {meta['final_window_s']:g} s of each flight.",
        f"- max height: {meta['definitions']['max_z']}.",
        f"- lost features: {meta['definitions']['no_lines_share']}.",
        "",
        "## W selection (paper Fig. 5)",
        "",
        "Start 0.5 m beside the centre line, turned 10 deg, at 3 m; `vx_max` 1 m/s, `eta_zd` 3 m. "
        "The UAV cannot roll or pitch on command, so the share of the servo command that `W = I` "
        "puts on wx, wy is lost and the error decays slowly.",
        "",
        *_table(
            (
                "controller",
                "W",
                "r~ settles (s)",
                "theta~ (s)",
                "vx (s)",
                "all (s)",
                "peak wx",
                "peak wy",
                "settled u",
            ),
            [
                (
                    label,
                    wname,
                    _n(part["settling_s_per_signal"][wname]["r"]),
                    _n(part["settling_s_per_signal"][wname]["theta"]),
                    _n(part["settling_s_per_signal"][wname]["vx"]),
                    _n(part["settling_s"][wname]),
                    _n(part["peak_abs_wx"][wname]),
                    _n(part["peak_abs_wy"][wname]),
                    _n(part["settled_vx"][wname]),
                )
                for label, part in (("VS + NMPC", w), ("VS alone", w["vs_alone"]))
                for wname in ("W_identity", "W_paper")
            ],
        ),
        "",
        "Under VS alone the UAV is flown by the servo's velocity directly, and the authors' model "
        "(`u = nu_ref / X10` at steady state, X10 = 0.594) flies faster than commanded, so vx never "
        "settles to `vx_max` without the NMPC's dynamic compensation.",
        "",
        "## Workspace (paper Fig. 6)",
        "",
        "`eta_zd` 5 m, above the NMPC's 4.5 m bound (Table 2), `vx_max` 1 m/s; start 0.3 m aside, 5 deg.",
        "",
        "At the bound the NMPC does not fly the climb the servo still asks for. Eq. 6, derived for "
        "perfect tracking, pairs that climb with the lateral command that holds r against it (climbing "
        "shrinks the image towards the principal point), and without the climb that command drives the "
        "array out of the image. pvreplay realises the servo's task for the vertical speed the odometry "
        "measures (`servo.vz_feedback = measured`; the pipeline's default `none` is eq. 6 as printed) "
        "and keeps "
        "eq. 6's vertical request for the NMPC to bound. The same happens to VS alone during its climb, "
        "clipped to the 2 m/s input bound: with eq. 6 as printed it loses the array (the paper's VS "
        "alone lost its features too), with the measured vertical speed the simulated camera keeps "
        "the array in view at the height VS alone reaches.",
        "",
        *_table(
            ("controller", "max height (m)", "no_lines share", "final max abs r~", "final max abs theta~"),
            [
                (
                    label,
                    _n(ws[key]["max_z"]),
                    _n(ws[key]["no_lines_share"]),
                    _n(ws[key]["final_abs_r_max"]),
                    _n(ws[key]["final_abs_theta_max"]),
                )
                for label, key in (
                    ("VS alone", "vs"),
                    ("VS + NMPC", "vs_nmpc"),
                    ("VS alone, eq. 6 as printed", "vs_eq6"),
                    ("VS + NMPC, eq. 6 as printed", "vs_nmpc_eq6"),
                )
            ],
        ),
        "",
        "## Eight flights (paper Fig. 9)",
        "",
        f"VS + NMPC, `vx_max` 0.5 m/s, `eta_zd` 3 m, `K = diag(300, 0.8)`; each flight's `frames.csv` is in "
        f"`{Path(e['report']['folder']).parent.name}/<n>/` and the figure is `pvreplay report` over them.",
        "",
        *_table(
            (
                "flight",
                "lateral (m)",
                "yaw (deg)",
                "height (m)",
                "final max abs r~",
                "final max abs theta~",
                "final max abs vx~",
            ),
            [
                (
                    name,
                    _n(start["lateral_m"]),
                    _n(start["yaw_deg"]),
                    _n(start["height_m"]),
                    _n(v["final_abs_r_max"]),
                    _n(v["final_abs_theta_max"]),
                    _n(v["final_abs_vx_max"]),
                )
                for (name, v), start in zip(e["per_flight"].items(), e["starts"], strict=True)
            ],
        ),
        "",
        *_field_section(r.get("eight_flights_field")),
        "## Run time (paper Table 3)",
        "",
        *_table(
            ("stage", "paper, Jetson Orin NX (ms)", "pvreplay, this machine (ms)"),
            [
                ("feature extraction (extractor + Kalman)", _n(rt["paper"]["extract"]), _n(rt["extract"])),
                ("visual servoing", _n(rt["paper"]["servo"]), _n(rt["servo"])),
                ("NMPC", _n(rt["paper"]["nmpc"]), _n(rt["nmpc"])),
                ("total", _n(rt["paper"]["total"]), _n(rt["total"])),
            ],
        ),
        "",
        f"Means over {rt['frames']} frames of all flights; the flights ran {meta['workers']} at a time.",
        "",
    ]
    if "input_cost" in r:
        lines += _input_cost_section(r["input_cost"])
    lines += ["## Figures", ""]
    captions = {
        "w_selection": "W selection: errors, speed error and commanded roll/pitch rates",
        "workspace": "Workspace: height over the array and r~ with eta_zd = 5 m",
        "eight_flights": "Eight flights: each flight (left) and the per-time mean +- std of |x| (right)",
        "input_cost": "Input costs: forward speed and r~, nominal and X10-scaled plants",
    }
    for key, rel in figures.items():
        lines += [f"![{captions.get(key, key)}]({rel})", ""]
    return "\n".join(lines)


def write_document(path: Path, results: Mapping[str, Any], figures: Mapping[str, str]) -> Path:
    """Write ``document(results, figures)`` to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(document(results, figures), encoding="utf-8")
    return path
