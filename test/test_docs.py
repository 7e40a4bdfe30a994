"""
The documentation: a short docs, and reference pages generated from the code's registries.

The site itself is built in strict mode by `scripts/docs.sh` (in `.ci/run`).
"""
import json
import re
import subprocess

import pytest

from fwfr_takeoff.tools import reference
from graph_helpers import CLI, REPO

pytestmark = pytest.mark.unit


def test_the_readme_is_a_front_page():
    lines = (REPO / 'README.md').read_text(encoding='utf-8').splitlines()
    assert len(lines) <= 200
    # every page it links into exists in a clone (not one the site's build generates)
    generated = {f'docs/reference/{page}' for page in reference.GENERATED_PAGES}
    for target in re.findall(r'\]\((docs/[^)#]+)', '\n'.join(lines)):
        assert (REPO / target).exists() and target not in generated, target


def test_the_parameter_reference_lists_every_parameter_with_its_default():
    printed = subprocess.run(CLI + ['parameters'], capture_output=True, text=True, timeout=60)
    assert printed.returncode == 0
    page = reference.parameters_page()
    rows = {m.group(1): m.group(2) for m in
            re.finditer(r'^\| `([^`]+)` \| \w+ \| `([^`]*)` \|', page, re.M)}
    keys = [line.split()[0] for line in printed.stdout.splitlines()]
    assert len(keys) > 50
    for line in printed.stdout.splitlines():
        key = line.split()[0]
        assert key in rows, key
        # the columns: the key in 36, the type in 5, then the default and the description
        default = rows[key].replace('\\|', '|')
        assert line[43:].startswith(default + ' '), (key, default, line)


def test_the_node_parameters_are_in_the_reference_too():
    page = reference.parameters_page()
    from fwfr_takeoff.nodes import recorder
    for name, default, *_ in recorder.PARAMETERS:
        assert f'| `{name}` | {type(default).__name__} | `{json.dumps(default)}` |' in page


def test_a_check_is_said_in_its_own_words():
    assert reference.check_text(None) == '-'
    assert reference.check_text(lambda v: None if v > 0 else 'must be > 0') == 'must be > 0'


def test_the_command_reference_has_every_command():
    page = reference.commands_page()
    for command in ('simulate', 'montecarlo', 'tune', 'run', 'bringup', 'identify', 'replay'):
        assert f'\n## {command}\n' in page
        assert f'usage: fwfr-takeoff {command}' in page
