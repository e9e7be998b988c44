"""The diagnosis as JSON (CONTRACT.md keys), a plain-text summary and an HTML report.

Findings (:class:`~.diagnose.Diagnosis`) -> report (dicts, text, :class:`Stage`) ->
rendering (one HTML file, its matplotlib figures embedded as base64 PNG, so that it opens
from disk alone). Plot functions take ``ax=`` and return it.

The HTML report, as a person reads it: the verdict and each effect named (parameters,
90 % intervals, the held-out shrink it adds); where the residual lies beyond the floor
(signal x band x phase, nominal and after the effects); the held-out residual over time;
the waterfall of the residual beyond the floor; the candidates' ranking; the plain text
and the JSON.
"""
from __future__ import annotations

import base64
from dataclasses import dataclass
import html
import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ntv_sim import effects as fx

from . import residuals as rs
from .diagnose import Diagnosis


def _r(x: float, n: int = 5) -> float:
    return float(round(float(x), n)) if np.isfinite(x) else float('nan')


def _sig(x: float) -> float:
    """Six significant digits: a parameter keeps its precision at any scale (six
    decimals wrote a road's Gd of 1.4e-8 m^3 as 0.0)."""
    return float(f'{float(x):.6g}') if np.isfinite(x) else float('nan')


def ranking(d: Diagnosis) -> list[dict[str, Any]]:
    out = []
    for f in d.fits:
        out.append({
            'effect': f.effect, 'params': {k: _sig(v) for k, v in f.params.items()},
            'ci90': {k: [_sig(a), _sig(b)] for k, (a, b) in f.ci90.items()},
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


# --------------------------------------------------------------- report (as data)

def verdict_effects(d: Diagnosis) -> list[dict[str, Any]]:
    """The effects the verdict names, largest first, each {effect, params, ci90,
    added_holdout_shrink, set} (CONTRACT.md ``verdict.effects``); empty for ``none`` and
    ``unexplained``."""
    return [dict(e) for e in d.verdict.effects]


def beyond_floor(chi2: float, bins: int) -> float:
    """RMS of the whitened residual beyond the floor, in floor RMS: sqrt(chi^2 / bins - 1),
    0 within it (``candidates.excess_shrink`` is one minus the ratio of two of these)."""
    return float(np.sqrt(max(chi2 / bins - 1.0, 0.0)))


@dataclass(frozen=True)
class Stage:
    """The model after nominal and after each named effect in turn: the held-out RMS
    beyond the floor, the band x phase cell tests and the held-out predictions (None: a
    random effect, which predicts a spectrum and no waveform, or not computed)."""

    label: str
    rms_beyond: float
    cells: dict[str, Any] | None
    hold_pred: list[rs.Array] | None
    # a random effect: one realisation of its fitted response per held-out run
    hold_realisation: list[rs.Array] | None = None


def stages(d: Diagnosis) -> list[Stage]:
    """Nominal, then after effect 1, 2, ... of :func:`verdict_effects`. The held-out RMS
    beyond the floor falls by each effect's added shrink (shrinks of the excess RMS add:
    level_k = level_0 (1 - the sum of the first k added shrinks)); the cells after effect
    k are ``Diagnosis.cells_after[k]``; predictions exist for the first effect alone (its
    fit), a deterministic one."""
    if not d.fits:
        return []
    h = d.fits[0].hold_chi2
    level0 = beyond_floor(h.before, h.bins)
    out = [Stage('nominal', level0, d.where.get('cells'),
                 [b.predicted for b in d.data.hold] if d.data is not None else None)]
    after = d.cells_after or []
    nf = len(d.data.fit) if d.data is not None else 0
    total = 0.0
    for k, e in enumerate(verdict_effects(d)):
        total += float(e['added_holdout_shrink'])
        fit = next((f for f in d.fits if f.effect == e['effect']), None)
        first = fit is not None and k == 0
        pred = fit.hold_pred if first and fit is not None and not fit.stochastic else None
        real = (d.realisation[nf:] if first and fit is not None and fit.stochastic
                and d.realisation else None)
        out.append(Stage(f'+ {e["effect"]}', level0 * max(1.0 - total, 0.0),
                         after[k] if k < len(after) else None, pred, real))
    return out


BAND_NAMES = tuple(f'{lo:g}-{hi:g}_hz' if np.isfinite(hi) else f'>{lo:g}_hz'
                   for lo, hi in rs.BANDS_HZ)          # as residuals.cell_tests names them
CELL_ROWS = ('all',) + rs.SIGNALS


def cell_grid(cells: dict[str, Any]) -> tuple[rs.Array, npt.NDArray[np.bool_]]:
    """The cell tests (``residuals.cell_tests``) as grids, rows ``CELL_ROWS`` (the signals
    pooled, then each), columns band-major (``BAND_NAMES`` x ``residuals.PHASES``): the
    cell's residual power over the floor's (NaN: no test, the phase too short in every
    run) and whether it is beyond the floor (Holm)."""
    ratio = np.full((len(CELL_ROWS), len(BAND_NAMES) * len(rs.PHASES)), np.nan)
    beyond = np.zeros(ratio.shape, dtype=bool)
    for c in list(cells.get('cells', [])) + list(cells.get('cells_per_signal', [])):
        i = CELL_ROWS.index(c['signal'])
        j = BAND_NAMES.index(c['band']) * len(rs.PHASES) + rs.PHASES.index(c['phase'])
        ratio[i, j] = c['ratio']
        beyond[i, j] = bool(c['beyond_noise'])
    return ratio, beyond


# ------------------------------------------------------------------------ rendering

def _unit(signal: str) -> str:
    return rs.SIGNAL_UNITS[signal.split('_')[0]]


def plot_cells(cells: dict[str, Any], ax: Any = None, vmax: float | None = None,
               title: str = '') -> Any:
    """Heat map of the signal x band x phase cells: the cell's power over the floor's on a
    log scale from 1 (at the floor or below: white); a circle on each cell beyond the
    floor (Holm; the line's gid is ``beyond``), grey where there is no test."""
    from matplotlib.colors import LogNorm
    import matplotlib.pyplot as plt
    ax = ax or plt.gca()
    ratio, beyond = cell_grid(cells)
    finite = ratio[np.isfinite(ratio)]
    top = vmax or max(float(finite.max()) if finite.size else 2.0, 2.0)
    shown = np.ma.masked_invalid(np.clip(ratio, 1.0, top))
    ax.set_facecolor('0.8')
    im = ax.imshow(shown, aspect='auto', cmap='magma_r', norm=LogNorm(1.0, top),
                   interpolation='nearest')
    ii, jj = np.nonzero(beyond)
    ax.plot(jj, ii, 'o', ms=4, mfc='none', mec='tab:cyan', mew=1.3, ls='none', gid='beyond')
    npz = len(rs.PHASES)
    for b in range(1, len(BAND_NAMES)):
        ax.axvline(b * npz - 0.5, color='k', lw=1.5)
    ax.axhline(0.5, color='k', lw=1.5)
    ax.set_xticks(range(len(BAND_NAMES) * npz))
    ax.set_xticklabels([p.replace('_', ' ') for _ in BAND_NAMES for p in rs.PHASES],
                       rotation=90, fontsize=7)
    for b, name in enumerate(BAND_NAMES):
        ax.text((b + 0.5) * npz - 0.5, -0.7, name.replace('_hz', ' Hz'), ha='center',
                va='bottom', fontsize=8, fontweight='bold')
    ax.set_yticks(range(len(CELL_ROWS)))
    ax.set_yticklabels(['all signals'] + list(rs.SIGNALS), fontsize=8)
    ax.set_title(f'{title}: {int(beyond.sum())} of {int(np.isfinite(ratio).sum())} cells '
                 'beyond the floor (circled)', fontsize=10, pad=18)
    ax.figure.colorbar(im, ax=ax, pad=0.01, label='cell power / floor power')
    return ax


def plot_residual(block: rs.Block, signal: str, ax: Any = None,
                  predicted: rs.Array | None = None, label: str = 'with the effects',
                  realisation: rs.Array | None = None) -> Any:
    """One signal's held-out residual (measured - predicted) over time, nominal and, with
    ``predicted``, with the effects, over +-1 sd of the floor (its mean variance per
    bin); a random effect, which predicts no waveform, as one ``realisation`` of its
    fitted response beside the nominal residual."""
    import matplotlib.pyplot as plt
    ax = ax or plt.gca()
    j = rs.SIGNALS.index(signal)
    t = np.arange(block.n) / block.rate_hz + rs.TRIM_S
    sd = float(np.sqrt(block.floor_var[1:, j].mean()))
    ax.axhspan(-sd, sd, color='0.85', lw=0, label='floor, +-1 sd')
    ax.plot(t, block.measured[:, j] - block.predicted[:, j], lw=0.6, color='C3',
            label='nominal')
    if predicted is not None:
        ax.plot(t, block.measured[:, j] - predicted[:, j], lw=0.6, color='C0', label=label)
    if realisation is not None:
        ax.plot(t, realisation[:, j], lw=0.6, color='C0', alpha=0.8, label=label)
    ax.set_ylabel(f'{signal}\n({_unit(signal)})', fontsize=7)
    ax.tick_params(labelsize=7)
    return ax


def plot_waterfall(steps: list[Stage], ax: Any = None) -> Any:
    """The held-out RMS beyond the floor as a waterfall: nominal as a bar (the first
    patch), each effect as the drop it brings, what remains as a bar."""
    import matplotlib.pyplot as plt
    ax = ax or plt.gca()
    if not steps:
        return ax
    levels = [s.rms_beyond for s in steps]
    n = len(steps)
    ax.bar(0, levels[0], color='C3', width=0.6)
    ax.text(0, levels[0], f'{levels[0]:.3g}', ha='center', va='bottom', fontsize=8)
    for k in range(1, n):
        drop = levels[k - 1] - levels[k]
        # an effect that adds residual (a negative shrink) rises, in orange
        ax.bar(k, drop, bottom=levels[k], color='C2' if drop >= 0 else 'C1', width=0.6)
        ax.text(k, max(levels[k - 1], levels[k]), f'{-drop:+.3g}', ha='center', va='bottom',
                fontsize=8)
        ax.plot([k - 1.3, k + 0.3], [levels[k - 1]] * 2, color='k', lw=0.6)
    ax.bar(n, levels[-1], color='C0', width=0.6)
    ax.text(n, levels[-1], f'{levels[-1]:.3g}', ha='center', va='bottom', fontsize=8)
    if n > 1:
        ax.plot([n - 1.3, n + 0.3], [levels[-1]] * 2, color='k', lw=0.6)
    ax.set_xticks(range(n + 1))
    ax.set_xticklabels(['nominal'] + [s.label for s in steps[1:]] + ['remaining'], fontsize=8)
    ax.set_ylabel("held-out RMS beyond the floor\n(whitened: the floor's RMS is 1)",
                  fontsize=8)
    ax.set_ylim(0, 1.12 * max(levels + [1e-12]))
    return ax


def _png(fig: Any) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=90, bbox_inches='tight')
    return base64.b64encode(buf.getvalue()).decode()


def _fig_cells(steps: list[Stage]) -> Any:
    import matplotlib.pyplot as plt
    shown = [s for s in steps if s.cells is not None and s.cells.get('cells')]
    grids = [cell_grid(s.cells)[0] for s in shown if s.cells is not None]
    top = max([2.0] + [float(np.nanmax(g)) for g in grids if np.isfinite(g).any()])
    fig, axs = plt.subplots(len(shown), 1, figsize=(12, 4.8 * len(shown)), squeeze=False)
    for s, ax in zip(shown, axs[:, 0]):
        plot_cells(s.cells or {}, ax, vmax=top,
                   title='nominal model' if s.label == 'nominal' else f'after {s.label[2:]}')
    fig.tight_layout(h_pad=1.5)
    return fig


def _fig_residuals(d: Diagnosis, steps: list[Stage]) -> Any:
    import matplotlib.pyplot as plt
    blocks = d.data.hold[:3] if d.data is not None else []
    last = next((s for s in reversed(steps[1:])
                 if s.hold_pred is not None or s.hold_realisation is not None), None)
    ncol = max(len(blocks), 1)
    fig, axs = plt.subplots(len(rs.SIGNALS), ncol, sharex='col', squeeze=False,
                            figsize=(6.2 * ncol, 1.2 * len(rs.SIGNALS)))
    for c, b in enumerate(blocks):
        pred = last.hold_pred[c] if last is not None and last.hold_pred is not None else None
        real = (last.hold_realisation[c] if last is not None
                and last.hold_realisation is not None else None)
        label = ('' if last is None else f'a realisation of the fitted {last.label[2:]}'
                 if real is not None else f'with {last.label[2:]}')
        for r, sig in enumerate(rs.SIGNALS):
            plot_residual(b, sig, axs[r, c], pred, label, real)
        axs[0, c].set_title(f'held-out run {b.name}', fontsize=9)
        axs[-1, c].set_xlabel('t (s)', fontsize=8)
    axs[0, -1].legend(fontsize=7, loc='lower right', ncol=3, framealpha=0.9)
    fig.align_ylabels(axs[:, 0])
    fig.tight_layout(h_pad=0.15)
    return fig


def _fig_waterfall(steps: list[Stage]) -> Any:
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(2.4 + 1.5 * len(steps), 3.4))
    plot_waterfall(steps, ax)
    fig.tight_layout()
    return fig


