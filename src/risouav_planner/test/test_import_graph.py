"""
The import structure of risouav_planner and risouav_beamformer: no circle, stages apart.

Stage 1 and Stage 2 share the pose checks (feasibility) and the tube (tube) instead of importing
each other. Every import statement counts, function-local ones too, read from the source.
"""

import ast
import importlib.util
import pathlib
import subprocess
import sys

PACKAGES = ('risouav_planner', 'risouav_beamformer')


def _modules():
    """Map each module name of the packages to its parsed source."""
    out = {}
    for pkg in PACKAGES:
        root = pathlib.Path(importlib.util.find_spec(pkg).submodule_search_locations[0])
        for path in root.rglob('*.py'):
            parts = (pkg,) + path.relative_to(root).with_suffix('').parts
            name = '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)
            out[name] = (ast.parse(path.read_text()), path.name == '__init__.py')
    return out


def import_graph():
    """Edges module -> project module it imports (a `from pkg import sub` names pkg.sub)."""
    mods = _modules()
    graph = {}
    for name, (tree, is_pkg) in mods.items():
        here = name if is_pkg else name.rpartition('.')[0]
        edges = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ''
                if node.level:
                    up = here.split('.')[:len(here.split('.')) - node.level + 1]
                    base = '.'.join(up + ([base] if base else []))
                targets = [f'{base}.{a.name}' if f'{base}.{a.name}' in mods else base
                           for a in node.names]
            else:
                continue
            edges |= {t for t in targets if t in mods and t != name}
        graph[name] = edges
    return graph


def _cycle(graph):
    """Return one import circle as a list of modules, or None."""
    state = {}

    def visit(n, path):
        state[n] = 'open'
        for m in sorted(graph[n]):
            if state.get(m) == 'open':
                return path[path.index(m):] + [m]
            if m not in state:
                found = visit(m, path + [m])
                if found:
                    return found
        state[n] = 'done'
        return None

    for n in sorted(graph):
        if n not in state:
            found = visit(n, [n])
            if found:
                return found
    return None


def test_no_import_circle():
    graph = import_graph()
    assert 'risouav_planner.stage1.planner' in graph
    assert _cycle(graph) is None, ' -> '.join(_cycle(graph))


def test_stages_do_not_import_each_other():
    graph = import_graph()
    for a, b in (('stage1', 'stage2'), ('stage2', 'stage1')):
        mine = [n for n in graph if n.startswith(f'risouav_planner.{a}')]
        assert mine
        for n in mine:
            bad = [m for m in graph[n] if m.startswith(f'risouav_planner.{b}')]
            assert not bad, (n, bad)


def test_importing_one_stage_does_not_load_the_other():
    code = ('import sys, importlib; importlib.import_module(sys.argv[1]); '
            'print(sorted(m for m in sys.modules if m.startswith(sys.argv[2])))')
    for a, b in (('stage1', 'stage2'), ('stage2', 'stage1')):
        run = subprocess.run([sys.executable, '-c', code, f'risouav_planner.{a}',
                              f'risouav_planner.{b}'], capture_output=True, text=True,
                             timeout=120, check=True)
        assert run.stdout.strip() == '[]', (a, run.stdout)
