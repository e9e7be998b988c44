"""The diagnosis as JSON (CONTRACT.md keys), a plain-text summary and an HTML report.

Findings (:class:`~.diagnose.Diagnosis`) -> report (dicts, text) -> rendering (HTML with
matplotlib figures as PNG files beside it). Plot functions take ``ax=`` and return it.
"""
from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from . import residuals as rs
from .diagnose import Diagnosis


def _r(x: float, n: int = 5) -> float:
    return float(round(float(x), n)) if np.isfinite(x) else float('nan')


def ranking(d: Diagnosis) -> list[dict[str, Any]]:
    out = []
    for f in d.fits:
        out.append({
            'effect': f.effect, 'params': {k: _r(v, 6) for k, v in f.params.items()},
            'ci90': {k: [_r(a, 6), _r(b, 6)] for k, (a, b) in f.ci90.items()},
            'fit_rms_before': _r(f.fit_chi2.rms_before),
            'fit_rms_after': _r(f.fit_chi2.rms_after),
            'holdout_rms_before': _r(f.hold_chi2.rms_before),
            'holdout_rms_after': _r(f.hold_chi2.rms_after),
            'holdout_shrink': _r(f.hold_chi2.shrink, 4), 'fit_shrink': _r(f.fit_chi2.shrink, 4),
            'holdout_chi2_decrease': _r(f.delta_hold, 2), 'holdout_z': _r(f.z_hold, 2),
            'qaic': _r(f.qaic, 2), 'homogeneity_p': float(f'{f.homogeneity_p:.3g}'),
            'stochastic': f.stochastic, 'screened_out': f.screened_out,
            'simulations': f.sims,
            'rms_by_signal': {s: {k: _r(v, 6) for k, v in m.items()}
                              for s, m in f.rms_by_signal.items()},
        })
    return out


def to_json(d: Diagnosis) -> dict[str, Any]:
    return {
        'where': d.where,
        'ranking': ranking(d),
        'verdict': d.verdict.to_json(),
        'gap_excess_power': _r(d.gap_excess, 4),
        'rms_units': 'fit_rms_* and holdout_rms_* are RMS of the whitened residual (1 = the '
                     'noise floor); holdout_shrink = 1 - (RMS beyond the floor after) / '
                     '(RMS beyond the floor before); rms_by_signal in SI units',
        'calibration_baseline': d.calibration,
        'nominal_check': d.nominal_check,
        'runs': {'fit': [i.__dict__ for i in d.fit_info],
                 'holdout': [i.__dict__ for i in d.hold_info]},
        'simulations': d.sims,
        'timings_s': {k: _r(v, 2) for k, v in d.timings.items()},
        # the floor's sensor levels, estimated from the runs, beside the vehicle file's
        'noise': d.data.noise.to_json() if d.data is not None else None,
    }


def summary(d: Diagnosis) -> str:
    v = d.verdict
    lines = [f'gap diagnosis: {len(d.fit_info)} fit run(s), {len(d.hold_info)} held-out run(s)']
    w = d.where
    lines.append(f'where: residual power {w["ratio"]:.2f} x the floor '
                 f'({"beyond" if w["beyond_noise"] else "within"} the noise)')
    top = sorted(w['by_signal'].items(), key=lambda kv: -kv[1]['ratio'])[:4]
    lines.append('  by signal: ' + ', '.join(f'{s} {m["ratio"]:.2f}' for s, m in top))
    lines.append('  by phase:  ' + ', '.join(f'{p} {m["ratio"]:.2f}'
                                             for p, m in w['by_phase'].items()))
    lines.append('  by band:   ' + ', '.join(f'{b} {m["ratio"]:.2f}'
                                             for b, m in w['by_band'].items()))
    if 'cells' in w:
        c = w['cells']
        lines.append(f'  band x phase: {c["beyond"]} of {c["tests"]} cells beyond the floor '
                     f'(Holm, family-wise {c["alpha_familywise"]:g})'
                     + ''.join(f'; {x["band"]} {x["phase"]} {x["signal"]} x{x["ratio"]:.2f}'
                               for x in c['cells_beyond'][:3]))
    if d.data is not None:
        ch = d.data.noise.channels
        shown = [k for k in ('chassis.accel_y', 'body.accel_z', 'chassis.gyro_x',
                             'potentiometer') if k in ch and ch[k].prior_sd > 0]
        lines.append('noise (estimated / vehicle file): ' + ', '.join(
            f'{k} x{ch[k].ratio:.2f}' + (f' ({ch[k].coherent_share:.0%} of its band was '
                                         'vibration)' if ch[k].coherent_share > 0
                                         and 'vibration' in ch[k].method else '')
            for k in shown) + f' ({next(iter(ch.values())).method.split(",")[0]})')
    lines.append('which (held-out chi^2 decrease, z, shrink of the RMS beyond the floor):')
    for f in d.fits[:5]:
        ps = ', '.join(f'{k}={val:.4g} [{f.ci90[k][0]:.3g}, {f.ci90[k][1]:.3g}]'
                       for k, val in f.params.items())
        lines.append(f'  {f.effect:24s} z {f.z_hold:7.1f}  shrink {f.hold_chi2.shrink:5.2f}  {ps}')
    lines.append(f'verdict: {v.effect}' + (f' (cannot be told apart from: '
                                           f'{", ".join(v.set)})' if v.set else '')
                 + f', confidence {v.confidence:.2f}')
    lines.append(f'  {v.reason}')
    for s in v.separating_run:
        lines.append(f'  to separate {s["pair"][0]} / {s["pair"][1]}: {s["run"]}')
    if d.calibration:
        lines.append(f'calibration only (no new effect): held-out shrink '
                     f'{d.calibration["holdout_shrink"]:.2f}')
    return '\n'.join(lines)