def _e(x: Any) -> str:
    return html.escape(str(x))


def _num(x: float, fmt: str = '.3g') -> str:
    return format(float(x), fmt) if np.isfinite(x) else '-'


def _param_unit(effect: str, name: str) -> str:
    units = {p.name: p.unit for p in fx.LIBRARY[effect].params} if effect in fx.LIBRARY else {}
    return units.get(name, '')


def _random(d: Diagnosis, effect: str) -> bool:
    return any(f.effect == effect and f.stochastic for f in d.fits)


def _summary_html(d: Diagnosis) -> str:
    v = d.verdict
    effects = verdict_effects(d)
    w = d.where
    c = w.get('cells', {})
    head = {'none': 'none: no gap beyond the noise floor',
            'unexplained': 'unexplained: a gap that no candidate explains'}.get(
        v.effect, ' + '.join(e['effect'] for e in effects))
    others = [s for s in v.set if s != v.effect]
    out = [f'<p class="verdict">Verdict: <b>{_e(head)}</b>, confidence {v.confidence:.2f}'
           + (f'; these data cannot tell it from <b>{_e(", ".join(others))}</b>' if others
              else ('; no other candidate explains the runs as well' if effects else ''))
           + '</p>', f'<p>{_e(v.reason)}</p>']
    if v.partial and not effects:
        out.append(f'<p>The best candidate, not named: {_e(v.partial)}.</p>')
    out.append(f'<p>Residual power {w["ratio"]:.3g} x the floor over all runs '
               f'({"beyond" if w["beyond_noise"] else "within"} the noise); '
               f'{c.get("beyond", 0)} of {c.get("tests", 0)} band x phase cells beyond the '
               f'floor; {len(d.fit_info)} fit run(s), {len(d.hold_info)} held-out '
               'run(s).</p>')
    if effects:
        rows = []
        for k, e in enumerate(effects):
            names = list(e['params'])
            span = f' rowspan="{max(len(names), 1)}"'
            lead = (f'<td{span}>{k + 1}. <b>{_e(e["effect"])}</b>'
                    + (' (random)' if _random(d, e['effect']) else '')
                    + (f'<br><small>or {_e(", ".join(e["set"]))}</small>' if e.get('set')
                       else '') + '</td>')
            tail = f'<td{span} class="n">{float(e["added_holdout_shrink"]):.2f}</td>'
            for i, name in enumerate(names):
                lo, hi = e['ci90'].get(name, [np.nan, np.nan])
                rows.append('<tr>' + (lead if i == 0 else '') + f'<td>{_e(name)}</td>'
                            f'<td class="n">{_num(e["params"][name], ".4g")}</td>'
                            f'<td class="n">[{_num(lo)}, {_num(hi)}]</td>'
                            f'<td>{_e(_param_unit(e["effect"], name))}</td>'
                            + (tail if i == 0 else '') + '</tr>')
        out.append('<table class="effects"><tr><th>effect</th><th>parameter</th>'
                   '<th>estimate</th><th>90 % interval</th><th>unit</th>'
                   '<th>held-out shrink it adds</th></tr>' + ''.join(rows) + '</table>')
    for s in v.separating_run:
        out.append(f'<p>To separate {_e(s["pair"][0])} / {_e(s["pair"][1])}: '
                   f'{_e(s["run"])}</p>')
    return '\n'.join(out)


