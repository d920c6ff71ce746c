"""What ``pvreplay identify`` prints of its result: the files written, each line model's fit
against persistence, its Kalman noise and the dynamics' free-run error."""

from __future__ import annotations

from typing import Any


def format_result(result: Any) -> str:
    """The short summary ``pvreplay identify`` prints of an ``IdentifyResult``."""
    r = result.report
    lines = [f"wrote {result.report_path}"]
    lines += [f"wrote {p}" for p in result.models.values()]
    if result.plots:
        lines.append(f"plots in {result.out_dir / 'plots'} ({len(result.plots)})")
    for name, s in r.get("lines", {}).items():
        h = s["validation"]["horizon"]
        one, multi = s["validation"]["one_step"], s["validation"][f"h{h}"]
        lines.append(
            f"{name}: dt {s['dt'] * 1e3:.1f} ms, {s['train']['pairs']} training pairs, "
            f"max |eig(A)| {max(s['eigenvalue_abs']):.4f}"
        )
        for label, sc in (("1-step", one), (f"{h}-step", multi)):
            verdict = "beats" if sc["beats_persistence"] else "does NOT beat"
            lines.append(
                f"  {label} NRMSE {sc['nrmse_total']:.3f} vs persistence "
                f"{sc['persistence_nrmse_total']:.3f}: {verdict} persistence"
            )
        noise = s.get("noise")
        if noise and "error" not in noise:
            q, r, k = noise["Q_std"], noise["R_std"], noise["steady_gain_diag"]
            lines.append(
                f"  Kalman noise x0: Q std {q['x0']:.3g} px, R std {r['x0']:.3g} px, "
                f"steady gain {k['x0']:.3f}"
            )
            for side, fq in (noise.get("filter_quality") or {}).items():
                lines.append(
                    f"  filter vs truth ({side}, validation): jitter ratio {fq['jitter_ratio']:.3f}, "
                    f"rms ratio {fq['rms_ratio']:.3f}"
                )
    d = r.get("dynamics")
    if d:
        v = d["validation"]["nrmse_total"]
        lines.append(
            f"dynamics: identified {', '.join(d['identified'])}; fixed {len(d['fixed'])}; "
            f"free-run NRMSE {v['fitted']:.3f} (authors' parameters {v['authors']:.3f})"
        )
    if result.model_copy is not None:
        lines.append(f"copied the model to {result.model_copy}")
    return "\n".join(lines)
