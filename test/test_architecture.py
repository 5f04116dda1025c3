"""
The architecture, read from the imports of all three Python packages (every import statement,
function-local ones too, parsed from the source; nothing is imported to find them).

- No import circle anywhere.
- Layers: core (pure numpy/Python) < ROS (plumbing, nodes, the log replay and the graph
  introspection on rclpy) < application
  (the command line, the mission runner, the test plugin). No module imports one above its
  layer, and no core module imports rclpy; the core also imports in a fresh interpreter in
  which rclpy is made unimportable.
- Stage 1 and Stage 2 share the pose checks (feasibility) and the tube (tube) instead of
  importing each other.
"""

import ast
import importlib.util
import pathlib
import subprocess
import sys

PACKAGES = ('risouav_planner', 'risouav_beamformer', 'risouav_bridge')
# Module-name prefixes of the upper layers; everything else is core.
APPLICATION = ('risouav_bridge.cli', 'risouav_bridge.mission.runner',
               'risouav_planner.plan_cli', 'risouav_planner.testing')
ROS = ('risouav_planner.ros', 'risouav_bridge.log.replay', 'risouav_bridge.log.reproduce',
       'risouav_bridge.run.introspect', 'risouav_bridge.sim.clock', 'risouav_bridge.sim.main')

CHILD = r'''
import importlib
import importlib.abc
import sys


class NoRclpy(importlib.abc.MetaPathFinder):
    """Refuse rclpy and its submodules, as on a machine without ROS."""

    def find_spec(self, name, path=None, target=None):
        if name == 'rclpy' or name.startswith('rclpy.'):
            raise ModuleNotFoundError(f'no module named {name!r} (blocked)', name=name)
        return None


sys.meta_path.insert(0, NoRclpy())
try:
    import rclpy  # noqa: F401
    sys.exit('the rclpy blocker did not block')
except ImportError:
    pass
failed = []
for name in sys.argv[1:]:
    try:
        importlib.import_module(name)
    except ImportError as exc:
        failed.append(f'{name}: {exc}')
print('\n'.join(failed))
sys.exit(1 if failed else 0)
'''


def layer(name):
    """0 core, 1 ROS (plumbing and nodes), 2 application."""
    def under(prefixes):
        return any(name == p or name.startswith(p + '.') for p in prefixes)
    if under(APPLICATION):
        return 2
    if under(ROS) or name.rpartition('.')[2].endswith('_node'):
        return 1
    return 0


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


def import_graph(external=False):
    """
    Edges module -> project module it imports (a `from pkg import sub` names pkg.sub).

    external=True adds the top-level names of the other packages imported (e.g. 'rclpy').
    """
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
            if external:
                edges |= {t.split('.')[0] for t in targets if t not in mods}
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
    assert 'risouav_planner.stage1.planner' in graph and 'risouav_bridge.sim.commander' in graph
    assert _cycle(graph) is None, ' -> '.join(_cycle(graph))


def test_no_module_imports_above_its_layer():
    graph = import_graph(external=True)
    assert layer('risouav_bridge.mavlink.bridge_node') == 1
    assert layer('risouav_bridge.cli.mission') == 2 and layer('risouav_planner.world') == 0
    bad = [(n, m) for n, edges in graph.items() for m in edges
           if (m in graph and layer(m) > layer(n)) or (m == 'rclpy' and layer(n) == 0)]
    assert not bad, bad


def test_core_modules_import_without_rclpy():
    names = sorted(n for n in import_graph() if layer(n) == 0)
    for expected in ('risouav_planner.stage1.planner', 'risouav_planner.stage2.solver',
                     'risouav_planner.feasibility', 'risouav_beamformer.beamforming',
                     'risouav_bridge.mavlink.offboard', 'risouav_bridge.sim.commander',
                     'risouav_bridge.log.mcap_io'):
        assert expected in names
    run = subprocess.run([sys.executable, '-c', CHILD] + names, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr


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