def _candidates_html(d: Diagnosis) -> str:
    named = {e['effect'] for e in verdict_effects(d)}
    in_set = set(d.verdict.set) - named
    rows = []
    for k, r in enumerate(ranking(d)):
        ps = '<br>'.join(f'{_e(n)} = {_num(val, ".4g")} [{_num(r["ci90"][n][0])}, '
                         f'{_num(r["ci90"][n][1])}] {_e(_param_unit(r["effect"], n))}'
                         for n, val in r['params'].items())
        cls = (' class="named"' if r['effect'] in named
               else ' class="set"' if r['effect'] in in_set else '')
        rows.append(f'<tr{cls}><td class="n">{k + 1}</td><td>{_e(r["effect"])}</td>'
                    f'<td class="p">{ps}</td><td class="n">{_num(r["holdout_shrink"], ".2f")}</td>'
                    f'<td class="n">{_num(r["holdout_z"], ".1f")}</td>'
                    f'<td class="n">{_num(r["holdout_chi2_decrease"], ".4g")}</td>'
                    f'<td class="n">{_num(r["qaic"], ".6g")}</td>'
                    f'<td class="n">{_num(r["fit_shrink"], ".2f")}</td>'
                    f'<td class="n">{r["homogeneity_p"]:.2g}</td>'
                    f'<td>{"yes" if r["screened_out"] else ""}</td>'
                    f'<td>{"yes" if r["stochastic"] else ""}</td>'
                    f'<td class="n">{r["simulations"]}</td></tr>')
    return ('<div class="wide"><table class="candidates"><tr><th>#</th><th>effect</th>'
            '<th>parameters [90 % interval]</th><th>held-out shrink</th><th>z</th>'
            '<th>held-out &chi;&sup2; decrease</th><th>QAIC</th><th>fit shrink</th>'
            '<th>homogeneity p</th><th>screened out</th><th>random</th>'
            '<th>simu&shy;lations</th></tr>\n' + '\n'.join(rows) + '</table></div>')