# ------------------------------------------------------------------------ rendering

def plot_roll(d: Diagnosis, ax: Any = None, run: int = 0) -> Any:
    import matplotlib.pyplot as plt
    ax = ax or plt.gca()
    blocks = d.data.hold if d.data else []
    if not blocks:
        return ax
    b = blocks[min(run, len(blocks) - 1)]
    t = np.arange(b.n) / b.rate_hz + rs.TRIM_S
    best = d.fits[0] if d.fits else None
    for s in ('roll_m_b1', 'roll_m_b2'):
        k = rs.SIGNALS.index(s)
        ax.plot(t, b.measured[:, k] - b.predicted[:, k], lw=0.8, label=f'{s} nominal')
        if best is not None and best.hold_pred and not best.stochastic:
            ax.plot(t, b.measured[:, k] - best.hold_pred[0][:, k], lw=0.8,
                    label=f'{s} + {best.effect}')
    ax.set_xlabel('t (s)')
    ax.set_ylabel('roll residual (rad)')
    ax.set_title(f'held-out run {b.name}')
    ax.legend(fontsize=7)
    return ax


def plot_bars(d: Diagnosis, key: str, ax: Any = None) -> Any:
    import matplotlib.pyplot as plt
    ax = ax or plt.gca()
    items = d.where[key]
    names = list(items)
    ax.bar(range(len(names)), [items[n]['ratio'] for n in names],
           color=['C3' if items[n]['beyond_noise'] else 'C0' for n in names])
    ax.axhline(1.0, color='k', lw=0.8)
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names, rotation=45, ha='right', fontsize=7)
    ax.set_ylabel('residual / floor power')
    ax.set_title(key.replace('_', ' '))
    return ax


def plot_ranking(d: Diagnosis, ax: Any = None) -> Any:
    import matplotlib.pyplot as plt
    ax = ax or plt.gca()
    names = [f.effect for f in d.fits]
    ax.barh(range(len(names)), [f.hold_chi2.shrink for f in d.fits])
    ax.set_yticks(range(len(names)))
    ax.set_yticklabels(names, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel('held-out shrink of the RMS beyond the floor')
    return ax


def _png(fig: Any) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=90, bbox_inches='tight')
    return base64.b64encode(buf.getvalue()).decode()


def write_html(d: Diagnosis, directory: str | Path) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    figs = []
    for title, fn in (('Roll residual, held-out run', lambda ax: plot_roll(d, ax)),
                      ('By signal', lambda ax: plot_bars(d, 'by_signal', ax)),
                      ('By phase', lambda ax: plot_bars(d, 'by_phase', ax)),
                      ('By band', lambda ax: plot_bars(d, 'by_band', ax)),
                      ('Candidates', lambda ax: plot_ranking(d, ax))):
        fig, ax = plt.subplots(figsize=(6.5, 3.2))
        fn(ax)
        name = title.lower().replace(' ', '_').replace(',', '') + '.png'
        fig.savefig(out / name, dpi=90, bbox_inches='tight')
        figs.append((title, _png(fig)))
        plt.close(fig)
    body = [f'<h1>Sim-to-real gap diagnosis</h1><pre>{html.escape(summary(d))}</pre>']
    for title, b64 in figs:
        body.append(f'<h2>{html.escape(title)}</h2><img src="data:image/png;base64,{b64}">')
    body.append('<h2>JSON</h2><pre>' + html.escape(json.dumps(to_json(d), indent=1)) + '</pre>')
    page = out / 'index.html'
    page.write_text('<!doctype html><html><head><meta charset="utf-8"><title>ntv gap</title>'
                    '</head><body>' + '\n'.join(body) + '</body></html>\n')
    return page
