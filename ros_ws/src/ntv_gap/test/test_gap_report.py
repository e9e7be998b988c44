"""The HTML report of a real diagnosis (a driver lean on the blind suite's layout), read as
a person reads it: every section, its numbers those of the Diagnosis, images that are
PNG, a page that parses, and in headless Chromium a page that renders."""
import base64
from dataclasses import replace
from html.parser import HTMLParser
import io
import json
from pathlib import Path
import shutil
import subprocess

import matplotlib.pyplot as plt
import numpy as np
from PIL import Image
import pytest

from ntv_gap import blind, report
from ntv_gap import diagnose as dg
from ntv_gap import residuals as rs
from ntv_gap.verdict import Verdict
from ntv_sim import replay
from ntv_sim.run import RunRequest, simulate_run

plt.switch_backend('Agg')

# 3x the lean's detection threshold: its nominal held-out residual is beyond the floor
# on average (1.11 of it), so the waterfall has a first bar. At 2x, 6 cm, it was 1.01,
# then 0.99 once the orientation error's level came from the data: a lean that small
# shows in the band x phase cells, not in the mean.
LEAN_M = 0.09
EFFECTS = ['driver_lean', 'accel_bias', 'imu_misalignment']
SECTIONS = ('summary', 'cells', 'residuals', 'waterfall', 'candidates', 'text', 'json')
CHROMIUM = Path('/usr/bin/chromium')
VOID = {'meta', 'img', 'br', 'hr', 'link', 'input'}