CSS = """
body { font-family: sans-serif; max-width: 1120px; margin: 1em auto; padding: 0 1em;
       color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.6em; }
table { border-collapse: collapse; font-size: 0.9em; margin: 0.5em 0; }
th, td { border: 1px solid #ccc; padding: 3px 7px; vertical-align: top; }
th { background: #f0f0f0; } td.n { text-align: right; font-variant-numeric: tabular-nums; }
tr.named { background: #e3f4e1; } tr.set { background: #fff6d6; }
p.verdict { font-size: 1.25em; } img { max-width: 100%; }
pre { background: #f7f7f7; padding: 0.6em; white-space: pre-wrap; font-size: 0.85em; }
table.candidates { font-size: 0.8em; } div.wide { overflow-x: auto; }
.note { color: #555; font-size: 0.9em; }
"""


def write_html(d: Diagnosis, directory: str | Path) -> Path:
    """``directory``/index.html: the report in one file (its figures embedded as PNG)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    steps = stages(d)

    def img(fig: Any, alt: str) -> str:
        b64 = _png(fig)
        plt.close(fig)
        return f'<img alt="{_e(alt)}" src="data:image/png;base64,{b64}">'

    random_named = [e['effect'] for e in verdict_effects(d) if _random(d, e['effect'])]
    body = ['<h1>Sim-to-real gap diagnosis</h1>',
            '<section id="summary"><h2>Summary</h2>\n' + _summary_html(d) + '</section>']
    cells = ('<section id="cells"><h2>Where: the residual beyond the floor by signal, band '
             'and phase</h2><p class="note">All runs, fit and held-out. In each cell the '
             "residual's power over the floor's (the same cell of the Monte Carlo residual "
             'of the sensor chain); circled: beyond the floor (Holm, family-wise '
             f'{d.where.get("cells", {}).get("alpha_familywise", 0.0):g}).'
             + (f' After the random {_e(", ".join(random_named))}: the cells against the '
                'floor plus a realisation of it, after the re-fit of the nominal model '
                'within its stated tolerance.' if random_named else '')
             + (' After the effects: their fitted predictions (in sample on the fit runs).'
                if len(random_named) < len(steps) - 1 else '') + '</p>')
    if any(s.cells for s in steps):
        cells += img(_fig_cells(steps), 'residual beyond the floor by signal, band and phase')
    body.append(cells + '</section>')
    if d.data is not None and d.data.hold:
        note = (f' {", ".join(random_named)} is random: it predicts the spectrum of the '
                'residual, not its waveform; blue is one realisation of its fitted '
                'response, to hold beside the nominal residual.' if random_named else '')
        body.append('<section id="residuals"><h2>The held-out residual over time</h2>'
                    '<p class="note">Measured - predicted, nominal (red) and with the '
                    f'effects (blue); grey: +-1 sd of the noise floor.{_e(note)}</p>'
                    + img(_fig_residuals(d, steps), 'held-out residual of each signal')
                    + '</section>')
    if steps:
        body.append('<section id="waterfall"><h2>Waterfall of the residual beyond the floor'
                    '</h2><p class="note">Held-out runs; RMS of the whitened residual beyond '
                    'the floor (floor RMS = 1): '
                    + _e(', '.join(f'{s.label} {s.rms_beyond:.3g}' for s in steps)) + '.</p>'
                    + img(_fig_waterfall(steps), 'waterfall of the residual beyond the floor')
                    + '</section>')
    body.append('<section id="candidates"><h2>Candidates</h2><p class="note">Ranked by the '
                "held-out &chi;&sup2; decrease (the JSON's <code>ranking</code>); green: "
                'named, yellow: cannot be told apart from it.</p>' + _candidates_html(d)
                + '</section>')
    body.append('<section id="text"><h2>Plain-text summary</h2><pre>'
                + html.escape(summary(d)) + '</pre></section>')
    body.append('<section id="json"><h2>JSON</h2><details><summary>what <code>--json</code> '
                'writes (without <code>vehicle</code>)</summary><pre>'
                + html.escape(json.dumps(to_json(d), indent=1)) + '</pre></details></section>')
    page = out / 'index.html'
    page.write_text('<!doctype html>\n<html lang="en"><head><meta charset="utf-8">'
                    '<title>ntv gap diagnosis</title><style>' + CSS + '</style></head>'
                    '<body>\n' + '\n'.join(body) + '\n</body></html>\n')
    return page
