"""
`make bench`: run every bench/bench_*.py, print one table, write bench/results.json.

Each benchmark module defines run() returning a list of dicts with keys figure, value, unit,
target (a string such as '>= 200000' or '' when the issue sets none) and settings (a dict of
the command's settings). Pass module names (e.g. `python bench/run.py physics`) to run a
subset: its rows replace that benchmark's rows in bench/results.json, the others are kept.
"""

import importlib.util
import json
import pathlib
import platform
import sys
import time
import traceback

HERE = pathlib.Path(__file__).resolve().parent


def _meets(value, target):
    if not target:
        return ''
    op, _, num = target.partition(' ')
    try:
        num = float(num)
    except ValueError:
        return ''
    ok = {'<': value < num, '<=': value <= num, '>': value > num, '>=': value >= num}.get(op)
    return '' if ok is None else ('yes' if ok else 'NO')


def main(argv):
    """Run the selected (default: all) benchmark modules."""
    wanted = set(argv)
    known = {p.stem[len('bench_'):] for p in HERE.glob('bench_*.py')}
    if wanted - known:  # a typo must not run nothing and exit 0
        print(f"bench: unknown benchmark(s) {', '.join(sorted(wanted - known))}; "
              f"known: {', '.join(sorted(known))}", file=sys.stderr)
        return 2
    results = []
    failed = []
    for path in sorted(HERE.glob('bench_*.py')):
        name = path.stem[len('bench_'):]
        if wanted and name not in wanted:
            continue
        spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(spec)
        t0 = time.perf_counter()
        try:
            spec.loader.exec_module(module)
            rows = module.run()
        except Exception:  # one broken benchmark must not hide the others
            traceback.print_exc()
            failed.append(name)
            continue
        for row in rows:
            row.setdefault('target', '')
            row.setdefault('settings', {})
            row['benchmark'] = name
            row['meets_target'] = _meets(row['value'], row['target'])
            results.append(row)
        print(f'# {name}: {time.perf_counter() - t0:.1f} s', file=sys.stderr)
    width = max([len(r['figure']) for r in results] + [6])
    print(f"{'figure':<{width}}  {'value':>14}  {'unit':<8}  {'target':<12}  meets")
    for r in results:
        print(f"{r['figure']:<{width}}  {r['value']:>14.6g}  {r['unit']:<8}  "
              f"{r['target']:<12}  {r['meets_target']}")
    path = HERE / 'results.json'
    ran = {r['benchmark'] for r in results} | set(failed)
    if wanted and path.exists():  # a subset run keeps the other benchmarks' last rows
        try:
            kept = [r for r in json.loads(path.read_text()).get('results', [])
                    if r.get('benchmark') not in ran]
        except ValueError:
            kept = []
        results = kept + results
    out = {'machine': {'python': platform.python_version(), 'cpu': platform.processor(),
                       'node': platform.node()},
           'date': time.strftime('%Y-%m-%dT%H:%M:%S%z'), 'results': results,
           'failed': sorted(failed)}
    path.write_text(json.dumps(out, indent=2) + '\n')
    print(f'wrote {HERE / "results.json"}')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
