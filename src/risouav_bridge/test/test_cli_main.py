"""The risouav entry point: a command imports its own verb only; help and errors list all."""

import subprocess
import sys

import pytest

PROBE = '''
import sys
from risouav_bridge.cli.main import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
print(sorted(m for m in sys.modules if m.startswith('risouav_bridge.cli.')))
'''


def loaded_verbs(*argv):
    """Return the risouav_bridge.cli modules a fresh interpreter imported for `risouav ARGV`."""
    p = subprocess.run([sys.executable, '-c', PROBE, *argv], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    return eval(p.stdout.strip().splitlines()[-1]), p


@pytest.mark.parametrize('verb', ['topic', 'plan', 'route'])
def test_a_command_imports_only_its_verb(verb):
    mods, p = loaded_verbs(verb, '--help')
    assert mods == ['risouav_bridge.cli.main', f'risouav_bridge.cli.{verb}'], mods
    assert f'usage: risouav {verb}' in p.stdout


def test_help_and_an_unknown_verb_see_every_verb():
    from risouav_bridge.cli.main import VERBS
    mods, p = loaded_verbs('--help')
    assert {f'risouav_bridge.cli.{m}' for m in VERBS.values()} <= set(mods)
    assert 'route' in p.stdout and 'mission' in p.stdout
    _, p = loaded_verbs('bogus')
    assert "invalid choice: 'bogus'" in p.stderr