class Page(HTMLParser):
    """The page's sections, images, table rows and text by section; the open tags left
    unclosed or closed out of order (well-formedness)."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.sections: list[str] = []
        self.images: list[str] = []
        self.rows: dict[str, list[list[str]]] = {}
        self.text: dict[str, str] = {}
        self._cell: list[str] | None = None
        self._row: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == 'section':
            self.sections.append(a['id'])
        if tag == 'img':
            self.images.append(a['src'])
        if tag == 'tr':
            self._row = []
            self.rows.setdefault(self.sections[-1], []).append(self._row)
        if tag in ('td', 'th'):
            self._cell = []
        if tag not in VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if tag in VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f'</{tag}> closes {self.stack[-1:] or "nothing"}')
            return
        self.stack.pop()
        if tag in ('td', 'th') and self._cell is not None and self._row is not None:
            self._row.append(''.join(self._cell).strip())
            self._cell = None

    def handle_data(self, data):
        if self.sections and 'section' in self.stack:
            self.text[self.sections[-1]] = self.text.get(self.sections[-1], '') + data
        if self._cell is not None:
            self._cell.append(data)


@pytest.fixture(scope='module')
def diagnosis(tmp_path_factory):
    effects = tmp_path_factory.mktemp('lean') / 'lean.yaml'
    effects.write_text(f'effects: [{{name: driver_lean, params: {{offset_m: {LEAN_M}}}}}]\n')
    runs = []
    for k, (v, tilt) in enumerate(blind.FIT_LAYOUT + blind.HOLD_LAYOUT):
        res = simulate_run(RunRequest(speed_mps=v, tilt=tilt, duration_s=blind.DURATION_S,
                                      seed=70 + k, noise=True, effects_path=str(effects)))
        runs.append(replay.from_streams(f'{k}_{tilt}_{v:g}', res.streams))
    d = dg.diagnose(runs[:3], runs[3:], effects=EFFECTS, baseline=False)
    assert d.verdict.effect == 'driver_lean', d.verdict.reason
    return d


@pytest.fixture(scope='module')
def page(diagnosis, tmp_path_factory):
    out = tmp_path_factory.mktemp('report')
    index = report.write_html(diagnosis, out)
    parsed = Page()
    parsed.feed(index.read_text())
    parsed.close()
    return index, parsed


def test_the_page_parses_and_has_every_section_alone(page):
    index, p = page
    assert p.errors == [] and p.stack == [], (p.errors, p.stack)
    assert p.sections == list(SECTIONS)
    # the page opens from disk with nothing beside it
    assert [f.name for f in index.parent.iterdir()] == ['index.html']


def test_images_are_png(page):
    _, p = page
    assert len(p.images) == 3                # cells, residuals over time, waterfall
    for src in p.images:
        head, b64 = src.split(',', 1)
        assert head == 'data:image/png;base64'
        raw = base64.b64decode(b64, validate=True)
        assert raw[:8] == b'\x89PNG\r\n\x1a\n'
        with Image.open(io.BytesIO(raw)) as im:
            im.verify()
            assert im.format == 'PNG' and min(im.size) > 100


def test_summary_names_the_effect_with_its_interval_and_shrink(diagnosis, page):
    _, p = page
    d = diagnosis
    fit = next(f for f in d.fits if f.effect == 'driver_lean')
    effects = report.verdict_effects(d)
    assert [e['effect'] for e in effects] == ['driver_lean']
    assert effects[0]['added_holdout_shrink'] == pytest.approx(fit.hold_chi2.shrink)
    head, *rows = p.rows['summary']
    assert head == ['effect', 'parameter', 'estimate', '90 % interval', 'unit',
                    'held-out shrink it adds']
    lo, hi = fit.ci90['offset_m']
    assert rows[0][1:] == ['offset_m', f'{fit.params["offset_m"]:.4g}', f'[{lo:.3g}, {hi:.3g}]',
                           'm', f'{fit.hold_chi2.shrink:.2f}']
    assert lo <= LEAN_M <= hi
    text = ' '.join(p.text['summary'].split())
    assert f'Verdict: driver_lean, confidence {d.verdict.confidence:.2f}' in text
    c = d.where['cells']
    assert f'{c["beyond"]} of {c["tests"]} band x phase cells beyond the floor' in text


def _circled(ax):
    (line,) = [ln for ln in ax.lines if ln.get_gid() == 'beyond']
    return len(line.get_xdata())


def test_heat_maps_count_the_diagnosis_cells_before_and_after(diagnosis):
    d = diagnosis
    steps = report.stages(d)
    assert [s.label for s in steps] == ['nominal', '+ driver_lean']
    before, after = d.where['cells'], d.cells_after[0]
    assert steps[0].cells is before and steps[1].cells is after
    for cells in (before, after):
        fig, ax = plt.subplots()
        assert report.plot_cells(cells, ax) is ax
        assert _circled(ax) == cells['beyond']
        ratio, beyond = report.cell_grid(cells)
        assert int(np.isfinite(ratio).sum()) == cells['tests']
        assert int(beyond.sum()) == cells['beyond']
        plt.close(fig)
    # the lean is the gap: it leaves fewer cells beyond the floor than the nominal
    assert before['beyond'] > 0 and after['beyond'] < before['beyond']


def test_cells_after_nominal_predictions_are_the_diagnosis_cells(diagnosis):
    # one way of computing cells: a candidate that predicts the nominal model's signals
    # gives back the where['cells'] of the diagnosis, cell by cell
    d = diagnosis
    fit = next(f for f in d.fits if f.effect == 'driver_lean')
    same = replace(fit, fit_pred=[b.predicted for b in d.data.fit],
                   hold_pred=[b.predicted for b in d.data.hold])
    again = dg.member_cells(d.data, same)
    assert again['beyond'] == d.where['cells']['beyond']
    np.testing.assert_allclose(report.cell_grid(again)[0], report.cell_grid(d.where['cells'])[0])


def test_waterfall_starts_at_the_nominal_residual_beyond_the_floor(diagnosis):
    d = diagnosis
    z = [b.z_residual() for b in d.data.hold]
    chi, bins = sum(rs.chi2(x) for x in z), sum(x.size for x in z)
    nominal = np.sqrt(chi / bins - 1.0)
    fig, ax = plt.subplots()
    assert report.plot_waterfall(report.stages(d), ax) is ax
    bars = ax.patches
    assert len(bars) == 3                    # nominal, + driver_lean, remaining
    assert bars[0].get_height() == pytest.approx(nominal, rel=1e-9)
    shrink = next(f for f in d.fits if f.effect == 'driver_lean').hold_chi2.shrink
    remaining = nominal * (1 - shrink)
    assert bars[1].get_y() == pytest.approx(remaining, rel=1e-9)
    assert bars[1].get_y() + bars[1].get_height() == pytest.approx(nominal, rel=1e-9)
    assert bars[2].get_height() == pytest.approx(remaining, rel=1e-9)
    plt.close(fig)


def test_residual_over_time_with_the_effect(diagnosis):
    d = diagnosis
    b = d.data.hold[0]
    pred = report.stages(d)[1].hold_pred[0]
    j = rs.SIGNALS.index('roll_m_b2')
    fig, ax = plt.subplots()
    assert report.plot_residual(b, 'roll_m_b2', ax, pred) is ax
    nominal, with_it = ax.lines
    np.testing.assert_allclose(nominal.get_ydata(), b.measured[:, j] - b.predicted[:, j])
    np.testing.assert_allclose(with_it.get_ydata(), b.measured[:, j] - pred[:, j])
    assert nominal.get_xdata()[0] == pytest.approx(rs.TRIM_S)
    assert ax.get_ylabel() == 'roll_m_b2\n(rad)'
    # the lean was the gap (a body roll offset): with it the held-out roll residual is
    # smaller
    rms = [float(np.sqrt(np.mean(ln.get_ydata() ** 2))) for ln in (with_it, nominal)]
    assert rms[0] < 0.8 * rms[1], rms
    plt.close(fig)


def test_candidates_table_is_the_ranking(diagnosis, page):
    _, p = page
    head, *rows = p.rows['candidates']
    assert head[:5] == ['#', 'effect', 'parameters [90 % interval]', 'held-out shrink', 'z']
    ranked = report.ranking(diagnosis)
    assert [r[1] for r in rows] == [r['effect'] for r in ranked] == [
        f.effect for f in diagnosis.fits]
    for row, r in zip(rows, ranked):
        assert row[3] == f'{r["holdout_shrink"]:.2f}' and row[4] == f'{r["holdout_z"]:.1f}'
        assert row[9] == ('yes' if r['screened_out'] else '')


def test_json_and_text_are_kept(diagnosis, page):
    _, p = page
    shown = json.loads(p.text['json'].split('(without vehicle)', 1)[1])
    assert json.dumps(shown) == json.dumps(report.to_json(diagnosis))      # NaN as NaN
    assert report.summary(diagnosis) in p.text['text']


def _render(d, tmp_path):
    parsed = Page()
    parsed.feed(report.write_html(d, tmp_path).read_text())
    parsed.close()
    assert parsed.errors == [] and parsed.stack == [], (parsed.errors, parsed.stack)
    assert parsed.sections == list(SECTIONS) and len(parsed.images) == 3
    return parsed


def test_unexplained_has_the_nominal_alone(diagnosis, tmp_path):
    d = replace(diagnosis, verdict=Verdict('unexplained', [], 0.8, 'no candidate explains it',
                                           partial='driver_lean'), cells_after=[])
    assert report.verdict_effects(d) == []
    steps = report.stages(d)
    assert [s.label for s in steps] == ['nominal']
    fig, ax = plt.subplots()
    nominal, remaining = report.plot_waterfall(steps, ax).patches
    assert nominal.get_height() == remaining.get_height() == steps[0].rms_beyond > 0
    plt.close(fig)
    p = _render(d, tmp_path)
    assert 'Verdict: unexplained' in ' '.join(p.text['summary'].split())
    assert len(p.rows.get('summary', [])) == 0          # no table of named effects


def test_a_random_effect_is_shown_by_a_realisation(diagnosis, tmp_path):
    d = diagnosis
    fits = [replace(f, stochastic=True, cells_with_it=d.where['cells_null_model'])
            if f.effect == 'driver_lean' else f for f in d.fits]
    real = [np.full_like(b.measured, 1e-3 * (k + 1)) for k, b in enumerate(d.data.all_blocks)]
    named = next(f for f in fits if f.effect == 'driver_lean')
    d = replace(d, fits=fits, realisation=real, cells_after=[dg.member_cells(d.data, named)])
    assert d.cells_after[0] is d.where['cells_null_model']
    (_, step) = report.stages(d)
    assert step.hold_pred is None and step.cells is d.where['cells_null_model']
    assert len(step.hold_realisation) == len(d.data.hold)
    assert step.hold_realisation[0] is real[len(d.data.fit)]
    fig, ax = plt.subplots()
    report.plot_residual(d.data.hold[0], 'accel_y_m_b1', ax, realisation=step.hold_realisation[0])
    np.testing.assert_array_equal(ax.lines[1].get_ydata(), real[len(d.data.fit)][:, 6])
    plt.close(fig)
    p = _render(d, tmp_path)
    assert 'driver_lean is random' in p.text['residuals']


# a verdict that names two effects (``verdict.effects``, the contract's list)
TWO_EFFECTS = [
    {'effect': 'driver_lean', 'params': {'offset_m': 0.06},
     'ci90': {'offset_m': [0.05, 0.07]}, 'added_holdout_shrink': 0.6, 'set': []},
    {'effect': 'accel_bias', 'params': {'chassis_y_mps2': 0.01},
     'ci90': {'chassis_y_mps2': [0.0, 0.02]}, 'added_holdout_shrink': 0.25,
     'set': ['imu_misalignment']}]


def test_a_list_of_effects_is_a_waterfall_of_as_many_drops(diagnosis, tmp_path):
    d = replace(diagnosis, verdict=Verdict('driver_lean', [], 0.9, 'both', effects=TWO_EFFECTS))
    steps = report.stages(d)
    assert [s.label for s in steps] == ['nominal', '+ driver_lean', '+ accel_bias']
    level0 = steps[0].rms_beyond
    assert [s.rms_beyond for s in steps] == pytest.approx([level0, 0.4 * level0,
                                                           0.15 * level0])
    fig, ax = plt.subplots()
    bars = report.plot_waterfall(steps, ax).patches
    assert [b.get_height() for b in bars] == pytest.approx(
        [level0, 0.6 * level0, 0.25 * level0, 0.15 * level0])
    plt.close(fig)
    p = _render(d, tmp_path)
    effects = [r[0] for r in p.rows['summary'][1:]]
    assert effects == ['1. driver_lean', '2. accel_biasor imu_misalignment']
    assert [r[-1] for r in p.rows['summary'][1:]] == ['0.60', '0.25']


@pytest.mark.skipif(not CHROMIUM.exists(), reason='no /usr/bin/chromium (CI has none)')
def test_report_renders_in_headless_chromium(page, tmp_path):
    index, _ = page
    shot = tmp_path / 'shot.png'
    profile = tmp_path / 'profile'
    profile.mkdir()
    subprocess.run([str(CHROMIUM), '--headless', '--no-sandbox', '--disable-gpu',
                    '--disable-quic', '--no-first-run', '--disable-background-networking',
                    '--disable-component-update', '--disable-sync',
                    f'--user-data-dir={profile}', f'--screenshot={shot}',
                    '--window-size=1280,2400', index.resolve().as_uri()],
                   check=True, capture_output=True, timeout=120)
    with Image.open(shot) as im:
        assert im.format == 'PNG' and im.size == (1280, 2400)
        grey = np.asarray(im.convert('L'), dtype=float)
    # not blank: text and figures over the white page
    assert grey.std() > 20
    assert np.mean(grey < 200) > 0.05
    shutil.rmtree(profile, ignore_errors=True)
