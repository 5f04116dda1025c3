"""
The core modules import no rclpy: geometry, LoS, channel, energy and both stages run without ROS.

Each core module of risouav_planner and risouav_beamformer (all but the *_node modules, the
ros/ subpackage and the `risouav plan` CLI) is imported in a fresh interpreter in which a
meta-path finder makes rclpy and every rclpy.* unimportable.
"""

import importlib.util
import pathlib
import subprocess
import sys

PACKAGES = ('risouav_planner', 'risouav_beamformer')
NOT_CORE = ('risouav_planner.ros', 'risouav_planner.plan_cli')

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


def core_modules():
    """Name every core module, found by walking the packages' files (nothing is imported)."""
    names = []
    for pkg in PACKAGES:
        root = pathlib.Path(importlib.util.find_spec(pkg).submodule_search_locations[0])
        for path in sorted(root.rglob('*.py')):
            parts = (pkg,) + path.relative_to(root).with_suffix('').parts
            if parts[-1] == '__init__':
                parts = parts[:-1]
            name = '.'.join(parts)
            if parts[-1].endswith('_node') or any(name == n or name.startswith(n + '.')
                                                  for n in NOT_CORE):
                continue
            names.append(name)
    return names


def test_core_modules_import_without_rclpy():
    names = core_modules()
    for expected in ('risouav_planner.stage1.planner', 'risouav_planner.stage2.solver',
                     'risouav_planner.feasibility', 'risouav_beamformer.beamforming'):
        assert expected in names
    assert not [n for n in names if n.endswith('_node') or '.ros' in n]
    run = subprocess.run([sys.executable, '-c', CHILD] + names, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
