# Copyright 2026 prs3_ros developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
Sort one module's surviving mutants into those the ledger explains and the rest.

Run by scripts/mutation.sh inside the module's mutmut tree, after ``mutmut run``:

    python mutation_report.py MODULE LEDGER STATS_JSON RESULTS_TXT REPORT_TXT SECONDS [TESTS...]

A mutant mutmut reports as timed out is run again here, outside mutmut's forked workers, against
the module's tests (``TESTS``), with a wall-clock limit: a worker forked from a process that has
run rclpy tests can hang in DDS after its test failed, which mutmut counts as a timeout (a kill)
without knowing. The re-run's verdict replaces it: killed, survived, or still a timeout.

A ledger entry names the function and the change (``original => mutated``, the ``-`` and ``+``
lines of ``mutmut show``) and says why the mutant cannot change a result, so it matches that
mutant wherever mutmut's numbering puts it. The report lists every survivor with its diff and
its reason, or "survived" where the ledger has none; the printed line counts each kind, and names
ledger entries that matched nothing (stale after a code change).
"""

import json
import os
import re
import subprocess
import sys

SEP = ' :: '
#: What a ledger entry's reason starts with: no input tells the mutant apart; it changes only how
#: fast a result comes (tests assert results, never times); it moves a sampled check inside the
#: margin that check is designed with (the limits themselves are measured by the tests).
KINDS = ('equivalent', 'speed only', 'inside the margin')


def function_of(name: str, module: str) -> str:
    """``prs3_ros.machine.xǁMachineǁforward__mutmut_5`` -> ``Machine.forward``."""
    body = name.removeprefix(f'prs3_ros.{module}.')
    body = re.sub(r'__mutmut_\d+$', '', body)
    if body.startswith('xǁ'):
        cls, _, meth = body[2:].partition('ǁ')
        return f'{cls}.{meth}'
    return body[2:] if body.startswith('x_') else body


def mutated_text(diff: str) -> str:
    """``original line(s) => mutated line(s)``, each stripped, several joined by `` / ``."""
    lines = diff.split('\n')
    added = [x[1:].strip() for x in lines if x.startswith('+') and not x.startswith('+++')]
    removed = [x[1:].strip() for x in lines if x.startswith('-') and not x.startswith('---')]
    return ' / '.join(x for x in removed if x) + ' => ' + ' / '.join(x for x in added if x)


def read_ledger(path: str, module: str) -> dict[tuple[str, str], str]:
    entries = {}
    with open(path, encoding='utf-8') as f:
        for number, line in enumerate(f, 1):
            line = line.rstrip('\n')
            if not line.strip() or line.startswith('#'):
                continue
            parts = line.split(SEP)
            if len(parts) != 3 or not all(p.strip() for p in parts):
                sys.exit(
                    f'{path}:{number}: want "module function{SEP}original => mutated{SEP}why"'
                )
            where, text, why = (p.strip() for p in parts)
            if why.split(':', 1)[0] not in KINDS:
                sys.exit(f'{path}:{number}: the reason must start with one of {KINDS} and ":"')
            mod, _, func = where.partition(' ')
            if mod == module:
                entries[(func, text)] = why
    return entries


#: What counts as killed, after the re-run of the timeouts.
KILLED = ('killed', 'timeout', 'segfault', 'caught by type check')
#: Wall-clock limit of the re-run of one timed-out mutant (s).
RECHECK_TIMEOUT_S = 900


def recheck(name: str, tests: list[str]) -> str:
    """Run the tests against one mutant in a fresh process; return its verdict."""
    here = os.path.abspath('mutants')
    env = dict(os.environ, MUTANT_UNDER_TEST=name, PYTHONPATH=here)
    command = [sys.executable, '-m', 'pytest', '-x', '-q', '-p', 'no:cacheprovider', *tests]
    try:
        done = subprocess.run(
            command,
            cwd=here,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            timeout=RECHECK_TIMEOUT_S,
        )
    except subprocess.TimeoutExpired:
        return 'timeout'
    return 'survived' if done.returncode == 0 else 'killed'


def main() -> None:
    module, ledger_path, stats_path, results_path, report_path, seconds = sys.argv[1:7]
    tests = sys.argv[7:]
    from mutmut.mutation.diff_apply import get_diff_for_mutant

    ledger = read_ledger(ledger_path, module)
    used = set()
    survivors = []
    kinds = dict.fromkeys(KINDS, 0)
    with open(results_path, encoding='utf-8') as f:
        rows = [line.strip().rsplit(': ', 1) for line in f if ': ' in line]
    rechecked = {}
    if tests:
        for name, status in rows:
            if status == 'timeout':
                rechecked[name] = recheck(name, tests)
        rows = [(name, rechecked.get(name, status)) for name, status in rows]
    with open(report_path, 'w', encoding='utf-8') as out:
        for name, status in rows:
            if status not in ('survived', 'no tests', 'suspicious'):
                continue
            diff = get_diff_for_mutant(name)
            key = (function_of(name, module), mutated_text(diff))
            why = ledger.get(key)
            if why is None:
                survivors.append(name)
                out.write(f'# {name}: {status}\n{diff}\n\n')
            else:
                used.add(key)
                kinds[why.split(':', 1)[0]] += 1
                out.write(f'# {name}: {why}\n{diff}\n\n')
    with open(stats_path, encoding='utf-8') as f:
        s = json.load(f)
    total = s['total'] - s['skipped']
    killed = sum(status in KILLED for _, status in rows)
    if rechecked:
        verdicts = list(rechecked.values())
        print(
            f'  {len(verdicts)} timeouts re-run outside the workers: '
            + ', '.join(f'{verdicts.count(v)} {v}' for v in ('killed', 'survived', 'timeout'))
        )
    print(
        f'{module:12} {total:5d} mutants: {killed:5d} killed, '
        + ', '.join(f'{n} {kind}' for kind, n in kinds.items())
        + f', {len(survivors)} survived ({100.0 * killed / max(total, 1):.1f} % killed), '
        f'{seconds} s'
    )
    for func, text in sorted(set(ledger) - used):
        print(f'  stale ledger entry: {module} {func}{SEP}{text}')


if __name__ == '__main__':
    main()
