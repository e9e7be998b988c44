#!/usr/bin/env python3
"""The cases of a kept blind suite diagnosed again by another build of ``ntv``, scored
as the suite scores them: the scores of an older diagnosis on the same truth.

    tools/blind_rescore.py SUITE_DIR --setup OTHER/ros_ws/install/setup.bash --name before

SUITE_DIR is an ``ntv gap blind --out`` directory (caseNNN/ with the four bags and the
suite's result.json). Each case's bags go to ``ntv gap diagnose --fit 3 --holdout 1`` of
the build whose setup.bash is given, with the case's vehicle file where that build takes
one (``--vehicle``; an older build diagnoses without it); its JSON is kept as
caseNNN/NAME.json.
The verdicts are scored by this build's ``ntv_gap.blind.summarize`` with the truth of
result.json and the summary written to SUITE_DIR/NAME_summary.json. Run it with this
build's workspace sourced.
"""
import argparse
from concurrent.futures import ThreadPoolExecutor
import json
from pathlib import Path
import subprocess
import sys

from ntv_gap import blind


def _env(setup: Path) -> dict[str, str]:
    out = subprocess.run(['bash', '-c', f'source "{setup}" && env -0'], check=True,
                         capture_output=True).stdout
    return dict(line.split('=', 1) for line in out.decode().split('\0') if '=' in line)


def _takes_vehicle(env: dict[str, str]) -> bool:
    help_text = subprocess.run(['ntv', 'gap', 'diagnose', '--help'], env=env,
                               capture_output=True, text=True).stdout
    return '--vehicle' in help_text


def _diagnose(case_dir: Path, env: dict[str, str], name: str, vehicle: bool) -> Path:
    out = case_dir / f'{name}.json'
    if out.is_file():                                  # resumable: kept from a run before
        return out
    bags = sorted(p for p in case_dir.iterdir() if (p / 'metadata.yaml').is_file())
    nf = len(blind.FIT_LAYOUT)
    cmd = ['nice', '-n', '10', 'ntv', 'gap', 'diagnose', '--fit', *map(str, bags[:nf]),
           '--holdout', *map(str, bags[nf:]), '--workers', '1', '--json', str(out)]
    # the case's IMU mountings and sensor sheet, where that build takes a vehicle file
    # (without it, a build diagnoses against the paper's mountings: a gap in every case)
    if vehicle:
        cmd += ['--vehicle', str(case_dir / 'vehicle.yaml')]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if res.returncode != 0:                             # refused: scored as no verdict
        out.write_text(json.dumps({'error': res.stderr.strip().splitlines()[-1:]}))
    return out


def rescore(case: dict, diagnosis: dict) -> dict:
    """The suite's result of ``case`` with the verdict of ``diagnosis`` instead."""
    keep = ('id', 'seed', 'kind', 'effect', 'effects', 'levels', 'level', 'truth_params',
            'truth_draw')
    r = {k: case[k] for k in keep if k in case}
    v = diagnosis.get('verdict') or {}
    r.update(verdict=v.get('effect', 'refused'), set=v.get('set', []),
             confidence=v.get('confidence'), verdict_effects=v.get('effects', []))
    if case['kind'] == 'compound':
        r.update(truth=case['truth'],
                 effect_scores=blind.named_effect_scores(case, r['verdict_effects']))
    fit = next((f for f in diagnosis.get('ranking', []) if f['effect'] == case['effect']),
               None)
    if case['kind'] == 'in' and fit is not None:
        r.update(blind.fit_scores(case, fit['params'], fit['ci90']),
                 holdout_shrink=fit['holdout_shrink'])
    return r


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('suite', type=Path)
    ap.add_argument('--setup', type=Path, required=True, help="the other build's setup.bash")
    ap.add_argument('--name', default='before', help='name of the kept JSON files')
    ap.add_argument('--jobs', type=int, default=2, help='cases diagnosed at once')
    args = ap.parse_args()
    env = _env(args.setup)
    vehicle = _takes_vehicle(env)          # asked once: each `ntv` start takes seconds
    cases = [d for d in sorted(args.suite.glob('case[0-9][0-9][0-9]'))
             if (d / 'result.json').is_file()]
    with ThreadPoolExecutor(args.jobs) as pool:
        done = list(pool.map(lambda d: _diagnose(d, env, args.name, vehicle), cases))
    results = [rescore(json.loads((d / 'result.json').read_text()), json.loads(p.read_text()))
               for d, p in zip(cases, done)]
    summary = blind.summarize(results)
    (args.suite / f'{args.name}_summary.json').write_text(
        json.dumps(summary, indent=1, default=float))
    print(blind.summary(summary))
    return 0


if __name__ == '__main__':
    sys.exit(main())
