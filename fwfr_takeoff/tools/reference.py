"""
The documentation's generated reference pages, from the code's own registries.

`python -m fwfr_takeoff.tools.reference DOCS_DIR` writes into DOCS_DIR/reference/:
parameters.md (every scenario parameter of core/sim/parameters.SPECS and every node
parameter, with its type, default and check), commands.md (each command's `--help`) and
protocol.md (firmware/PROTOCOL.md). `scripts/docs.sh` runs it before `mkdocs build`, so
the pages cannot go stale; they are not committed.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
from pathlib import Path

from ..core.sim.parameters import REQUIRED, SPECS

NODE_MODULES = ('plant', 'trajectory', 'recorder', 'foxglove_live')
REPO = Path(__file__).resolve().parents[2]


def _cell(text: str) -> str:
    return str(text).replace('|', '\\|').replace('\n', ' ')


def _default(value) -> str:
    return 'required' if value is REQUIRED else json.dumps(value, ensure_ascii=False)


# values no parameter takes: the first that a check refuses makes it say its rule
_PROBES = (float('nan'), -1e300, [float('nan')], 'not-a-value', None, [], 1e300)


def check_text(check) -> str:
    """Say what a parameter's check enforces, in its own words (its message for a bad value)."""
    if check is None:
        return '-'
    for probe in _PROBES:
        try:
            why = check(probe)
        except (TypeError, ValueError, AttributeError, IndexError):
            continue
        if why:
            return why
    return 'checked'


def parameters_page() -> str:
    """Return the parameter reference: scenario parameters, then each node's own."""
    rows = ['# Parameters', '',
            'Generated from the code (`core/sim/parameters.py` SPECS and each node\'s '
            'PARAMETERS) when the site is built; `fwfr-takeoff parameters` prints the '
            'scenario parameters with the same defaults. How the files that set them are '
            'laid over each other: [Configuration](configuration.md).', '',
            '## Scenario parameters', '',
            'Every node and command takes these (a scenario file, profiles over it, '
            '`--set` or `-p key:=value`).', '',
            '| key | type | default | check | description |', '|---|---|---|---|---|']
    for spec in SPECS:
        rows.append(f'| `{spec.name}` | {spec.kind.__name__} | `{_cell(_default(spec.default))}` '
                    f'| {_cell(check_text(spec.check))} | {_cell(spec.description)} |')
    for module_name in NODE_MODULES:
        module = importlib.import_module(f'fwfr_takeoff.nodes.{module_name}')
        rows += ['', f'## Node `{module_name}`', '',
                 '| key | type | default | check | description |', '|---|---|---|---|---|']
        for name, default, text, check, *live in module.PARAMETERS:
            changes = ' (can be changed while it runs)' if live and live[0] else ''
            rows.append(f'| `{name}` | {type(default).__name__} | '
                        f'`{_cell(json.dumps(default, ensure_ascii=False))}` | '
                        f'{_cell(check_text(check))} | {_cell(text + changes)} |')
    return '\n'.join(rows) + '\n'


def commands_page() -> str:
    """Return every command's --help, as the command line prints it (80 columns)."""
    from .cli import build_parser
    os.environ['COLUMNS'] = '80'
    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    parts = ['# Commands', '', 'Generated from the command line\'s own parser when the site '
             'is built: `fwfr-takeoff COMMAND --help` prints the same.', '',
             '```text', parser.format_help().rstrip(), '```']
    for name, sub in commands.choices.items():
        parts += ['', f'## {name}', '', '```text', sub.format_help().rstrip(), '```']
    return '\n'.join(parts) + '\n'


def protocol_page() -> str:
    """Return the serial protocol's document (firmware/PROTOCOL.md) as it is."""
    return (REPO / 'firmware' / 'PROTOCOL.md').read_text(encoding='utf-8')


# what main writes into DOCS_DIR/reference/ (not in a clone: the README cannot link them)
GENERATED_PAGES = {'parameters.md': parameters_page, 'commands.md': commands_page,
                   'protocol.md': protocol_page}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='python -m fwfr_takeoff.tools.reference',
        description='write the generated reference pages into DOCS_DIR/reference/')
    parser.add_argument('docs_dir', type=Path, help='the documentation folder (docs/)')
    args = parser.parse_args(argv)
    folder = args.docs_dir / 'reference'
    folder.mkdir(parents=True, exist_ok=True)
    for page, write in GENERATED_PAGES.items():
        (folder / page).write_text(write(), encoding='utf-8')
    print(f'reference: {folder}/' + ', '.join(GENERATED_PAGES), file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
